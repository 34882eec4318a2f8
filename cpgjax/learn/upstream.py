"""The activity upstream of the motor pool (NPG + PFN + IN), simulated once and shared by every target.

The motor pool feeds nothing back, so for one network instance and one input schedule the PFN's spikes do
not depend on the motor weights being learned (``tests/test_train.py`` pins this against the full
network). :func:`simulate_upstream` runs the network without its motor pool once with
:class:`~cpgjax.sim.engine.Simulator`; :func:`cycle_inputs` cuts the PFN spikes into per-cycle arrival lists
for :mod:`cpgjax.learn.motor` (the motor layer) and :mod:`cpgjax.learn.resume` (the learning rule).

Time conventions (the package's): step ``n`` covers ``(n h, (n+1) h]``; a spike emitted in step ``n`` has the
stamp ``n + 1``. Time 0 of cycle c is the stamp ``onsets[c]`` of the first H0 spike of that cycle, and cycle
c holds the stamps ``[onsets[c], onsets[c+1])`` (as :func:`cpgjax.learn.evaluate.evaluate` judges them). Step ``j``
of a cycle's *span* is the absolute step ``onsets[c] - 1 + j`` (the step whose spikes have the stamp
``onsets[c] + j``), so a motor spike in span step ``j`` is at ``j h`` ms from time 0, in ``[0, cycle)``, which
is how targets are written. A PFN spike emitted in step ``n`` over the PFN->motor delay ``d`` arrives (enters
``dI``) in step ``n + d``; its *arrival time* is that step's stamp.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..cpg import analysis
from ..cpg.builder import CPGConfig, build_cpg
from ..sim.engine import Simulator, stamps_of
from ..sim.inputs import RateSchedule
from ..sim.network import delay_to_steps

_PAD_TIME = 1e9  # ms: arrival time of padding events (after everything; finite so that differences stay finite)


class Upstream(NamedTuple):
    """PFN spikes of one run of one network instance (host NumPy).

    rows: int32 ``(E,)`` row of each PFN spike in the motor weight matrix (``CPG.motor_pre`` order).
    steps: int64 ``(E,)`` emission step of each spike, sorted.
    onsets: int64 ``(C + 1,)`` stamps of the first H0 spike of each cycle; cycle c spans stamps
      ``[onsets[c], onsets[c+1])``, i.e. ``onsets[c+1] - onsets[c]`` steps.
    tonic_steps: int64 ``(G,)`` emission step of each spike of the regular tonic generator (its stamp - 1, the
      convention of the PFN spikes), sorted; empty for a Poisson drive (the motor layer then cannot carry the
      tonic input: ``CPGConfig.motor_tonic_gain`` needs a regular drive).
    phase_onsets: int64 ``(C, K)`` stamp of each phase's onset (its H neuron's first spike) in each complete
      cycle (column 0: ``onsets[:-1]``; -1 where a phase did not start in that cycle); ``(0, 0)`` when not
      recorded.
    """

    rows: np.ndarray
    steps: np.ndarray
    onsets: np.ndarray
    n_pfn: int
    delay_steps: int
    n_steps: int
    resolution: float
    tonic_steps: np.ndarray = np.zeros(0, np.int64)
    phase_onsets: np.ndarray = np.zeros((0, 0), np.int64)

    @property
    def n_cycles(self) -> int:
        return int(self.onsets.size - 1)

    def cycle_steps(self) -> np.ndarray:
        """Length of each complete cycle in steps ``(C,)``."""
        return np.diff(self.onsets)


def upstream_config(cfg: CPGConfig) -> CPGConfig:
    """The same network without its motor pool (identical NPG/PFN/IN: the builder draws the motor weights last)."""
    return cfg.replace(n_joints=0)


def simulate_upstream(cfg: CPGConfig, t_sim: float, *, tonic: RateSchedule | None = None, x64: bool = False,
                      key=None) -> Upstream:
    """Simulate the NPG, PFN and IN of ``cfg`` for ``t_sim`` ms (once) and return the PFN spikes and cycles."""
    if not (np.isfinite(t_sim) and t_sim > 0):
        raise ValueError(f"t_sim = {t_sim} ms must be a finite time > 0")
    if cfg.pfn_size < 1:
        raise ValueError(f"CPGConfig.pfn_size = {cfg.pfn_size}: training needs a PFN (>= 1 neuron per phase)")
    cpg = build_cpg(upstream_config(cfg))
    inp = cpg.inputs(t_sim, tonic=tonic)
    sim = Simulator(cpg.net, inp, record_spikes=analysis.phase_markers(cfg.n_phases) + ["pfn"], x64=x64, key=key)
    res = sim.run(t_sim)
    iv = analysis.phase_intervals(res, cpg)
    onsets = stamps_of(iv[0][:, 0], cfg.resolution)
    starts = [stamps_of(x[:, 0], cfg.resolution).astype(np.int64) for x in iv]
    phase_on = np.full((max(onsets.size - 1, 0), cfg.n_phases), -1, np.int64)
    for c in range(phase_on.shape[0]):  # each phase's first onset within the cycle
        for k, st_k in enumerate(starts):
            j = np.searchsorted(st_k, onsets[c])
            if j < st_k.size and st_k[j] < onsets[c + 1]:
                phase_on[c, k] = st_k[j]
    a, b = cpg.net.populations["pfn"]
    s, _ = res.of("pfn")
    st = res.steps()[(res.senders >= a) & (res.senders < b)]
    o = np.argsort(st, kind="stable")
    d = int(delay_to_steps([cfg.delay], cfg.resolution)[0])
    return Upstream(rows=(s[o] - a).astype(np.int32), steps=st[o].astype(np.int64), onsets=onsets.astype(np.int64),
                    n_pfn=b - a, delay_steps=d, n_steps=int(round(t_sim / cfg.resolution)),
                    resolution=cfg.resolution,
                    tonic_steps=(np.sort(inp.spike_generators[0].stamps) - 1).astype(np.int64)
                    if cfg.tonic_kind == "regular" else np.zeros(0, np.int64), phase_onsets=phase_on)


def jittered(up: Upstream, sd_ms: float, seed: int) -> Upstream:
    """``up`` with every PFN neuron's spikes moved by one offset of its own, drawn from N(0, ``sd_ms``) ms and
    rounded to the grid (seeded by ``seed``): the timing residual of a PFN that keeps its volleys' order only
    roughly. The cycles (``onsets``) and the tonic generator stay; a spike moved before the run's start is
    dropped. A copy to train over beside ``up`` makes the motor layer keep its pattern under such residuals."""
    if not (np.isfinite(sd_ms) and sd_ms >= 0):
        raise ValueError(f"sd_ms = {sd_ms!r}: expected a standard deviation >= 0 ms")
    shift = np.round(np.random.default_rng(seed).normal(0.0, sd_ms, up.n_pfn) / up.resolution).astype(np.int64)
    steps = up.steps + shift[up.rows]
    keep = steps >= 0
    o = np.argsort(steps[keep], kind="stable")
    return up._replace(rows=up.rows[keep][o], steps=steps[keep][o])


class CycleInputs(NamedTuple):
    """PFN arrivals of ``N`` cycle spans, padded to common sizes (leading axis: the cycle).

    chunk_rows: int32 ``(N, n_chunks, Ec)`` weight row of each arrival in each chunk of ``chunk`` steps
      (padding: ``n_pfn``, a zero row).
    chunk_offs: int32 ``(N, n_chunks, Ec)`` step of the arrival within its chunk.
    n_steps: int32 ``(N,)`` span length (steps); the motor layer freezes after it.
    ev_rows: int32 ``(N, E)`` weight row of every arrival from ``lead`` steps before the span on, sorted by
      time (padding ``n_pfn``).
    ev_time: float64 ``(N, E)`` arrival time (ms from the cycle's time 0; padding 1e9).
    """

    chunk_rows: np.ndarray
    chunk_offs: np.ndarray
    n_steps: np.ndarray
    ev_rows: np.ndarray
    ev_time: np.ndarray


def cycle_inputs(up: Upstream, cycles, *, chunk: int, lead_ms: float = 20.0, n_chunks: int | None = None,
                 ec: int | None = None, e_pad: int | None = None, tonic: bool = False) -> CycleInputs:
    """Arrival lists of the spans of ``cycles`` (indices into the complete cycles of ``up``).

    ``lead_ms``: arrivals that far before time 0 are kept in ``ev_*`` (they pair with early motor spikes in
    the learning rule; in a continuous run they were delivered in the previous span). Sizes default to the
    smallest that fit; pass them to give several instances the same shapes. ``tonic``: the tonic generator's
    arrivals (``up.tonic_steps``, over the same delay) join the chunk lists with the row index ``n_pfn + 1``
    (the motor layer's tonic weight row, :func:`cpgjax.learn.motor.run_span`); the rule's lists ``ev_*`` stay PFN-only.
    """
    cycles = np.atleast_1d(np.asarray(cycles, np.int64))
    if cycles.size == 0 or (cycles < 0).any() or (cycles >= up.n_cycles).any():
        raise ValueError(f"cycles {cycles.tolist()} must index the {up.n_cycles} complete cycles of the upstream run")
    h = up.resolution
    lead = int(round(lead_ms / h))
    arr = up.steps + up.delay_steps  # arrival step (absolute)
    rows_all = up.rows
    if tonic:
        if not up.tonic_steps.size:
            raise ValueError("cycle_inputs(tonic=True) needs the regular tonic generator's spikes (Upstream.tonic_steps)")
        arr_t = up.tonic_steps + up.delay_steps
        arr = np.concatenate([arr, arr_t])
        rows_all = np.concatenate([up.rows, np.full(arr_t.size, up.n_pfn + 1, np.int32)])
        o = np.argsort(arr, kind="stable")
        arr, rows_all = arr[o], rows_all[o]
    spans = []
    for c in cycles:  # span steps [s0, s1): the steps whose spikes have the stamps [onsets[c], onsets[c+1])
        s0, s1 = int(up.onsets[c]) - 1, int(up.onsets[c + 1]) - 1
        a0, a1, a2 = np.searchsorted(arr, [s0 - lead, s0, s1])
        spans.append((s0, s1, a0, a1, a2))
    T = max(s1 - s0 for s0, s1, *_ in spans)
    nch = n_chunks or -(-T // chunk)
    if nch * chunk < T:
        raise ValueError(f"n_chunks = {nch} of {chunk} steps is shorter than the longest span ({T} steps)")
    per_chunk = [np.bincount((arr[a1:a2] - s0) // chunk, minlength=nch) for s0, s1, a0, a1, a2 in spans]
    ec = ec or max(1, max(int(p.max(initial=0)) for p in per_chunk))
    e_pad = e_pad or max(1, max(int((rows_all[a0:a2] < up.n_pfn).sum()) for s0, s1, a0, a1, a2 in spans))
    N = cycles.size
    crow = np.full((N, nch, ec), up.n_pfn, np.int32)
    coff = np.zeros((N, nch, ec), np.int32)
    erow = np.full((N, e_pad), up.n_pfn, np.int32)
    etime = np.full((N, e_pad), _PAD_TIME, np.float64)
    for n, (s0, s1, a0, a1, a2) in enumerate(spans):
        rel = arr[a1:a2] - s0
        ch = rel // chunk
        if per_chunk[n].max(initial=0) > ec:
            raise ValueError(f"a chunk of cycle {cycles[n]} has {per_chunk[n].max()} arrivals; ec = {ec}")
        rank = np.arange(rel.size) - np.searchsorted(ch, ch, side="left")  # position within its chunk
        crow[n, ch, rank] = rows_all[a1:a2]
        coff[n, ch, rank] = rel % chunk
        keep = rows_all[a0:a2] < up.n_pfn  # the rule pairs PFN arrivals only
        ne = int(keep.sum())
        if ne > e_pad:
            raise ValueError(f"cycle {cycles[n]} has {ne} arrivals; e_pad = {e_pad}")
        erow[n, :ne] = rows_all[a0:a2][keep]
        etime[n, :ne] = (arr[a0:a2][keep] - s0) * h  # stamp arr + 1, time 0 at stamp s0 + 1
    return CycleInputs(crow, coff, np.array([s1 - s0 for s0, s1, *_ in spans], np.int32), erow, etime)


def coverage(up: Upstream, cycle: int, windows_ms=(1.0, 3.0, 5.0)) -> dict:
    """Share of the moments (grid steps) of one cycle with **no** PFN arrival in the preceding window, per
    window length; ``1 - value`` is the PFN's coverage. Also the largest gap between arrivals (ms)."""
    h = up.resolution
    arr = np.sort(up.steps + up.delay_steps)
    s0, s1 = int(up.onsets[cycle]), int(up.onsets[cycle + 1])
    grid = np.arange(s0, s1)
    i = np.searchsorted(arr, grid, side="left")  # arrivals strictly before each step
    last = np.where(i > 0, arr[np.maximum(i - 1, 0)], -10**9)
    gap = (grid - last) * h
    out = {f"no_arrival_{w:g}ms": float(np.mean(gap > w)) for w in windows_ms}
    inside = arr[(arr >= s0) & (arr < s1)]
    out["largest_gap_ms"] = float(np.max(np.diff(inside), initial=0) * h)
    return out
