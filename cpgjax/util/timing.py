"""Keeping a host loop on its schedule while other threads of the process run.

Python hands its interpreter lock between threads every ``sys.getswitchinterval()`` (5 ms by default): a loop
that wakes on time can wait that long, or longer, for a reader thread parsing a burst of input. Measured on a
2-core machine streaming 50 frames/s to the firmware on simavr (two reader threads): frames left the host
0.6 ms late at the median and up to 13-26 ms late (99th percentile 3-13 ms) at the default; 0.4 ms and at most
3-4 ms (99th percentile 1-3 ms) at 0.5 ms."""
from __future__ import annotations

import contextlib
import sys

SWITCH_S = 0.0005


@contextlib.contextmanager
def prompt_threads(switch_s: float = SWITCH_S):
    """Within the block, threads take turns at least every ``switch_s`` seconds (never slower than before);
    the interval before is put back after, also on an exception."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(min(before, switch_s))
    try:
        yield
    finally:
        sys.setswitchinterval(before)
