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

import functools
from typing import NamedTuple

import numpy as np

from ..util.values import MAX_RATE_HZ, is_rate
from . import targets as targets_mod
from .upstream import Upstream

#: PFN->motor weight that makes a resting NEST-default motor neuron fire exactly one spike (1000 pA: none,
#: 3000 pA: two; tests/test_sources.py), and the latency of that spike after the PFN spike's arrival
WEIGHT_PA = 2000.0
LATENCY_MS = 2.7


#: the weights a one-spike synapse may take when its latency is tuned (``tune_latency``): a resting motor neuron
#: fires once from about 1175 pA (latency 5.7 ms) to about 2850 pA (2.0 ms), 3000 pA fires it twice. The range
#: keeps a margin from both edges: 1250 pA (4.8 ms) is 6% above the least weight that fires, and 2600 pA (2.2 ms)
#: 10% below the two-spike edge. A neuron not quite at rest is the risk there (measured: 2725 pA fired twice 20 ms
#: after a 1305 pA spike, whose late spike leaves charge behind), which ``TUNE_GAP_MS`` keeps out. 1250 rather than
#: 1400 pA (4.0 ms) widens the latency window from 1.8 to 2.6 ms: on the paper's 256 random targets the
#: construction then aims 78% of desired spikes within 1 ms instead of 74%, and its chosen PFN neurons move less
#: across rates (median 3.38 against 3.43 ms)
TUNE_PA = (1250.0, 2600.0)
#: a desired spike with another of the same neuron within this much (ms, before or after) keeps the untuned weight:
#: the neuron is not at rest there (about 3 membrane time constants), and the latency curve does not hold
TUNE_GAP_MS = 30.0
#: a group's members (``construct_readout(group=...)``) arrive within this much (ms) of the first one chosen: the
#: motor neuron's synaptic current (2 ms alpha) then sums them into one spike near their mean arrival
GROUP_SPAN_MS = 3.0
#: ``construct_readout(window_ends_ms=...)``: two spikes of one motor neuron are played at least this far apart
#: (ms) at the reference rate, as the encoder's 5 ms margins keep them: 6.4 ms at 600 Hz on the walking CPG, where
#: ``WINDOW_WEIGHT_PA`` still fires one spike per arrival (from 4.5 ms apart)
WINDOW_GAP_MS = 10.0
#: the one-spike weight of a readout aimed at windows (``construct_walk(aim="window")``): a motor neuron playing a
#: run of consecutive windows gets one arrival per window, which a fast rate brings within a few ms of each other.
#: Measured (the engine, float64, eight arrivals at equal intervals on a resting NEST-default neuron): 2000 pA
#: (``WEIGHT_PA``) fires 9-11 spikes for the eight at every interval of 4-12 ms (the alpha current outlasts the
#: 2 ms refractory period and adds to the next arrival's), exactly eight from 12.5 ms; 1500 pA exactly eight at
#: every interval from 4.5 ms. Its latency from rest is 3.6 ms (:func:`latency_curve`)
WINDOW_WEIGHT_PA = 1500.0
#: ``construct_readout(window_ends_ms=...)``: a candidate whose motor spike stays this far (ms) inside its window at
#: every rate counts as safe; among the safe ones the least used is chosen, so that one window's count is not
#: carried by one PFN neuron alone
WINDOW_SAFE_MS = 4.0
#: how the rates' timings are compared (:func:`construct_readout`)
NORMALISE = ("cycle", "phase")


@functools.lru_cache(maxsize=4)
def latency_curve(resolution: float = 0.1, lo_pa: float = TUNE_PA[0], hi_pa: float = TUNE_PA[1],
                  step_pa: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """``(weights_pa, latency_ms)``: the latency of a resting motor neuron's (NEST defaults) one spike after a
    single PFN arrival of each weight, simulated in float64 by the engine, on the ``resolution`` grid; the latency
    falls with the weight. Only weights that give exactly one spike are listed."""
    from ..sim.engine import Simulator
    from ..sim.inputs import Inputs
    from ..sim.network import NetworkBuilder
    from ..sim.neuron import make_params

    w = np.arange(lo_pa, hi_pa + step_pa / 2, step_pa)
    b = NetworkBuilder(resolution)
    m = b.add("m", make_params(w.size))
    inp = Inputs()
    t0, delay = 10.0, 1.0
    for i, wi in enumerate(w):
        inp.add_spike_generator([t0], m[i:i + 1], float(wi), delay, resolution)
    r = Simulator(b.build(), inp, x64=True).run(40.0)
    counts = np.bincount(np.asarray(r.senders) - int(m[0]), minlength=w.size)
    first = np.full(w.size, np.nan)
    for i in range(w.size):
        first[i] = np.asarray(r.times)[np.asarray(r.senders) == int(m[0]) + i].min(initial=np.inf)
    keep = counts == 1
    return w[keep], np.round(first[keep] - (t0 + delay), 6)


class CycleMap(NamedTuple):
    """Per PFN neuron over some cycles of one upstream run: the median arrival time from the cycle's time 0 (ms,
    NaN: not once in every cycle), whether it arrived exactly once in every cycle, the spread of those arrivals
    from cycle to cycle (ms), and the median period (ms)."""

    time_ms: np.ndarray  # (n_pfn,)
    reliable: np.ndarray  # (n_pfn,) bool
    spread_ms: np.ndarray  # (n_pfn,) max - min over the cycles (inf where not reliable)
    period_ms: float


def phase_frame(up: Upstream, cycles) -> tuple:
    """Each phase's median onset (ms from the cycle's time 0) and median duration (ms; the last to the next
    cycle's onset) over ``cycles`` of ``up``: ``(onsets (K,), durations (K,))``, a frame for
    :func:`cycle_map`'s phase normalisation."""
    cycles = _cycles(up, cycles)
    if up.phase_onsets.shape[0] < up.n_cycles:
        raise ValueError("this upstream run has no phase onsets (phase_onsets): simulate it with simulate_upstream")
    on = up.phase_onsets[cycles].astype(np.float64)
    if (on < 0).any():
        raise ValueError(f"a phase did not start in every one of the cycles {cycles.tolist()}")
    ends = np.column_stack([on[:, 1:], up.onsets[cycles + 1]])
    h = up.resolution
    return (np.median(on - on[:, :1], axis=0) * h, np.median(ends - on, axis=0) * h)


def _cycles(up: Upstream, cycles) -> np.ndarray:
    cycles = np.atleast_1d(np.asarray(cycles, np.int64))
    if cycles.size == 0 or (cycles < 0).any() or (cycles >= up.n_cycles).any():
        raise ValueError(f"cycles {cycles.tolist()} must index the {up.n_cycles} complete cycles of the upstream run")
    return cycles


def cycle_map(up: Upstream, cycles, frame=None, latency_ms: float = 0.0) -> CycleMap:
    """Each PFN neuron's arrival in ``cycles`` (indices into ``up``'s complete cycles), plus ``latency_ms`` (the
    motor spike it would cause that much after the arrival: a latency that does not scale with the rate, added
    before the time is normalised). ``frame``: a
    :func:`phase_frame` (of the reference run) to normalise each phase apart: an arrival ``d`` ms after phase
    ``k``'s onset in its cycle (the last phase started by then) is placed at ``frame`` onset ``k`` plus ``d``
    scaled by ``frame`` duration ``k`` over that phase's median duration in this run (what the phase-anchored
    decoder does); ``period_ms`` is then the frame's cycle. None: ms from each cycle's time 0."""
    cycles = _cycles(up, cycles)
    h, arr = up.resolution, up.steps + up.delay_steps
    if frame is not None:
        f_on, f_dur = (np.asarray(x, np.float64) for x in frame)
        _, dur = phase_frame(up, cycles)
        if f_on.shape != dur.shape:
            raise ValueError(f"frame has {f_on.size} phases; this run has {dur.size}")
    t = np.full((cycles.size, up.n_pfn), np.nan)
    n = np.zeros((cycles.size, up.n_pfn), np.int64)
    for j, c in enumerate(cycles):
        s0, s1 = int(up.onsets[c]) - 1, int(up.onsets[c + 1]) - 1
        m = (arr >= s0) & (arr < s1)
        np.add.at(n[j], up.rows[m], 1)
        if frame is None:
            t[j, up.rows[m]] = (arr[m] - s0) * h + latency_ms
        else:
            ph_on = up.phase_onsets[c] - 1  # (K,) steps
            k = np.clip(np.searchsorted(ph_on, arr[m], side="right") - 1, 0, None)
            t[j, up.rows[m]] = f_on[k] + ((arr[m] - ph_on[k]) * h + latency_ms) * f_dur[k] / dur[k]
    once = (n == 1).all(axis=0)
    tt = np.where(once, t, 0.0)  # every cycle has the one arrival where once holds
    spread = np.where(once, tt.max(axis=0) - tt.min(axis=0), np.inf)
    med = np.where(once, np.median(tt, axis=0), np.nan)
    period = float(np.sum(frame[1])) if frame is not None else float(np.median(np.diff(up.onsets)[cycles]) * h)
    return CycleMap(med, once, spread, period)


def construct_readout(ref: Upstream, targets: targets_mod.Targets, pfn_sign, *, cycles, others=(),
                      latency_ms: float = LATENCY_MS, weight_pa: float = WEIGHT_PA, residual_weight: float = 0.0,
                      end_guard_ms: float = 1.0, aim_window_ms: float | None = None, tune_latency: bool = False,
                      normalise: str = "cycle", tune_pa: tuple[float, float] = TUNE_PA, mirror=None,
                      motor_timing: bool = False, group: int = 1, group_span_ms: float = GROUP_SPAN_MS,
                      window_ends_ms=None, window_safe_ms: float = WINDOW_SAFE_MS):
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
    does). Each desired spike of a neuron gets a PFN neuron of its own. ``tune_latency``: each synapse's weight
    is set within ``tune_pa`` (pA, default ``TUNE_PA``) so that its one motor spike lands on the desired time
    (:func:`latency_curve`: 2.2-4.8 ms after the arrival over ``TUNE_PA``), so any candidate arriving in that
    window aims exactly and the choice among them is by residual alone (``weight_pa`` and ``latency_ms`` then only name the default, kept by a desired spike
    with another of its neuron within ``TUNE_GAP_MS``). ``normalise``: ``cycle`` compares the rates in time
    normalised over the whole cycle; ``phase`` normalises each phase apart (:func:`cycle_map` in ``ref``'s
    :func:`phase_frame`), as a decoder anchored at every phase's onset reads the pattern. ``mirror``: None, or
    ``(n_pfn,)`` the PFN neuron that plays each one's part half a cycle on (:func:`cpgjax.cpg.builder.mirror_pfn`,
    on a CPG with ``mirror_halves``): a candidate then needs its mirror to be one too, and its residual is the
    larger of the two's and of how far, at ``ref`` and at every calibration rate, the mirror's arrival is from
    half a cycle after its own (the tonic input's grid falls differently on the two halves of a cycle).
    ``motor_timing``: the residual compares the motor spikes a candidate would cause (its arrival plus
    ``latency_ms``, which does not shrink with the cycle: at 600 Hz on the walking layout a perfectly scaling
    arrival puts its motor spike 1.6 ms late, time-normalised) instead of the arrivals. ``group``: each desired
    spike is played by this many PFN neurons, each with ``weight_pa / group`` (alone each stays below threshold;
    together, arriving within ``group_span_ms`` of the first one chosen, they fire the motor neuron as one
    synapse of ``weight_pa`` would at their mean arrival): the first is chosen as for one synapse (the best
    one with ``group - 1`` free candidates within the span), each next one greedily, so that the group's mean
    arrival aims best and the group's signed moves across rates (and its mirrors' offsets) cancel; its residual
    is the largest |mean move| (or the members' mean spread from cycle to cycle at ``ref``, if larger). With
    ``group`` 1 the choice is the one-synapse choice above. Measured on the walking CPG (benchmarks/HISTORY.md):
    neighbours in time move alike, so the moves hardly cancel, and where the members drift apart at another
    rate their sum fires late or not at all; worse than one synapse at the fast rates.

    ``window_ends_ms``: None, or ``(n_windows,)`` the ends of a population code's counting windows in ``ref``'s
    cycle (ms, increasing; the first starts at 0): each desired spike then only names its window, not its time
    (a count decoder reads no more), and is played by the candidate whose motor spike (arrival plus
    ``latency_ms``, time-normalised as ``motor_timing`` does: implied) stays deepest inside that window at ``ref``
    (its spread from cycle to cycle included) and at every calibration rate (its signed moves, and its mirror's,
    half a cycle on), ``window_safe_ms`` deep counting as safe: among the safe ones the one used least so far, so
    that a window's count is spread over several PFN neurons. Two spikes of one motor neuron are played at least
    ``WINDOW_GAP_MS`` apart. A weight of ``WINDOW_WEIGHT_PA`` (with its ``latency_ms``) keeps one spike per arrival
    where a fast rate packs a neuron's spikes close (``construct_walk(aim="window")`` passes both). The aim error
    reported is then how far each played spike lies from its desired time, and ``window_margin`` the depth reached
    (negative: outside its window at some rate)."""
    if normalise not in NORMALISE:
        raise ValueError(f"normalise {normalise!r}: expected one of {NORMALISE}")
    if isinstance(group, bool) or not isinstance(group, (int, np.integer)) or group < 1:
        raise ValueError(f"group = {group!r}: expected a whole number of PFN neurons per desired spike >= 1")
    if group > 1 and (tune_latency or aim_window_ms is not None):
        raise ValueError("group > 1 with tune_latency or aim_window_ms: both choose one synapse per spike; "
                         "choose one of the two")
    if window_ends_ms is not None:
        ends = np.asarray(window_ends_ms, np.float64)
        if ends.ndim != 1 or ends.size == 0 or not np.isfinite(ends).all() or ends[0] <= 0 or (np.diff(ends) <= 0).any():
            raise ValueError(f"window_ends_ms: expected increasing window ends > 0 ms, got {ends.tolist()[:8]}")
        if group > 1 or tune_latency or aim_window_ms is not None:
            raise ValueError("window_ends_ms with group > 1, tune_latency or aim_window_ms: the window choice plays "
                             "one synapse of weight_pa per spike; choose one of them")
        if not (np.isfinite(window_safe_ms) and window_safe_ms >= 0):
            raise ValueError(f"window_safe_ms = {window_safe_ms!r}: expected a finite depth >= 0 (ms)")
    if not (np.isfinite(group_span_ms) and group_span_ms > 0):
        raise ValueError(f"group_span_ms = {group_span_ms!r}: expected a finite number > 0 (ms)")
    if not (np.isfinite(weight_pa) and weight_pa > 0):
        raise ValueError(f"weight_pa = {weight_pa!r}: expected an excitatory weight > 0 pA")
    for name, v in (("latency_ms", latency_ms), ("residual_weight", residual_weight), ("end_guard_ms", end_guard_ms),
                    ("aim_window_ms", 0.0 if aim_window_ms is None else aim_window_ms)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} = {v!r}: expected a finite number >= 0")
    try:
        lo_pa, hi_pa = (float(x) for x in tune_pa)
    except (TypeError, ValueError):
        lo_pa = hi_pa = float("nan")
    if not (np.isfinite(lo_pa) and np.isfinite(hi_pa) and 0 < lo_pa < hi_pa):
        raise ValueError(f"tune_pa = {tune_pa!r}: expected two weights 0 < low < high (pA)")
    sign = np.asarray(pfn_sign)
    if sign.shape != (ref.n_pfn,):
        raise ValueError(f"pfn_sign has shape {sign.shape}; expected ({ref.n_pfn},)")
    frame = phase_frame(ref, cycles) if normalise == "phase" else None
    base = cycle_map(ref, cycles, frame)
    motor_timing = bool(motor_timing or window_ends_ms is not None)  # a window holds motor spikes
    lat = latency_ms if motor_timing else 0.0
    base_m = cycle_map(ref, cycles, frame, lat) if motor_timing else base  # what the residual compares
    ok = base.reliable & (sign > 0)
    spread = np.where(base.reliable, base.spread_ms, np.inf)
    maps = [cycle_map(up, cycles, frame, lat) for up in others]
    moves = [m.time_ms * base.period_ms / m.period_ms - base_m.time_ms for m in maps]  # signed, (n_pfn,) each
    for m in maps:
        ok &= m.reliable
    if mirror is not None:
        mp = np.asarray(mirror)
        if mp.shape != (ref.n_pfn,) or not np.array_equal(np.sort(mp), np.arange(ref.n_pfn)):
            raise ValueError(f"mirror: expected a permutation of the {ref.n_pfn} PFN neurons, got shape {mp.shape}")
        ok &= ok[mp]
        spread = np.maximum(spread, spread[mp])
        moves += [d[mp] for d in moves]
        offs = []
        for m in (base_m, *maps):
            P = m.period_ms
            off = np.mod(m.time_ms[mp] - m.time_ms, P) - P / 2  # (n_pfn,) the mirror's arrival less half a cycle on
            offs.append(np.where(np.isfinite(off), off * base.period_ms / P, np.inf))
        # the window choice: where the mirror's spike lands against its window half a cycle on, at each rate
        sides = moves[: len(maps)] + [offs[0]] + [d + o for d, o in zip(moves[: len(maps)], offs[1:])]
        moves += offs
    F = np.asarray(moves, np.float64).reshape(len(moves), ref.n_pfn)  # (n_features, n_pfn) signed moves (ms)
    F_win = F if mirror is None else np.asarray(sides, np.float64).reshape(len(sides), ref.n_pfn)
    residual = np.maximum(spread, np.abs(F).max(axis=0, initial=0.0))
    cand = np.flatnonzero(ok)
    if cand.size == 0:
        raise ValueError("no PFN neuron fires exactly once per cycle at every rate given: nothing to build a readout on")
    W = np.zeros((targets.n_targets, ref.n_pfn, int(targets.n_motor.max(initial=0))), np.float32)
    aim, used = [], []
    t_c, r_c, F_c, s_c = base.time_ms[cand], residual[cand], F[:, cand], spread[cand]
    last = base.period_ms - end_guard_ms
    if tune_latency:
        curve_w, curve_lat = latency_curve(ref.resolution, lo_pa, hi_pa)
        lat_lo, lat_hi = float(curve_lat.min()), float(curve_lat.max())
    else:
        lat_lo = lat_hi = latency_ms
    if window_ends_ms is not None:
        W, aim, depth, chosen = _window_choice(targets, W, cand, t_c + latency_ms, F_win[:, cand], s_c, ends,
                                               last, base.period_ms, weight_pa, window_safe_ms)
        used = list(r_c[chosen])
    else:  # each desired spike aimed at its time
        for b in range(targets.n_targets):
            for i, ts in enumerate(targets.of(b)):
                taken = np.zeros(cand.size)  # inf where a PFN neuron already plays one of this neuron's spikes
                for t in ts:
                    tune = tune_latency and np.sum(np.abs(np.asarray(ts) - t) < TUNE_GAP_MS) == 1  # alone near t
                    lo, hi = (lat_lo, lat_hi) if tune else (latency_ms, latency_ms)
                    want = min(t, last) - t_c  # the latency that would aim it exactly
                    late = np.where(t_c + lo > last, np.inf, 0.0)  # its motor spike would slip into the next cycle
                    off = np.maximum(np.maximum(lo - want, want - hi), 0.0) + late + taken
                    near = off <= (aim_window_ms if aim_window_ms is not None else -1.0)
                    score = off + residual_weight * r_c
                    k = int(np.argmin(np.where(near, r_c, np.inf))) if near.any() else int(np.argmin(score))
                    if not np.isfinite(off[k]):
                        raise ValueError(f"target {b}, motor neuron {i}: no PFN neuron left for its spike at "
                                         f"{t:.1f} ms "
                                         f"(each of its {len(ts)} spikes needs one of the {cand.size} candidates)")
                    if group > 1:  # the best first member (by score) that has room for a group around it
                        ks = None
                        for k in np.argsort(score, kind="stable")[: int(np.isfinite(score).sum())]:
                            ks, r_g = _grow_group(int(k), group, want - lo, t_c, F_c, s_c, taken + late,
                                                  group_span_ms, residual_weight)
                            if ks is not None:
                                break
                        if ks is None:
                            raise ValueError(f"target {b}, motor neuron {i}: no {group} PFN neurons left within "
                                             f"{group_span_ms:g} ms for its spike at {t:.1f} ms")
                        W[b, cand[ks], i] = weight_pa / group
                        taken[ks] = np.inf
                        aim.append(float(np.mean(t_c[ks])) + lo - t)
                        used.append(r_g)
                        continue
                    lat = float(np.clip(want[k], lo, hi))
                    if tune:  # the weight whose latency is nearest the one wanted
                        j = np.flatnonzero(np.abs(curve_lat - lat) == np.abs(curve_lat - lat).min())
                        j = int(j[j.size // 2])  # the middle of the weights that give it: away from both edges
                        W[b, cand[k], i], lat = curve_w[j], float(curve_lat[j])
                    else:
                        W[b, cand[k], i] = weight_pa
                    taken[k] = np.inf  # one synapse plays one spike: two spikes on one would merge into one
                    aim.append(t_c[k] + lat - t)
                    used.append(r_c[k])
    aim, used = np.abs(np.asarray(aim)), np.asarray(used)

    def stats(x):
        return {"median_ms": float(np.median(x)), "p90_ms": float(np.percentile(x, 90)), "max_ms": float(x.max()),
                "share_within_1ms": float(np.mean(x <= 1.0))} \
            if x.size else None

    return W, {"candidates": int(cand.size), "share_of_pfn": float(cand.size / ref.n_pfn),
               "aim_error": stats(aim), "residual_of_chosen": stats(used), "latency_ms": latency_ms,
               "weight_pa": weight_pa, "residual_weight": residual_weight, "end_guard_ms": end_guard_ms,
               "aim_window_ms": aim_window_ms, "tune_latency": tune_latency, "normalise": normalise,
               "motor_timing": bool(motor_timing), "group": int(group),
               **({"group_span_ms": float(group_span_ms)} if group > 1 else {}),
               **({"window_margin": {**stats(depth), "share_outside": float(np.mean(depth <= 0)),
                                     "share_safe": float(np.mean(depth >= window_safe_ms))},
                   "window_safe_ms": float(window_safe_ms), "pfn_neurons_used": int((W != 0).any(axis=2).sum())}
                  if window_ends_ms is not None else {})}


def _window_choice(targets, W, cand, p0, F_c, s_c, ends, last, period, weight_pa, safe_ms):
    """The window choice of :func:`construct_readout` (``window_ends_ms``): ``(W, aim (n,), depth (n,), chosen
    (n,))``, per desired spike its played spike's offset from the desired time, its depth inside its window and
    its candidate's index. ``p0`` ``(n_cand,)``: each candidate's motor spike at the reference rate (ms); ``F_c``
    ``(n_features, n_cand)`` its signed moves; ``s_c`` its spread from cycle to cycle; ``last``: the latest motor
    spike kept in the cycle."""
    starts = np.append(0.0, ends[:-1])
    late = np.maximum.reduce([s_c, F_c.max(axis=0, initial=0.0), np.zeros_like(s_c)])  # how far it may come later
    early = np.maximum.reduce([s_c, (-F_c).max(axis=0, initial=0.0), np.zeros_like(s_c)])
    uses = np.zeros(p0.size)
    aim, depth, chosen = [], [], []
    for b in range(targets.n_targets):
        for i, ts in enumerate(targets.of(b)):
            played = []
            for t in ts:
                w = int(np.searchsorted(ends, t - 1e-9))  # windows (start, end]
                if w >= ends.size:
                    raise ValueError(f"target {b}, motor neuron {i}: its spike at {t:.1f} ms lies past the last "
                                     f"window's end ({ends[-1]:.1f} ms)")
                d = np.minimum(p0 - early - starts[w], ends[w] - p0 - late)
                bar = p0 > last
                for q in played:  # this neuron's spikes played already: apart by WINDOW_GAP_MS, around the cycle too
                    gap = np.abs(p0 - q)
                    bar |= np.minimum(gap, period - gap) < WINDOW_GAP_MS
                d = np.where(bar, -np.inf, d)
                safe = d >= safe_ms
                k = int(np.argmin(np.where(safe, uses - d * 1e-6, np.inf))) if safe.any() else int(np.argmax(d))
                if not np.isfinite(d[k]):
                    raise ValueError(f"target {b}, motor neuron {i}: no PFN neuron left for its spike in the window "
                                     f"({starts[w]:.1f}, {ends[w]:.1f}] ms ({WINDOW_GAP_MS:g} ms from its others)")
                W[b, cand[k], i] = weight_pa
                uses[k] += 1
                played.append(p0[k])
                aim.append(p0[k] - t)
                depth.append(d[k])
                chosen.append(k)
    return W, aim, np.asarray(depth), np.asarray(chosen, np.int64)


def _grow_group(first: int, size: int, want, t_c, F_c, s_c, barred, span_ms: float, residual_weight: float):
    """``(members, residual)`` of one desired spike's group of ``size`` candidates (indices into the candidate
    arrays), grown greedily from ``first``: each next member is the one, among those not ``barred`` (inf) and
    arriving within ``span_ms`` of ``first``, that minimises the group's |mean aim error| (``want``: the arrival
    that aims exactly, less each arrival; ``t_c`` the arrivals) plus ``residual_weight`` times its residual (the
    larger of the largest |mean signed move| over ``F_c`` ``(n_features, n_cand)`` and the members' mean
    ``s_c`` spread). ``(None, None)`` when too few candidates are left."""
    target = float(t_c[first] + want[first])  # the arrival that aims exactly
    free = np.isfinite(barred) & (np.abs(t_c - t_c[first]) <= span_ms)
    free[first] = False
    ks, sum_t, sum_f, sum_s = [first], float(t_c[first]), F_c[:, first].copy(), float(s_c[first])
    for n in range(2, size + 1):
        if not free.any():
            return None, None
        idx = np.flatnonzero(free)
        aim = np.abs((sum_t + t_c[idx]) / n - target)
        res = np.maximum(np.abs((sum_f[:, None] + F_c[:, idx]) / n).max(axis=0, initial=0.0), (sum_s + s_c[idx]) / n)
        j = int(idx[np.argmin(aim + residual_weight * res)])
        ks.append(j)
        free[j] = False
        sum_t, sum_s = sum_t + float(t_c[j]), sum_s + float(s_c[j])
        sum_f += F_c[:, j]
    r = max(float(np.abs(sum_f / size).max(initial=0.0)), sum_s / size)
    return np.asarray(ks), r


def played_targets(ref: Upstream, W, cycles, *, normalise: str = "cycle", latency_ms: float = LATENCY_MS):
    """The motor spikes a one-synapse readout ``W`` ``(B, n_pfn, n_motor)`` plays at ``ref``'s rate, as
    :class:`~cpgjax.learn.targets.Targets`: each nonzero weight's PFN neuron's median arrival in ``cycles``
    (normalised as ``construct_readout``'s ``normalise``) plus ``latency_ms``, on the grid."""
    if normalise not in NORMALISE:
        raise ValueError(f"normalise {normalise!r}: expected one of {NORMALISE}")
    frame = phase_frame(ref, cycles) if normalise == "phase" else None
    base = cycle_map(ref, cycles, frame)
    W = np.asarray(W)
    b, n, i = np.nonzero(W)
    t = base.time_ms[n] + latency_ms
    if not np.isfinite(t).all():
        raise ValueError("W has a synapse from a PFN neuron that does not fire once in every one of the cycles")
    h = ref.resolution
    t = np.round(t / h) * h
    o = np.lexsort((t, i, b))
    return targets_mod.validate(targets_mod.Targets(np.full(W.shape[0], W.shape[2], np.int64), b[o], i[o], t[o]),
                                cycle_ms=base.period_ms)


def calibration_upstreams(cfg, calibrate_hz, cycles) -> list:
    """The upstream runs (:func:`cpgjax.learn.upstream.simulate_upstream`) of ``cfg`` at each tonic rate of
    ``calibrate_hz``, each long enough for the cycles ``cycles``; a rate out of range is a ValueError naming it."""
    from ..sim.inputs import RateSchedule
    from .upstream import simulate_upstream

    bad = [r for r in calibrate_hz if not is_rate(r)]
    if bad:
        raise ValueError(f"calibrate_hz {bad}: expected tonic rates in (0, {MAX_RATE_HZ:g}] Hz")
    n = max(int(c) for c in cycles) + 3
    return [simulate_upstream(cfg, cfg.run_ms(n, float(r)), tonic=RateSchedule.constant(float(r))) for r in calibrate_hz]


def constructed_start(problem, *, calibrate_hz=(300.0, 400.0, 500.0, 600.0), cycles=None, residual_weight: float = 0.75,
                      tune_latency: bool = True, **kw):
    """``(problem, info)``: ``problem`` (:class:`cpgjax.learn.layout.Problem`, one network instance) starting every
    target from a constructed readout (``start_weights``) and with ``support_only`` on, so that the trainer's rule
    then tunes the constructed synapses' weights only. The readout is built on the problem's upstream at its
    first tonic rate, in ``cycles`` (default: the training cycles), with the PFN's timing measured at
    ``calibrate_hz`` (a property of the network: no target is given at those rates); ``residual_weight``,
    ``tune_latency`` and ``kw`` go to :func:`construct_readout`."""
    if not problem.shared:
        raise ValueError(f"a constructed start needs one network instance; this problem has {problem.seeds.size}")
    tc, cfg = problem.train_config, problem.cpg_config
    if cycles is None:
        cycles = list(range(tc.skip_cycles, tc.skip_cycles + tc.train_cycles))
    rates = [float(r) for r in calibrate_hz]
    others = calibration_upstreams(cfg, rates, cycles)
    W, info = construct_readout(problem.upstreams[0][0], problem.targets, problem.pfn_sign[0], cycles=cycles,
                                others=others, residual_weight=residual_weight, tune_latency=tune_latency, **kw)
    info = {**info, "calibration_rates_hz": rates, "cycles": [int(c) for c in cycles]}
    return problem._replace(start_weights=W, train_config=tc.replace(support_only=True)), info


__all__ = ["WEIGHT_PA", "LATENCY_MS", "WINDOW_WEIGHT_PA", "TUNE_PA", "TUNE_GAP_MS", "GROUP_SPAN_MS", "latency_curve", "CycleMap", "cycle_map", "construct_readout", "played_targets",
           "calibration_upstreams", "constructed_start"]
