"""Keeping a host loop on its schedule while other threads of the process run.

Python hands its interpreter lock between threads every ``sys.getswitchinterval()`` (5 ms by default): a loop
that wakes on time can wait that long, or longer, for a reader thread parsing a burst of input. Measured on a
2-core machine streaming 50 frames/s to the firmware on simavr (two reader threads): frames left the host
0.6 ms late at the median and up to 13-26 ms late (99th percentile 3-13 ms) at the default; 0.4 ms and at most
3-4 ms (99th percentile 1-3 ms) at 0.5 ms.

The cyclic garbage collector stops every thread while it walks the heap: about 0.1 s per million tracked
objects here, and a process that has traced and compiled JAX programs holds millions. A full collection that
falls into a stream holds back every frame and answer for that long (seen in the test suite: the last ACK of a
30 s stream later than the stream's drain, after 0.24 s pauses at 0.4 M objects). :func:`frozen_heap` keeps the
collector off the objects that exist when a stream starts."""
from __future__ import annotations

import contextlib
import gc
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


@contextlib.contextmanager
def frozen_heap():
    """Within the block, the cyclic garbage collector leaves alone every object that existed at its start
    (``gc.freeze``): its collections walk only what the block allocates, so they take microseconds, not the
    0.1 s per million objects of a full walk. The objects are handed back to the collector after (also on an
    exception); a heap that was already frozen when the block began is left as it was."""
    mine = gc.get_freeze_count() == 0
    if mine:
        gc.freeze()
    try:
        yield
    finally:
        if mine:
            gc.unfreeze()
