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
