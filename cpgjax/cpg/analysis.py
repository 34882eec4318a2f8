"""Rhythm and PFN statistics of a simulated CPG.

Phase k is *active* from the onset of module k's H burst to module k's T spike (H itself fires only
during the first chain link, since I_1 inhibits it). All times in ms.
"""
from __future__ import annotations

import numpy as np

from .builder import CPG
from ..sim.engine import SimResult


def phase_markers(n_phases: int) -> list[str]:
    """The populations :func:`phase_intervals` reads (each phase's H and T): record them for the phase bounds."""
    return [f"{x}{k}" for x in "HT" for k in range(n_phases)]


def phase_intervals(res: SimResult, cpg: CPG) -> list[np.ndarray]:
    """Per module k, an ``(n_k, 2)`` array of (onset, end): the first H_k spike after the previous T_k
    spike, and the next T_k spike. Only complete intervals are returned."""
    out = []
    for k in range(cpg.config.n_phases):
        h = res.of(f"H{k}")[1]
        t = res.of(f"T{k}")[1]
        iv, prev = [], -np.inf
        for te in t:
            hs = h[(h > prev) & (h < te)]
            if hs.size:
                iv.append((hs[0], te))
            prev = te
        out.append(np.asarray(iv, np.float64).reshape(-1, 2))
    return out


def cycle_onsets(res: SimResult, cpg: CPG) -> np.ndarray:
    """Onsets of phase 0: the start of each cycle."""
    return phase_intervals(res, cpg)[0][:, 0]


def periods(res: SimResult, cpg: CPG) -> np.ndarray:
    """Cycle lengths (ms) between successive phase-0 onsets."""
    return np.diff(cycle_onsets(res, cpg))


def max_overlap(intervals: list[np.ndarray]) -> float:
    """Largest overlap (ms) between the active intervals of two different modules."""
    worst = 0.0
    for i in range(len(intervals)):
        for j in range(i + 1, len(intervals)):
            a, b = intervals[i], intervals[j]
            if not a.size or not b.size:
                continue
            lo = np.maximum(a[:, None, 0], b[None, :, 0])
            hi = np.minimum(a[:, None, 1], b[None, :, 1])
            worst = max(worst, float(np.max(hi - lo, initial=0.0)))
    return worst


def in_order(intervals: list[np.ndarray]) -> bool:
    """Do the phases activate in order 0, 1, ..., K-1, 0, ... (onsets sorted by time)?"""
    ev = sorted((t, k) for k, iv in enumerate(intervals) for t in iv[:, 0])
    ks = [k for _, k in ev]
    K = len(intervals)
    return all((b - a) % K == 1 for a, b in zip(ks, ks[1:]))


def pfn_counts_per_cycle(res: SimResult, cpg: CPG) -> np.ndarray:
    """Spike counts ``(n_cycles, n_pfn)`` of every PFN neuron in each complete cycle (phase-0 onset to the
    next)."""
    on = cycle_onsets(res, cpg)
    a, b = cpg.net.populations["pfn"]
    s, t = res.of("pfn")
    rows = []
    for lo, hi in zip(on[:-1], on[1:]):
        m = (t >= lo) & (t < hi)
        rows.append(np.bincount(s[m] - a, minlength=b - a))
    return np.asarray(rows).reshape(-1, b - a)


def pfn_spread(res: SimResult, cpg: CPG) -> float:
    """Worst fraction of a phase's PFN spikes that falls in one tenth of that phase's active interval
    (over all phases and complete intervals with PFN spikes)."""
    worst = 0.0
    for k, iv in enumerate(phase_intervals(res, cpg)):
        _, t = res.of(f"pfn{k}")
        for lo, hi in iv:
            m = (t >= lo) & (t <= hi + 5.0)
            if m.sum() < 10:
                continue
            hist, _ = np.histogram(np.clip(t[m], lo, hi), bins=10, range=(lo, hi))
            worst = max(worst, hist.max() / m.sum())
    return worst


def summary(res: SimResult, cpg: CPG) -> dict:
    """A dict of the rhythm and PFN figures (JSON-serialisable)."""
    iv = phase_intervals(res, cpg)
    p = np.diff(iv[0][:, 0]) if len(iv[0]) > 1 else np.zeros(0)
    d = {
        "n_cycles": int(len(p)),
        "period_mean_ms": float(p.mean()) if p.size else None,
        "period_std_ms": float(p.std()) if p.size else None,
        "phase_lengths_ms": [float(np.mean(i[:, 1] - i[:, 0])) if len(i) else None for i in iv],
        "phases_in_order": bool(in_order(iv)),
        "max_overlap_ms": max_overlap(iv),
        "configured_period_ms": float(sum(cpg.config.phase_durations)),
    }
    if cpg.config.pfn_size:
        c = pfn_counts_per_cycle(res, cpg)
        if c.size:
            d.update({
                "pfn_exactly_once": float(np.mean(c == 1)),
                "pfn_at_most_once": float(np.mean(c <= 1)),
                "pfn_silent": float(np.mean(c == 0)),
                "pfn_max_tenth_fraction": float(pfn_spread(res, cpg)),
            })
    return d


def _npg_alone(cfg, tonic_hz: float, n_cycles: int, record: list):
    """``(result, npg)``: ``cfg``'s NPG alone (no PFN, motor pool or tonic beyond it: they feed nothing back) run
    from rest for ``n_cycles`` nominal cycles at a constant tonic ``tonic_hz`` Hz, recording ``record``."""
    from .builder import build_cpg
    from ..sim.engine import Simulator
    from ..sim.inputs import RateSchedule

    npg = build_cpg(cfg.replace(pfn_size=0, n_joints=0, w_tonic_pfn=0.0, motor_tonic_gain=0.0))
    t = cfg.run_ms(n_cycles, tonic_hz, margin=1.0)
    return Simulator(npg.net, npg.inputs(t, tonic=RateSchedule.constant(tonic_hz)), record_spikes=record).run(t), npg


def npg_period(cfg, tonic_hz: float) -> float:
    """Median period (ms) of ``cfg``'s NPG alone at a constant tonic ``tonic_hz`` (Hz): a run of 12 nominal cycles,
    from its third cycle on. The PFN and the motor pool feed nothing back to the NPG, so this is the whole
    network's period, at a fraction of the cost."""
    res, npg = _npg_alone(cfg, tonic_hz, 12, ["H0", "T0"])
    p = periods(res, npg)
    if p.size < 4:
        raise ValueError(f"the NPG of this config does not cycle at {tonic_hz:g} Hz ({p.size + 1} cycle onsets)")
    return float(np.median(p[2:]))


def orbit_deviation(cfg, tonic_hz: float = 250.0, n_cycles: int = 12) -> np.ndarray:
    """``(n,)``: how far each cycle of ``cfg``'s NPG (alone, started from rest, constant tonic ``tonic_hz`` Hz) is
    from the network's periodic orbit, in ms: the largest difference, over every phase's onset (from the
    cycle's onset) and the period, from the last complete cycle of a run of ``n_cycles`` nominal cycles. Cycle 0
    is the one the starter spike opens. A regular tonic drive locks the NPG into its orbit after a transient
    whose length depends on where the starter spike (``CPGConfig.t_start``) falls between two tonic spikes
    (:func:`orbit_start`); at a rate whose period is no whole number of tonic intervals the orbit is not
    exactly periodic, and the deviation stays near a millisecond."""
    res, npg = _npg_alone(cfg, tonic_hz, n_cycles, phase_markers(cfg.n_phases))
    iv = phase_intervals(res, npg)
    on = iv[0][:, 0]
    if on.size < 4:
        raise ValueError(f"the NPG of this config does not cycle at {tonic_hz:g} Hz ({on.size} cycle onsets)")
    rel = np.full((on.size - 1, cfg.n_phases + 1), np.nan)
    for c in range(on.size - 1):
        for k in range(cfg.n_phases):
            s = iv[k][:, 0]
            s = s[(s >= on[c]) & (s < on[c + 1])]
            if s.size:
                rel[c, k] = s[0] - on[c]
        rel[c, -1] = on[c + 1] - on[c]
    dev = np.abs(rel - rel[-1]).max(axis=1)
    return np.where(np.isnan(dev), np.inf, dev)


def orbit_start(cfg, tonic_hz: float = 250.0, *, tol_ms: float = 1.0, n_cycles: int = 12) -> tuple[float, list]:
    """``(t_start, table)``: the starter spike's time (ms, on the grid, within one tonic interval from
    ``cfg.t_start``) from which ``cfg``'s NPG at ``tonic_hz`` enters its periodic orbit soonest (every cycle
    from then on within ``tol_ms`` of it, :func:`orbit_deviation`); among the times that enter in the same
    cycle, the middle of the longest run of them. ``table``: per time tried, ``(t_start, entry cycle or None,
    largest deviation in cycles 1..n-2)``. A regular drive only (a Poisson drive has no tonic phase)."""
    if cfg.tonic_kind != "regular":
        raise ValueError(f"orbit_start: CPGConfig.tonic_kind = {cfg.tonic_kind!r}; only a regular drive has an orbit")
    if cfg.tonic_jitter:
        raise ValueError(f"orbit_start: CPGConfig.tonic_jitter = {cfg.tonic_jitter!r}; only a clock-regular drive has "
                         "an orbit")
    if not (np.isfinite(tonic_hz) and tonic_hz > 0):
        raise ValueError(f"orbit_start: tonic_hz = {tonic_hz!r}; expected a rate > 0 Hz")
    h = cfg.resolution
    n = max(int(round(1000.0 / tonic_hz / h)), 1)
    times = np.round(cfg.t_start + h * np.arange(n), 10)
    table = []
    for ts in times:
        dev = orbit_deviation(cfg.replace(t_start=float(ts)), tonic_hz, n_cycles)
        late = np.flatnonzero(dev[1:] >= tol_ms)
        entry = int(late[-1] + 2) if late.size else 1
        table.append((float(ts), entry if entry < dev.size - 1 else None, float(dev[1:-1].max())))
    best = min(e for _, e, _ in table if e is not None) if any(e is not None for _, e, _ in table) else None
    if best is None:
        raise ValueError(f"orbit_start: the NPG never settles within {tol_ms} ms at {tonic_hz:g} Hz")
    runs, cur = [], []
    for i, (_, e, _) in enumerate(table):
        if e == best:
            cur.append(i)
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    run = max(runs, key=len)
    return table[run[len(run) // 2]][0], table


def motor_tonic_gain_for(cfg, tonic_hz=(250.0, 500.0)) -> float:
    """The ``CPGConfig.motor_tonic_gain`` that cancels the rate-dependent part of the motor neurons' mean PFN
    input between the tonic rates ``tonic_hz``: 1000 times the slope of 1/period (1/ms per Hz) of ``cfg``'s NPG
    (:func:`npg_period` at each rate)."""
    lo, hi = (float(r) for r in tonic_hz)
    if not (0 < lo < hi):
        raise ValueError(f"tonic_hz = {tonic_hz!r}: expected two tonic rates 0 < lo < hi (Hz)")
    return 1000.0 * (1.0 / npg_period(cfg, hi) - 1.0 / npg_period(cfg, lo)) / (hi - lo)
