"""A constructed readout: PFN->motor weights that play target patterns with one strong synapse per desired spike,
chosen from the PFN's own spike times. Constructed, not learned.

A motor neuron driven by many weak synapses fires where their sum crosses threshold: a change of the tonic rate
compresses those arrivals and raises their mean, and the count changes (the speed study in benchmarks/README.md).
Driven by one synapse strong enough to fire it alone (``weight_pa``, ~``latency_ms`` after the arrival) and
nothing else, the motor neuron fires once wherever that PFN neuron fires, at any rate: its count holds, and its
spike moves with that one PFN neuron's spike. What remains is the PFN's own timing residual between rates, which
the choice can weigh: among the PFN neurons that fire exactly once in every judged cycle at the reference rate
and at every calibration rate, the one chosen for a desired spike at ``t`` minimises
``|t_ref - (t - latency_ms)| + residual_weight * residual`` (``t_ref``: its arrival at the reference rate;
``residual``: its spread from cycle to cycle, or its largest time-normalised move at a calibration rate). ``residual_weight`` 0 aims as exactly as the
PFN allows at the reference rate; larger values trade that aim for timing that holds across rates.

Times: ms from the cycle's time 0 (the convention of :mod:`cpgjax.learn.upstream` and the targets); a neuron's
time in a cycle is its arrival (emission + delay) from the cycle's first step.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import targets as targets_mod
from .upstream import Upstream

#: PFN->motor weight that makes a resting NEST-default motor neuron fire exactly one spike (1000 pA: none,
#: 3000 pA: two; tests/test_sources.py), and the latency of that spike after the PFN spike's arrival
WEIGHT_PA = 2000.0
LATENCY_MS = 2.7


class CycleMap(NamedTuple):
    """Per PFN neuron over some cycles of one upstream run: the median arrival time from the cycle's time 0 (ms,
    NaN: not once in every cycle), whether it arrived exactly once in every cycle, the spread of those arrivals
    from cycle to cycle (ms), and the median period (ms)."""

    time_ms: np.ndarray  # (n_pfn,)
    reliable: np.ndarray  # (n_pfn,) bool
    spread_ms: np.ndarray  # (n_pfn,) max - min over the cycles (inf where not reliable)
    period_ms: float


def cycle_map(up: Upstream, cycles) -> CycleMap:
    """Each PFN neuron's arrival in ``cycles`` (indices into ``up``'s complete cycles)."""
    cycles = np.atleast_1d(np.asarray(cycles, np.int64))
    if cycles.size == 0 or (cycles < 0).any() or (cycles >= up.n_cycles).any():
        raise ValueError(f"cycles {cycles.tolist()} must index the {up.n_cycles} complete cycles of the upstream run")
    h, arr = up.resolution, up.steps + up.delay_steps
    t = np.full((cycles.size, up.n_pfn), np.nan)
    n = np.zeros((cycles.size, up.n_pfn), np.int64)
    for j, c in enumerate(cycles):
        s0, s1 = int(up.onsets[c]) - 1, int(up.onsets[c + 1]) - 1
        m = (arr >= s0) & (arr < s1)
        np.add.at(n[j], up.rows[m], 1)
        t[j, up.rows[m]] = (arr[m] - s0) * h
    once = (n == 1).all(axis=0)
    tt = np.where(once, t, 0.0)  # every cycle has the one arrival where once holds
    spread = np.where(once, tt.max(axis=0) - tt.min(axis=0), np.inf)
    med = np.where(once, np.median(tt, axis=0), np.nan)
    return CycleMap(med, once, spread, float(np.median(np.diff(up.onsets)[cycles]) * h))


def construct_readout(ref: Upstream, targets: targets_mod.Targets, pfn_sign, *, cycles, others=(),
                      latency_ms: float = LATENCY_MS, weight_pa: float = WEIGHT_PA, residual_weight: float = 0.0,
                      end_guard_ms: float = 1.0, aim_window_ms: float | None = None):
    """Weights ``(B, n_pfn, max n_motor)`` (float32) that play each target of ``targets`` with one synapse of
    ``weight_pa`` per desired spike (every other weight 0), from excitatory PFN neurons only (``pfn_sign``
    ``(n_pfn,)``: +1 excitatory); and a dict of how well the choice could aim.

    ``ref``: the upstream at the rate the targets are given at; ``cycles``: the cycles it is read in (the judged
    ones); ``others``: upstreams at calibration rates, read in the same cycles. Every candidate fires exactly once
    per cycle in all of them. Its residual is the larger of its spread from cycle to cycle at ``ref`` and its
    largest move at another rate (the median over the cycles there, time-normalised: at a rate whose period is no
    whole number of tonic periods, the tonic's phase moves from cycle to cycle). A desired spike is aimed no later
    than ``end_guard_ms`` before the cycle's end, and only at neurons whose motor spike comes before it: a spike
    that slips past the end counts in the next cycle (a wrong count in both). ``aim_window_ms``: instead of the
    weighted sum, the candidate of least residual among those that aim within this much (the nearest where none
    does)."""
    if not (np.isfinite(weight_pa) and weight_pa > 0):
        raise ValueError(f"weight_pa = {weight_pa!r}: expected an excitatory weight > 0 pA")
    for name, v in (("latency_ms", latency_ms), ("residual_weight", residual_weight), ("end_guard_ms", end_guard_ms),
                    ("aim_window_ms", 0.0 if aim_window_ms is None else aim_window_ms)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} = {v!r}: expected a finite number >= 0")
    sign = np.asarray(pfn_sign)
    if sign.shape != (ref.n_pfn,):
        raise ValueError(f"pfn_sign has shape {sign.shape}; expected ({ref.n_pfn},)")
    base = cycle_map(ref, cycles)
    ok = base.reliable & (sign > 0)
    residual = np.where(base.reliable, base.spread_ms, np.inf)
    for up in others:
        m = cycle_map(up, cycles)
        ok &= m.reliable
        residual = np.maximum(residual, np.abs(m.time_ms * base.period_ms / m.period_ms - base.time_ms))
    cand = np.flatnonzero(ok)
    if cand.size == 0:
        raise ValueError("no PFN neuron fires exactly once per cycle at every rate given: nothing to build a readout on")
    W = np.zeros((targets.n_targets, ref.n_pfn, int(targets.n_motor.max(initial=0))), np.float32)
    aim, used = [], []
    t_c, r_c = base.time_ms[cand], residual[cand]
    last = base.period_ms - end_guard_ms
    late = np.where(t_c + latency_ms > last, np.inf, 0.0)  # its motor spike would slip into the next cycle
    for b in range(targets.n_targets):
        for i, ts in enumerate(targets.of(b)):
            for t in ts:
                off = np.abs(t_c - (min(t, last) - latency_ms)) + late
                near = off <= (aim_window_ms if aim_window_ms is not None else -1.0)
                k = int(np.argmin(np.where(near, r_c, np.inf))) if near.any() else \
                    int(np.argmin(off + residual_weight * r_c))
                W[b, cand[k], i] = weight_pa
                aim.append(t_c[k] + latency_ms - t)
                used.append(r_c[k])
    aim, used = np.abs(np.asarray(aim)), np.asarray(used)

    def stats(x):
        return {"median_ms": float(np.median(x)), "p90_ms": float(np.percentile(x, 90)), "max_ms": float(x.max())} \
            if x.size else None

    return W, {"candidates": int(cand.size), "share_of_pfn": float(cand.size / ref.n_pfn),
               "aim_error": stats(aim), "residual_of_chosen": stats(used), "latency_ms": latency_ms,
               "weight_pa": weight_pa, "residual_weight": residual_weight, "end_guard_ms": end_guard_ms,
               "aim_window_ms": aim_window_ms}


__all__ = ["WEIGHT_PA", "LATENCY_MS", "CycleMap", "cycle_map", "construct_readout"]
