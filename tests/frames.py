"""Streams that land at every phase of the servo frame, and the check that every servo frame shows the commands
at one constant latency (no frame repeated, none skipped): shared by the stand-in's and the firmware's tests."""
import numpy as np

LEAD = 10  # frames holding the first command, so every servo has slewed to it before the judged part


def triangle(n: int, step: float = 6.0, lo: float = 30.0, levels: int = 16) -> np.ndarray:
    """``(LEAD + n, 8)`` commands: each servo a triangle wave changing by ``step`` (< the 12 deg slew step) every
    frame, servo i two frames ahead of servo i - 1, after ``LEAD`` frames of the first command. A repeated frame
    shows as a held value, a skipped one as a double step."""
    k = np.arange(n)[:, None] + 2 * np.arange(8)[None, :]
    ph = k % (2 * levels)
    tri = lo + step * np.where(ph <= levels, ph, 2 * levels - ph)
    return np.vstack([np.repeat(tri[:1], LEAD, 0), tri])


def send_times(n: int, t0: float, period_s: float, jitter_s: float, rng) -> np.ndarray:
    """When each of ``n`` frames leaves the host: a ``period_s`` grid from ``t0``, each moved by U(-jitter, +jitter)."""
    return t0 + period_s * np.arange(n) + (rng.uniform(-jitter_s, jitter_s, n) if jitter_s else 0.0)


def slips(values: np.ndarray, cmds: np.ndarray, tol: float = 1.0) -> tuple[int, int]:
    """One servo's output values (one per servo frame, from around the stream's start to after its end) against
    its commands ``cmds`` ``(LEAD + n,)``: (the frames of the judged part that differ by more than ``tol`` deg from
    the commands at the one latency that fits best, the frames judged)."""
    tri = cmds[LEAD:]
    best = len(tri)
    for d in range(0, len(values) - len(tri) + 1):
        bad = int(np.sum(np.abs(values[d:d + len(tri)] - tri) > tol))
        best = min(best, bad)
    return best, len(tri)
