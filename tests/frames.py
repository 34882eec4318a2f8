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


def best_fit(values: np.ndarray, seg: np.ndarray, tol: float = 1.0):
    """``(d, off)``: the offset ``d`` into ``values`` at which ``seg`` fits best (the fewest entries more than
    ``tol`` off; the first such ``d``) and the mask ``off`` ``(len(seg),)`` of those entries there; None when
    ``values`` is shorter than ``seg``."""
    best = None
    for d in range(0, len(values) - len(seg) + 1):
        off = np.abs(values[d:d + len(seg)] - seg) > tol
        if best is None or off.sum() < best[1].sum():
            best = (d, off)
    return best


def slips(values: np.ndarray, cmds: np.ndarray, tol: float = 1.0) -> tuple[int, int]:
    """One servo's output values (one per servo frame, from around the stream's start to after its end) against
    its commands ``cmds`` ``(LEAD + n,)``: (the frames of the judged part that differ by more than ``tol`` deg from
    the commands at the one latency that fits best, the frames judged)."""
    tri = cmds[LEAD:]
    fit = best_fit(values, tri, tol)
    return (len(tri) if fit is None else int(fit[1].sum())), len(tri)


def frame_arrivals(chunks, frame_len: int, n: int) -> np.ndarray:
    """When each of ``n`` frames of ``frame_len`` bytes was complete on the board ``(n,)``, from the chunks the
    board got ``[(time, n_bytes)]`` (several frames may share a chunk after a stall)."""
    from cpgjax.robot.simavr import byte_arrivals_us

    total = sum(b for _, b in chunks)
    assert total == frame_len * n, f"{total} bytes for {n} frames of {frame_len}"
    return byte_arrivals_us(chunks, frame_len * np.arange(1, n + 1))


def segment_slips(pulse_t_us, values, arrivals_us, cmds, breaks, guard: int = 2, tol: float = 1.0,
                  window_us: float = 60e3) -> dict:
    """One servo's pulses (rise times ``pulse_t_us``, values ``values``) against its commands ``cmds``
    ``(LEAD + n,)`` that arrived at ``arrivals_us`` ``(LEAD + n,)``, with the stream broken at the frames
    ``breaks`` (stalls): each piece between breaks must show its commands at one constant latency of its own
    (a stall may move the latency once; within a piece no frame may repeat or be skipped). The judged frames
    within ``guard`` of a break are excused. Returns ``bad`` (judged frames off, not excused), ``excused``,
    ``judged``, ``near`` (frames within ``guard`` of a break), ``latency`` (per piece, in servo frames from the
    piece's first arrival) and ``off_at`` (the frames, as indices into ``cmds``, of ``bad``)."""
    n = len(cmds) - LEAD
    edges = sorted({0, n, *[b - LEAD for b in breaks if LEAD < b < LEAD + n]})
    near = np.zeros(n, bool)
    for b in edges[1:-1]:
        near[max(0, b - guard):b + guard] = True
    bad = excused = 0
    latency, off_at = [], []
    for a, e in zip(edges[:-1], edges[1:]):
        seg = cmds[LEAD + a:LEAD + e]
        keep = (pulse_t_us > arrivals_us[LEAD + a]) & (pulse_t_us < arrivals_us[LEAD + e - 1] + window_us)
        best = best_fit(values[keep], seg, tol)
        if best is None:  # the piece's pulses do not cover it: every frame of it is off
            best = (-1, np.ones(len(seg), bool))
        latency.append(best[0])
        off = best[1]
        excused += int(np.sum(off & near[a:e]))
        bad += int(np.sum(off & ~near[a:e]))
        off_at += [LEAD + a + int(j) for j in np.nonzero(off & ~near[a:e])[0]]
    return dict(bad=bad, excused=excused, judged=n, latency=latency, near=int(near.sum()), off_at=off_at)
