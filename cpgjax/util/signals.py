"""SIGTERM and SIGHUP behave as Ctrl-C: inside :func:`as_interrupt` each raises
:class:`Interrupted`, a ``KeyboardInterrupt`` that names the signal, in the main thread, so the code that
already cleans up after Ctrl-C (the serial driver sends STOP and flushes its log, helpers end their child
processes) does the same for them. Outside the main thread it does nothing (Python only delivers signals
there)."""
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
