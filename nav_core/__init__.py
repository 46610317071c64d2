"""nav_core: the pure-numpy heart of pedsafe (no I/O, no globals).

Researchers script against these names::

    from nav_core import Params, Variant, RobotState, navigate, pttc, social_forces
"""

from nav_core.dynamics import step_pose, step_velocity, wrap_angle
from nav_core.forces import boundary_forces, pttc, sfm_force, tsfm_force
from nav_core.navigator import NavOutput, navigate, navigate_batch
from nav_core.params import Params, Variant, params_for, params_to_toml
from nav_core.prediction import predicted_force, social_forces
from nav_core.state import RobotState

__all__ = [
    "NavOutput", "Params", "RobotState", "Variant", "boundary_forces", "navigate", "navigate_batch",
    "params_for", "params_to_toml", "predicted_force", "pttc", "sfm_force", "social_forces",
    "step_pose", "step_velocity", "tsfm_force", "wrap_angle",
]
