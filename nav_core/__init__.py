"""nav_core: the pure-numpy heart of pedsafe (no I/O, no globals).

Researchers script against these names (docs/api.md: every one, its shapes and units, an
example each)::

    from nav_core import run_trial, trial_metrics, Scenario, PedestrianTraits, Navigator

The navigator (eq. 1-14 of the paper): ``navigate`` / ``navigate_batch``, its forces and
``Params``. Your own navigator: the ``Navigator`` protocol, ``load_navigator``. The
simulated pedestrian: ``PedModel``, ``PedestrianTraits``. Trials: ``Scenario``,
``run_trial``, the lockstep ``run_trials``; their metrics: ``trial_metrics``. The
trajectory figure is outside nav_core (it needs matplotlib and writes files):
``app.analysis.trial_plot.trial_figure``.
"""

from nav_core.curvature import max_curvature
from nav_core.dynamics import step_pose, step_velocity, wrap_angle
from nav_core.field import force_field
from nav_core.forces import boundary_forces, pttc, sfm_force, tsfm_force
from nav_core.metrics import TrialMetrics, trial_metrics
from nav_core.navigator import NavOutput, navigate, navigate_batch
from nav_core.navigators import (
    PAPER_VARIANTS,
    BatchNavigator,
    Navigator,
    SocialForce,
    command_output,
    load_navigator,
    navigator_for,
    step_batch,
    step_navigator,
    variant_label,
)
from nav_core.params import Params, Variant, params_for, params_to_toml
from nav_core.ped_settings import PedSettings
from nav_core.pedestrian import (
    DEFAULT_MODEL,
    PLAIN_HELBING,
    TRAIT_RANGES,
    PedestrianTraits,
    PedModel,
    TraitArrays,
    draw_traits,
    merge_traits,
    pedestrian_step,
)
from nav_core.prediction import predicted_force, social_forces
from nav_core.scenarios import SCENARIOS, Scenario, hall, make_scenario
from nav_core.sim import TrialResult, TrialSpec, run_trial, run_trials
from nav_core.state import RobotState

__all__ = [
    # the navigator of the paper
    "NavOutput", "Params", "RobotState", "Variant", "boundary_forces", "navigate", "navigate_batch",
    "params_for", "params_to_toml", "predicted_force", "pttc", "sfm_force", "social_forces",
    "step_pose", "step_velocity", "tsfm_force", "wrap_angle", "force_field",
    # your own navigator
    "BatchNavigator", "Navigator", "PAPER_VARIANTS", "SocialForce", "command_output", "load_navigator",
    "navigator_for", "step_batch", "step_navigator", "variant_label",
    # the simulated pedestrian
    "DEFAULT_MODEL", "PLAIN_HELBING", "PedModel", "PedSettings", "PedestrianTraits", "TRAIT_RANGES",
    "TraitArrays", "draw_traits", "merge_traits", "pedestrian_step",
    # trials and their metrics
    "SCENARIOS", "Scenario", "TrialMetrics", "TrialResult", "TrialSpec", "hall", "make_scenario",
    "max_curvature", "run_trial", "run_trials", "trial_metrics",
]
