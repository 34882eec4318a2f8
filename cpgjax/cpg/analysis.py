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


def npg_period(cfg, tonic_hz: float) -> float:
    """Median period (ms) of ``cfg``'s NPG alone at a constant tonic ``tonic_hz`` (Hz): a run of 12 nominal cycles,
    from its third cycle on. The PFN and the motor pool feed nothing back to the NPG, so this is the whole
    network's period, at a fraction of the cost."""
    from .builder import build_cpg
    from ..sim.engine import Simulator
    from ..sim.inputs import RateSchedule

    npg = build_cpg(cfg.replace(pfn_size=0, n_joints=0, w_tonic_pfn=0.0, motor_tonic_gain=0.0))
    t = cfg.run_ms(12, tonic_hz, margin=1.0)
    res = Simulator(npg.net, npg.inputs(t, tonic=RateSchedule.constant(tonic_hz)), record_spikes=["H0", "T0"]).run(t)
    p = periods(res, npg)
    if p.size < 4:
        raise ValueError(f"the NPG of this config does not cycle at {tonic_hz:g} Hz ({p.size + 1} cycle onsets)")
    return float(np.median(p[2:]))


def motor_tonic_gain_for(cfg, tonic_hz=(250.0, 500.0)) -> float:
    """The ``CPGConfig.motor_tonic_gain`` that cancels the rate-dependent part of the motor neurons' mean PFN
    input between the tonic rates ``tonic_hz``: 1000 times the slope of 1/period (1/ms per Hz) of ``cfg``'s NPG
    (:func:`npg_period` at each rate)."""
    lo, hi = (float(r) for r in tonic_hz)
    if not (0 < lo < hi):
        raise ValueError(f"tonic_hz = {tonic_hz!r}: expected two tonic rates 0 < lo < hi (Hz)")
    return 1000.0 * (1.0 / npg_period(cfg, hi) - 1.0 / npg_period(cfg, lo)) / (hi - lo)
