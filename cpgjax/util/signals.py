"""Stopping on a signal, the one place cpgjax installs signal handlers. Two ways:

- :func:`as_interrupt`: SIGTERM and SIGHUP behave as Ctrl-C: each raises :class:`Interrupted`, a
  ``KeyboardInterrupt`` that names the signal, in the main thread, so the code that already cleans up after
  Ctrl-C (the serial driver sends STOP and flushes its log, helpers end their child processes) does the same
  for them.
- :func:`deferred`: Ctrl-C, SIGTERM and SIGHUP only set a flag that the loop reads between two units of work
  (the trainer finishes its epoch, whose device buffers it donates, and writes a checkpoint).

Outside the main thread both do nothing (Python only delivers signals there)."""
from __future__ import annotations

import contextlib
import signal
import threading

SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


class Interrupted(KeyboardInterrupt):
    """A stop asked for by a signal; ``signame`` is ``"SIGTERM"``, ``"SIGHUP"`` (or ``"Ctrl-C"``)."""

    def __init__(self, signame: str = "Ctrl-C"):
        super().__init__(signame)
        self.signame = signame


def signame(e: BaseException) -> str:
    """How a ``KeyboardInterrupt`` came: the signal's name, or ``"Ctrl-C"``."""
    return getattr(e, "signame", "Ctrl-C")


@contextlib.contextmanager
def as_interrupt(signals=SIGNALS):
    """Within the block, the given signals raise :class:`Interrupted` like Ctrl-C raises KeyboardInterrupt."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Interrupted(signal.Signals(signum).name)

    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class StopRequest:
    """Set by :func:`deferred` when a signal came: ``bool(stop)`` and the signal's ``signame``."""

    def __init__(self):
        self.signame: str | None = None

    def __bool__(self) -> bool:
        return self.signame is not None


@contextlib.contextmanager
def deferred(signals=(signal.SIGINT,) + SIGNALS):
    """Within the block the given signals set the yielded :class:`StopRequest` instead of interrupting."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        stop.signame = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name

    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)
