"""Non-finite numbers as JSON's null: the one home of that rule.

JSON has no NaN or infinity, and the API, the telemetry, the CLI's ``--json`` and the
study settings all carry floats that may be either (a ``T_p`` of a pedestrian never
approached is +inf, an unseen pedestrian is NaN, an unset force cap is inf). Each of
them used to write its own converter; these two functions are what they share.
"""

from __future__ import annotations

import math
import numbers
from typing import Any


def finite_or_none(x: Any) -> float | None:
    """``x`` as a float, or None if it is None, NaN or ±inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def json_safe(x: Any) -> Any:
    """Nested dicts, lists and tuples as JSON can carry them: every real number a float, or None
    when not finite (bools, ints and strings kept; numpy scalars too); keys as str; anything
    else as it is."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (bool, int, str)) or x is None:
        return x
    if isinstance(x, numbers.Real):  # float and the numpy scalars (numpy registers them)
        return finite_or_none(x)
    return x
