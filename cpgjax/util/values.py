"""Type predicates shared by the argument checks (``bool`` is an ``int`` in Python, but never a number here)."""
from __future__ import annotations

import math

import numpy as np


def is_real(v) -> bool:
    """A Python or numpy number (not a bool, not a string, not an array)."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def is_finite(v) -> bool:
    """A real number that is neither NaN nor infinite."""
    return is_real(v) and math.isfinite(v)


def is_int(v) -> bool:
    """A Python or numpy integer (not a bool)."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


#: The highest tonic rate any entry point accepts (Hz): well above the CPG's useful range (the rhythm spans
#: about 175-600 Hz), low enough to catch a rate given in the wrong unit.
MAX_RATE_HZ: float = 10000.0


def is_rate(v) -> bool:
    """A tonic rate every entry point accepts: a finite number in (0, MAX_RATE_HZ] Hz."""
    return is_finite(v) and 0 < v <= MAX_RATE_HZ


def rate_problem(v, name: str) -> str | None:
    """Why ``v`` is not a tonic rate, as a message naming ``name`` (None when it is one)."""
    return None if is_rate(v) else f"{name} must be a rate in (0, {MAX_RATE_HZ:g}] Hz (got {v!r})"
