"""When the simulator's compiled kernels run (numba: nav_core.ped_kernel, pred_kernel,
robot_kernel).

Why it exists: each kernel gives its numpy version's numbers bit for bit, so the choice is
about cost only, and one rule serves them all: a batch of two or more trials compiles (a
first call loads or builds the kernel, seconds), one trial alone (``pedsafe sim``, the
console's navigator) stays on numpy and needs no compiler, and ``PEDSAFE_NO_JIT=1`` keeps
numpy everywhere.
"""

from __future__ import annotations

import importlib.util
import os
from functools import lru_cache

__all__ = ["enabled", "have_numba"]


def enabled(batch: int) -> bool:
    """Whether a batch of ``batch`` trials (or robots) runs the compiled kernels."""
    return batch >= 2 and not os.environ.get("PEDSAFE_NO_JIT") and have_numba()


@lru_cache(maxsize=1)
def have_numba() -> bool:
    return importlib.util.find_spec("numba") is not None
