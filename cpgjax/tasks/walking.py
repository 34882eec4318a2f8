"""The walking CPG: a gait encoded with the population code into one CPG cycle of motor targets, played by a
readout constructed to hold at every tonic rate (:func:`construct_walk`: the shipped one) or learned by ReSuMe
(:mod:`cpgjax.learn.train`, :func:`train_walk`: the ``learned`` preset), then decoded back into servo commands from
a continuous run of the whole network (the engine), at any tonic rate.

The CPG for the walk (:func:`walk_cpg_config`): four phases of 320, 350, 320 and 350 ms (8, 9, 8 and 9 chain
interneurons), two per diagonal pair of the library's walk. Its cycle is 1.448 s at 250 Hz and 1.035 s at
500 Hz, where the model's replayed walk is 1.34x faster at the shorter period. Four equal phases of 320 ms
gave 1.38 / 0.98 s: 49.0 of the 20 ms control frames at 500 Hz, an odd number, at which the walk's two
diagonal pairs are read half a frame apart and the model turns even on the exact gait (-13.5 to -16.9 deg in
20 s; benchmarks/walk_gap.py's frame_parity). Here the two halves of the cycle are alike and last 36.2 and 25.9
frames, within 0.2 frames of a whole number (the replay drifts within 4.5 deg at both periods). 4 x 400 ms:
1.68 / 1.19 s, only 1.20x faster; the layouts are compared in benchmarks/README.md.
The gait's period is one CPG cycle: window ``w`` of the cycle (``code.window_ms``, 20 ms) encodes the gait at
phase ``(w + 1/2) W / cycle``; the cycle's last, shorter window gets spikes in proportion to its length, so
that every 20 ms of the cycle holds the angle's count (the decoder's windows, aligned to the run's start, not
to the cycle, then count the same). The walking CPGs' counts are error-diffused along the windows
(:mod:`cpgjax.cpg.coding`): rounded to the nearest level, the walk's slow stretches sit on biased levels (45 deg
read as 43.2) and the model walked 0.64-0.96x the gait's speed even from the targets themselves; fully diffused
(``quantizer="diffuse"``, the learned CPG's), the same targets walk faster than the gait, by more at slow rates
(``benchmarks/walk_gap.py``); the shipped CPG carries 3/4 of each error (``quantizer="leaky"``), which walks close
to the gait's speed at 250 Hz and speeds up with the rate as the gait does (``benchmarks/README.md``).

Conventions: angles in servo degrees (library order, ``theta = n / N * 180``), time-major ``(n_windows, 8)``;
spike times in ms (NEST stamps); motor neuron ``j`` of joint ``i`` is ``i * N + j``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..cpg.coding import SMOOTHING_WINDOWS, PopulationCode
from ..cpg.builder import CPGConfig
from ..learn.targets import REFRACTORY_MS, Targets, validate
from ..robot import allbot, gaits

#: Phases of the walking CPG (ms): two per diagonal pair of the walk (8, 9, 8, 9 chain interneurons; the module
#: docstring says why not four of 320).
WALK_PHASES_MS: tuple[float, ...] = (320.0, 350.0, 320.0, 350.0)
#: Tonic rates of the two walking speeds (Hz): the paper's Fig. 4 pair.
SLOW_HZ, FAST_HZ = 250.0, 500.0
#: Each desired spike lies at least this far inside its coding window (ms): two spikes of a neuron in
#: consecutive windows are then >= 10 ms apart, past the 2 ms refractory period (the lever study in
#: benchmarks/README.md: 5 ms decoded better than 2.5, about as well as 7).
MARGIN_MS: float = 5.0


def walk_cpg_config(**kw) -> CPGConfig:
    """The walking CPG: :data:`WALK_PHASES_MS`, 8 joints x 25 motor neurons, otherwise the defaults (``kw``
    overrides)."""
    base = dict(phase_durations=WALK_PHASES_MS)
    base.update(kw)
    return CPGConfig(**base)


def gait_angles(gait, phases) -> np.ndarray:
    """Servo commands ``(len(phases), 8)`` (degrees) of ``gait`` at gait phases in [0, 1): a gait name of
    :mod:`cpgjax.robot.gaits` or one period of a recorded trajectory ``(T, 8)`` (rows evenly spaced in time,
    sampled periodically with linear interpolation)."""
    phi = np.mod(np.asarray(phases, np.float64), 1.0)
    if isinstance(gait, str):
        return gaits.commands_at_phase(phi, gait)
    c = np.asarray(gait, np.float64)
    if c.ndim != 2 or c.shape[1] != allbot.N_SERVOS or c.shape[0] < 2:
        raise ValueError(f"gait trajectory must have shape (T >= 2, {allbot.N_SERVOS}) (one period, library order), "
                         f"got {c.shape}")
    x = phi * c.shape[0]
    i = np.floor(x).astype(int) % c.shape[0]
    f = (x - np.floor(x))[:, None]
    return c[i] * (1 - f) + c[(i + 1) % c.shape[0]] * f


class GaitTargets(NamedTuple):
    """One CPG cycle of motor targets for a gait (target 0 of ``targets``), and what it encodes."""

    targets: Targets  # one target of code.n_neurons motor neurons
    angles_deg: np.ndarray  # (n_windows, 8) the encoded angles (the last window: the angle, before scaling)
    window_ends_ms: np.ndarray  # (n_windows,) end of each window in the cycle (the last may be shorter)
    cycle_ms: float


def gait_targets(gait, cycle_ms: float, *, code: PopulationCode | None = None, seed: int = 0,
                 margin_ms: float = MARGIN_MS, placement: str = "random",
                 quantizer: str = "nearest", windows_per_cycle: int | None = None,
                 mirror: bool = False) -> GaitTargets:
    """Encode one period of ``gait`` over a CPG cycle of ``cycle_ms`` into motor targets (the trainer's format).

    ``seed`` draws which neurons fire and when in each window (the paper: random neurons; any draw decodes the
    same). ``windows_per_cycle``: None cuts the cycle into ``code.window_ms`` windows and a shorter last one
    (none where it has no room inside its margins: that stretch of the gait is not encoded); ``n`` cuts it into
    ``n`` equal windows of ``cycle_ms / n`` (encoded on a cycle of ``n`` whole windows, the spike times scaled
    onto ``cycle_ms`` and rounded to the grid), so that every stretch of the gait is encoded alike and the
    decoder's windows are ``cycle_ms / n`` at the encoded rate (:func:`window_scale`). ``mirror`` (an even number
    of windows in the cycle, none shorter): each right leg's counts are its left partner's half a cycle on
    (``gaits.MIRROR_PAIRS``), as the gait's commands are, so that the quantiser's error is the same on both sides
    (without it the diffused counts differ by a spike here and there between the sides, and the decoded walk
    turns)."""
    code = code or PopulationCode()
    if code.n_joints != allbot.N_SERVOS:
        raise ValueError(f"population code has {code.n_joints} joints; the ALLBOT has {allbot.N_SERVOS}")
    W, h = code.window_ms, code.resolution
    if windows_per_cycle is not None:
        n = int(windows_per_cycle)
        if n != windows_per_cycle or not 1 <= n or not math.isfinite(cycle_ms) or \
                abs(cycle_ms / n - W) > 0.25 * W:
            raise ValueError(f"windows_per_cycle = {windows_per_cycle!r}: expected a whole number of windows near "
                             f"cycle_ms / window_ms = {cycle_ms / W:.2f} (within 25%)")
        enc_ms = n * W  # encoded on a cycle of n whole windows, then scaled onto cycle_ms
    elif not (math.isfinite(cycle_ms) and cycle_ms >= W):
        raise ValueError(f"cycle_ms = {cycle_ms!r}: expected a cycle of at least one coding window ({W:g} ms)")
    else:
        enc_ms = cycle_ms
    n_full = int(enc_ms // W)
    rest = round((enc_ms - n_full * W) / h) * h
    part = rest >= 2 * margin_ms + 2 * h  # a last, shorter window with room inside its margins
    ends = np.append((np.arange(n_full) + 1) * W, [n_full * W + rest] if part else [])
    mids = ends - np.append(np.full(n_full, W / 2), [rest / 2] if part else [])
    ang = gait_angles(gait, mids / enc_ms)
    enc = np.radians(ang)
    if part:  # fewer spikes in the shorter window, in proportion; placed in it below
        enc[-1] *= rest / W
    k = cycle_ms / enc_ms
    if mirror:
        if part or n_full % 2:
            raise ValueError(f"mirror=True: the {cycle_ms:g} ms cycle holds {n_full} windows of {W * k:g} ms"
                             f"{' (odd)' if n_full % 2 else ''}{' and a shorter one' if part else ''}; mirroring needs "
                             "an even number and no shorter one (or windows_per_cycle, an even number)")
        enc = _mirrored(gait, code.counts_of(enc, quantizer), ang) * np.pi / code.neurons_per_joint
        quantizer = "nearest"  # exactly the mirrored counts
    neurons, times = code.encode(enc, seed=seed, margin_ms=margin_ms, placement=placement, quantizer=quantizer)
    if part:
        last = times > n_full * W
        x = (times[last] - n_full * W - margin_ms) / (W - 2 * margin_ms)  # (0, 1] within the margins
        t = n_full * W + margin_ms + x * (rest - 2 * margin_ms)
        times = times.copy()
        times[last] = np.maximum(np.round(t / h), np.round((n_full * W + margin_ms) / h) + 1) * h
        o = np.lexsort((neurons, times))
        neurons, times = neurons[o], times[o]
    if k != 1.0:
        times = np.round(times * k / h) * h
    t = Targets(np.array([code.n_neurons]), np.zeros(neurons.size, np.int64), neurons.astype(np.int64), times)
    try:
        t = validate(t, cycle_ms=cycle_ms)
    except ValueError as e:
        raise ValueError(f"gait_targets (placement {placement!r}, margin_ms {margin_ms:g}): {e}; a neuron's spikes "
                         f"in consecutive windows need margin_ms > {REFRACTORY_MS / 2:g} ms (or placement='even')") from None
    return GaitTargets(t, ang, ends * k, float(cycle_ms))


def whole_windows(cycle_ms: float, window_ms: float, *, even: bool = False) -> int:
    """The whole number of windows nearest ``window_ms`` each in a cycle of ``cycle_ms`` (the nearest even one
    with ``even``: half a cycle in whole windows, for a mirrored code): ``gait_targets``' ``windows_per_cycle``."""
    k = 2 if even else 1
    return max(1, int(round(cycle_ms / window_ms / k))) * k


def _mirrored(gait, counts: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """``counts`` ``(n, 8)`` with each right leg's column its left partner's half a cycle (``n / 2`` windows) on
    (``gaits.MIRROR_PAIRS``), after checking that the gait's own angles ``ang`` ``(n, 8)`` do the same to within
    a quarter window (the half cycle may fall between window grids by less than that)."""
    from ..robot.gaits import MIRROR_PAIRS

    n = counts.shape[0]
    out = counts.copy()
    for a, b in MIRROR_PAIRS:
        step = np.max(np.abs(np.diff(ang[:, a]))) if n > 1 else 0.0  # the gait's largest move per window
        if np.max(np.abs(ang[:, b] - np.roll(ang[:, a], n // 2))) > 0.25 * step + 1e-6:
            raise ValueError(f"mirror=True: gait {gait!r} does not repeat servo {a} on servo {b} half a cycle later")
        out[:, b] = np.roll(counts[:, a], n // 2)
    return out


def mirrored_spikes(gt: GaitTargets, code: PopulationCode | None = None) -> GaitTargets:
    """``gt`` with each right leg's spikes (``gaits.MIRROR_PAIRS``) its left partner's, neuron for neuron, half a
    cycle on (``cycle_ms / 2`` rounded to the code's grid, modulo the cycle): what a readout mirrored on a
    CPG with ``mirror_halves`` plays (:func:`construct_walk`). The decoded counts are the partner's shifted by half
    a cycle; with the 5 ms margins a shift off the window grid by less than the margin keeps every spike in the
    window it mirrors."""
    from ..robot.gaits import MIRROR_PAIRS

    code = code or PopulationCode()
    t, cyc, N, h = gt.targets, gt.cycle_ms, code.neurons_per_joint, code.resolution
    half = round(cyc / 2 / h) * h
    joint = t.neuron // N
    keep = ~np.isin(joint, [b for _, b in MIRROR_PAIRS])
    nn, tt = [t.neuron[keep]], [t.time_ms[keep]]
    for a, b in MIRROR_PAIRS:
        m = joint == a
        nn.append(t.neuron[m] + (b - a) * N)
        tt.append(np.round(np.mod(t.time_ms[m] + half, cyc) / h) * h)
    n, tm = np.concatenate(nn), np.concatenate(tt)
    tm = np.where(tm <= 0, cyc, tm)  # a stamp of 0 is the cycle's end (windows hold (start, end])
    o = np.lexsort((n, tm))
    out = validate(Targets(t.n_motor, np.zeros(n.size, np.int64), n[o].astype(np.int64), tm[o]), cycle_ms=cyc)
    return gt._replace(targets=out)


def decode_cycle(neurons, times, window_ends_ms, code: PopulationCode | None = None) -> np.ndarray:
    """Decoded angles ``(n_windows, 8)`` (degrees) of one cycle's motor spikes (times from the cycle's time 0)
    in the windows ending at ``window_ends_ms`` (a shorter last window is scaled up to a full one)."""
    code = code or PopulationCode()
    ends = np.asarray(window_ends_ms, np.float64)
    starts = np.append(0.0, ends[:-1])
    neurons, times = np.asarray(neurons, np.int64), np.asarray(times, np.float64)
    counts = np.zeros((ends.size, code.n_joints))
    w = np.searchsorted(ends, times - 1e-9)  # stamps in (start, end]
    m = (times > 0) & (w < ends.size)
    np.add.at(counts, (w[m], neurons[m] // code.neurons_per_joint), 1)
    counts *= (code.window_ms / (ends - starts))[:, None]
    return np.degrees(code.angles_of(counts))


def rmse_deg(decoded, wanted) -> tuple[float, np.ndarray]:
    """Overall and per-joint ``(8,)`` root mean square error (degrees) between two ``(T, 8)`` trajectories."""
    d = np.asarray(decoded, np.float64) - np.asarray(wanted, np.float64)
    return float(np.sqrt(np.mean(d ** 2))), np.sqrt(np.mean(d ** 2, axis=0))


def _pool_spikes(problem, *, cycle: int = 0):
    """``f(W (n_pfn, M)) -> (neurons, times)``: target 0's motor pool simulated (from rest) on training span
    ``cycle`` of ``problem`` with weights ``W``; times in ms from the span's time 0. One compilation serves every
    pool of ``problem`` (they share the span and the size)."""
    import jax
    import jax.numpy as jnp

    from ..learn import motor as motor_mod

    tc = problem.train_config
    h = problem.cpg_config.resolution
    dtype = jnp.float64 if tc.x64 else jnp.float32
    sub = motor_mod.sub_steps(h)
    chunk = sub * tc.chunk_subs
    prop = motor_mod.motor_propagators(h, dtype)
    inst = int(problem.instance_of[0])
    rows = jnp.asarray(problem.inputs.chunk_rows[inst, cycle])
    offs = jnp.asarray(problem.inputs.chunk_offs[inst, cycle])
    n_steps = jnp.asarray(problem.inputs.n_steps[inst, cycle])
    L = int(max(problem.d_pad, 1)) + 8
    M = int(problem.targets.n_motor[0])

    @jax.jit
    def run(W):
        st = motor_mod.motor_init(M, dtype)
        _, rec = motor_mod.run_span(prop, W, st, rows, offs, n_steps, chunk=chunk, sub=sub, max_spikes=L,
                                    merged=dtype != jnp.float64,
                                    tonic_w=problem.cpg_config.motor_tonic_weights(W))
        return rec.steps

    def spikes(W):
        with jax.enable_x64(tc.x64):
            steps = np.asarray(run(jnp.asarray(np.asarray(W)[:, :M], dtype)))
        nn, kk = np.nonzero(steps >= 0)
        return nn, steps[nn, kk] * h

    return spikes


def _decoded_rmse(spikes, W, gt: GaitTargets, code) -> dict:
    dec = decode_cycle(*spikes(W), gt.window_ends_ms, code)
    tot, per = rmse_deg(dec, gt.angles_deg)
    return {"decoded_rmse_deg": tot, "decoded_rmse_deg_joint": [float(x) for x in per]}


def decoded_error_monitor(problem, gt: GaitTargets, *, cycle: int = 0, code: PopulationCode | None = None,
                          spikes=None):
    """A :func:`cpgjax.learn.train.fit` monitor: after each epoch, target 0's motor pool is simulated with the current
    weights on training span ``cycle`` (from rest) and its spikes decoded; returns ``decoded_rmse_deg`` and
    ``decoded_rmse_deg_joint`` (8 values) against the encoded gait. ``spikes``: a :func:`_pool_spikes` runner of
    ``problem`` on that span to reuse (None: one is compiled)."""
    code = code or PopulationCode()
    spikes = spikes or _pool_spikes(problem, cycle=cycle)
    dtype = np.float64 if problem.train_config.x64 else np.float32
    return lambda trainer: _decoded_rmse(spikes, trainer.weights(dtype)[0], gt, code)


def gait_at_run(gait, onsets_ms, t_ms) -> np.ndarray:
    """The gait's commands ``(T, 8)`` at times ``t_ms`` of a run whose cycles start at ``onsets_ms``: one gait
    period per CPG cycle (the phase runs linearly within each cycle; NaN outside the complete cycles)."""
    t = np.asarray(t_ms, np.float64)
    on = np.asarray(onsets_ms, np.float64)
    c = np.searchsorted(on, t, side="right") - 1
    ok = (c >= 0) & (c < on.size - 1)
    ci = np.clip(c, 0, max(on.size - 2, 0))
    phi = np.where(ok, (t - on[ci]) / (on[np.minimum(ci + 1, on.size - 1)] - on[ci]), 0.0)
    out = gait_angles(gait, phi)
    out[~ok] = np.nan
    return out


#: Tonic rates (Hz) of the period curve stored with a walking CPG (the decoder interpolates between them).
CURVE_RATES_HZ: tuple[float, ...] = (200.0, 250.0, 300.0, 350.0, 400.0, 450.0, 500.0, 550.0, 600.0)  # the rhythm's range


def period_curve(cfg: CPGConfig, tonic_hz=CURVE_RATES_HZ, *, cycles: int = 6) -> dict:
    """The CPG's period (ms) at each tonic rate: the NPG alone simulated (the PFN and the motor pool feed
    nothing back), the median of ``cycles`` cycles after the start-up one. ``{rate: period or None}``."""
    from .. import Simulator, build_cpg
    from ..cpg import analysis
    from ..sim.inputs import RateSchedule

    npg = build_cpg(cfg.replace(pfn_size=0, n_joints=0))
    out = {}
    for rate in tonic_hz:
        T = cfg.run_ms(cycles + 2, rate)
        r = Simulator(npg.net, npg.inputs(T, tonic=RateSchedule.constant(float(rate))), record_spikes=["H0", "T0"]).run(T)
        p = np.diff(analysis.cycle_onsets(r, npg))[1:]
        out[float(rate)] = float(np.median(p)) if p.size else None
    return out


def window_for_rate(curve: dict, tonic_hz: float, *, base_hz: float = SLOW_HZ, window_ms: float = 20.0) -> float:
    """The decoding window (ms) at tonic rate ``tonic_hz``: ``window_ms`` scaled by the CPG's period there over
    its period at ``base_hz`` (the rate the pattern was encoded at), interpolated in log rate on ``curve``.

    The learned pattern is time-normalised: at a faster drive each motor neuron fires its spikes of a cycle
    in a shorter cycle, so a fixed 20 ms window would count ``1 / scale`` times the encoded spikes (1.41x at
    500 Hz: a 45 degree hip read as 64). The window follows the period, and ``n / N * 180`` stays the angle."""
    return window_ms * period_at(curve, tonic_hz) / period_at(curve, base_hz)


def period_at(curve: dict, tonic_hz: float) -> float:
    """The CPG's period (ms) at ``tonic_hz`` on a :func:`period_curve`, interpolated in log rate (clamped at the
    ends of the curve)."""
    pts = sorted((float(r), float(p)) for r, p in curve.items() if p)
    if len(pts) < 2:
        raise ValueError(f"period curve {curve}: needs at least two rates with a rhythm")
    r, p = np.log([x for x, _ in pts]), np.array([y for _, y in pts])
    return float(np.interp(np.log(tonic_hz), r, p))


def decode_sliding(neurons, times, tick_ms: float, n_ticks: int, window_ms, code: PopulationCode | None = None,
                   smoothing: float | None = SMOOTHING_WINDOWS) -> np.ndarray:
    """Servo commands ``(n_ticks, 8)`` (degrees) at the control ticks ``t_k = (k + 1) tick_ms``: the spikes of
    each joint in ``(t_k - window_k, t_k]`` (``window_ms`` a number or ``(n_ticks,)``), ``n / N * 180``, then
    the moving average of :meth:`PopulationCode.decode` (``smoothing`` windows; None: raw). With
    ``window_ms == tick_ms == code.window_ms`` it equals :meth:`PopulationCode.decode` of the run."""
    code = code or PopulationCode()
    t = (np.arange(n_ticks) + 1) * float(tick_ms)
    w = np.broadcast_to(np.asarray(window_ms, np.float64), t.shape)
    neurons, times = np.asarray(neurons, np.int64), np.asarray(times, np.float64)
    j = neurons // code.neurons_per_joint
    out = np.empty((n_ticks, code.n_joints))
    eps = 1e-6  # stamps lie on the 0.1 ms grid: (a, b] as [a + eps, b + eps)
    for i in range(code.n_joints):
        ti = np.sort(times[j == i])
        out[:, i] = np.searchsorted(ti, t + eps) - np.searchsorted(ti, t - w + eps)
    return np.degrees(code.smooth(code.angles_of(out), smoothing)[0])


def cycle_windows(neurons, times, onsets_ms, window_ms, end_ms: float, code: PopulationCode | None = None, *,
                  margin_ms: float = MARGIN_MS, anchor_ref_ms=None, ref_cycle_ms: float | None = None):
    """The motor spikes counted in the coding windows of the encoded cycle, time-normalised into the CPG's own
    cycles: from each anchor (``onsets_ms``, sorted run times; by default every one a cycle onset) a spike's time
    in the encoded cycle is the anchor's (``anchor_ref_ms``, 0 by default) plus the time since it over the scale
    ``window_ms / code.window_ms`` (``window_ms`` a number, one per anchor, or a function of the anchor's time,
    ms: the window at the tonic rate then). An anchor at 0 starts a cycle; one at a phase's onset in the encoded
    cycle (a phase anchor) restarts the count there, so that phases that scale unlike the whole cycle keep their
    windows. The
    windows are :func:`gait_targets`' (``ref_cycle_ms``: the encoded cycle, default the scaled run's own: whole
    windows and the last, shorter one only where it has room inside its margins, ``2 margin_ms`` + 2 steps);
    spikes past the next anchor's time or the cycle's last window are no window's; a window only partly reached
    before the next anchor counts where at least that room of it was reached (its spikes come compressed, not
    fewer: its count is not scaled), one cut by ``end_ms`` not at all.
    Returns ``(ends_ms (K,), angles_deg (K, 8))``: each window's end in run time and its decoded angles, in time
    order. No window straddles two of the encoded ones."""
    code = code or PopulationCode()
    W, h = code.window_ms, code.resolution
    room = (2 * margin_ms + 2 * h) / W  # the shortest window, in windows
    neurons, times = np.asarray(neurons, np.int64), np.asarray(times, np.float64)
    order = np.argsort(times, kind="stable")
    joint, times = neurons[order] // code.neurons_per_joint, times[order]
    anchors = np.asarray(onsets_ms, np.float64)
    if callable(window_ms):
        win_of = np.array([float(window_ms(a)) for a in anchors])
    else:
        win_of = np.broadcast_to(np.asarray(window_ms, np.float64), anchors.shape)
    ref = np.zeros(anchors.size) if anchor_ref_ms is None else np.asarray(anchor_ref_ms, np.float64)
    if ref.shape != anchors.shape:
        raise ValueError(f"anchor_ref_ms has shape {ref.shape}; expected one per anchor {anchors.shape}")
    now = anchors < float(end_ms)  # anchors from end_ms on are not reached yet
    anchors, ref, win_of = anchors[now], ref[now], win_of[now]
    eps = 1e-6  # stamps lie on the 0.1 ms grid: (a, b] as [a + eps, b + eps)
    bounds = np.append(anchors, max(float(end_ms), anchors[-1] if anchors.size else 0.0))
    ends, counts = [], []
    cyc = np.cumsum(ref == 0)  # the cycle of each anchor (a phase anchor before the first onset: cycle 0)
    for c in np.unique(cyc[cyc > 0]):
        js = np.flatnonzero(cyc == c)
        scale = [float(win_of[j]) / W for j in js]
        if not all(np.isfinite(x) and x > 0 for x in scale):
            raise ValueError(f"decoding window {[x * W for x in scale]} ms at {anchors[js[0]]:.1f} ms: expected a length > 0")
        P = ref_cycle_ms if ref_cycle_ms is not None else ref[js[-1]] + (bounds[js[-1] + 1] - anchors[js[-1]]) / scale[-1]
        n_full = int((P + eps) // W)
        grid = np.append((np.arange(n_full) + 1) * W, [P] if P - n_full * W >= room * W - eps else [])
        lo = np.append(0.0, grid[:-1])
        cnt = np.zeros((grid.size, code.n_joints))
        cover = np.zeros(grid.size)
        t_end = np.full(grid.size, np.nan)
        for q, j in enumerate(js):  # each anchor's stretch of run time, mapped into the encoded cycle
            r0, r_cap = ref[j], (ref[js[q + 1]] if q + 1 < js.size else np.inf)
            a0, a1 = anchors[j], bounds[j + 1]
            r1 = min(r0 + (a1 - a0) / scale[q], r_cap)
            i0, i1 = np.searchsorted(times, [a0 + eps, a1 + eps])
            tau = r0 + (times[i0:i1] - a0) / scale[q]
            keep = tau <= r1 + eps
            k = np.searchsorted(grid, tau[keep] - eps)  # windows (lo, hi]
            ok = k < grid.size
            np.add.at(cnt, (k[ok], joint[i0:i1][keep][ok]), 1)
            cover += np.clip(np.minimum(grid, r1) - np.maximum(lo, r0), 0, None)
            inside = (grid > r0 + eps) & (grid <= r1 + eps)
            t_end[inside] = a0 + (grid[inside] - r0) * scale[q]
            part = (lo < r1 - eps) & (grid > r1 + eps)  # reached in part: its end is where this stretch ends
            if j == anchors.size - 1:
                cover[part] = -np.inf  # cut by the run's end, not by an anchor: not complete
            t_end[part & np.isnan(t_end)] = a0 + (r1 - r0) * scale[q]
        width = grid - lo
        use = (cover >= np.minimum(room * W, width) - eps) & np.isfinite(t_end)
        for i in np.flatnonzero(use):
            counts.append(cnt[i] * (W / width[i]))  # the encoded cycle's short last window scaled up, as encoded
            ends.append(t_end[i])
    if not ends:
        return np.zeros(0), np.zeros((0, code.n_joints))
    ends, counts = np.asarray(ends), np.asarray(counts)
    o = np.argsort(ends, kind="stable")
    return ends[o], np.degrees(code.angles_of(counts[o]))


def decode_aligned(neurons, times, onsets_ms, tick_ms: float, n_ticks: int, window_ms,
                   code: PopulationCode | None = None, *, before_deg: float = allbot.NEUTRAL_DEG, **anchors) -> np.ndarray:
    """Servo commands ``(n_ticks, 8)`` (degrees) at the control ticks ``t_k = (k + 1) tick_ms``, from the
    windows of :func:`cycle_windows` (``window_ms``: a number or a function of time, ms; ``anchors``: its phase
    anchors, ``anchor_ref_ms``, ``ref_cycle_ms`` and ``anchor_window_ms``, the window from each anchor on, which
    ``window_ms`` is otherwise): the straight line
    through the completed windows' angles (each at its window's end), read one window late (at ``t_k - w``; where
    the next window is not complete by ``t_k``, after a cycle's short rest, the last one held), so that every
    command is known at its tick (causal). Before the first window ends: ``before_deg`` on every servo (the
    robot stands at neutral until the pattern's first window is read).

    The decoder of :func:`network_walk`. Unlike :func:`decode_sliding`, its windows never straddle two coding
    windows, at any period: a sliding 20 ms window read every 20 ms at another period mixes neighbouring windows'
    counts, and the robot's diagonal pairs, half a cycle apart, were read at different offsets and walked in a
    curve (benchmarks/README.md, speed control). No moving average: the line is smooth already, and the
    exponential one turned the model at the fast rates."""
    code = code or PopulationCode()
    t = (np.arange(n_ticks) + 1) * float(tick_ms)
    win = window_ms if callable(window_ms) else (lambda x, w=float(window_ms): np.full(np.shape(x), w))
    aw = anchors.pop("anchor_window_ms", None)
    ends, ang = cycle_windows(neurons, times, onsets_ms, window_ms if aw is None else aw,
                              float(t[-1]) if n_ticks else 0.0, code, **anchors)
    rest = np.full(code.n_joints, float(before_deg))
    out = np.tile(rest, (n_ticks, 1))
    if ends.size:
        at = t - np.asarray(win(t), np.float64)
        for i in range(code.n_joints):
            out[:, i] = np.interp(at, ends, ang[:, i])
        known = np.searchsorted(ends, t + 1e-6) - 1  # the last window ended by each tick
        hold = (known >= 0) & (at > ends[np.maximum(known, 0)])  # the next window is not complete yet: hold
        out[hold] = ang[known[hold]]
        out[known < 0] = rest
    return out


#: Simulated before the robot is driven (ms): the CPG's start-up and first motor spikes (the robot stands).
WARMUP_MS: float = 2000.0


class NetworkWalk(NamedTuple):
    """A walk driven by the full network: the decoded commands and the run's rhythm."""

    commands: np.ndarray  # (n_ticks, 8) degrees, every 20 ms from the end of the warm-up (sliding: smoothed)
    raw: np.ndarray  # (n_ticks, 8) the same unsmoothed (aligned: the commands themselves)
    wanted: np.ndarray  # (n_ticks, 8) the gait at the CPG's phase each raw command stands for (NaN outside)
    onsets_ms: np.ndarray  # cycle onsets of the run (from the run's t = 0)
    phase_intervals: list  # per phase: (n, 2) [start, end] ms
    window_ms: np.ndarray  # (n_ticks,) decoding window at each tick
    neurons: np.ndarray  # (S,) motor spikes (relative to the motor pool), for rasters
    times_ms: np.ndarray  # (S,) their stamps from the end of the warm-up (negative: during it)

    @property
    def period_ms(self) -> float | None:
        """The run's CPG period: the median cycle after the start-up one (None with fewer than two)."""
        p = np.diff(self.onsets_ms)
        return float(np.median(p[1:])) if p.size > 1 else None


def rate_anchors(anchors_ms, ref_ms, changes_ms, window_of, phase=None, *, code_window_ms: float = 20.0):
    """The anchors of :func:`cycle_windows` for a run whose tonic rate changes at ``changes_ms``: the given
    anchors (sorted run times, ``ref_ms`` their times in the encoded cycle, ``phase`` their phase indices, all 0 by
    default), and one more at each change, whose time in the encoded cycle continues from the anchor before it
    (the windows go on, at the new rate's length from there: a switch within a cycle changes the windows at the
    switch, not at the next cycle). ``window_of(t, phase)``: the window (ms) of that phase at the rate in force at
    run time ``t`` (``code_window_ms`` at the encoded rate). Returns ``(anchors, ref, windows)``, sorted, one
    window per anchor."""
    a = np.asarray(anchors_ms, np.float64)
    ref = np.asarray(ref_ms, np.float64)
    ph = np.zeros(a.size, np.int64) if phase is None else np.asarray(phase, np.int64)
    t_out, r_out, w_out = [], [], []
    ch = sorted(float(x) for x in np.asarray(changes_ms, np.float64).ravel())
    i = 0
    for j in range(a.size):
        nxt = a[j + 1] if j + 1 < a.size else np.inf
        t0, r0, w = a[j], ref[j], float(window_of(a[j], ph[j]))
        t_out.append(t0), r_out.append(r0), w_out.append(w)
        while i < len(ch) and ch[i] <= t0:
            i += 1
        while i < len(ch) and ch[i] < nxt:  # a change inside this anchor's stretch: a virtual anchor there
            r0 = r0 + (ch[i] - t0) * (code_window_ms / w)
            t0, w = ch[i], float(window_of(ch[i], ph[j]))
            t_out.append(t0), r_out.append(r0), w_out.append(w)
            i += 1
    return np.asarray(t_out), np.asarray(r_out), np.asarray(w_out)


def aligned_anchors(onsets_ms, phases, changes_ms, rate_of, window_at, *, pcurve: dict | None = None,
                    window_scale: float = 1.0, code_window_ms: float = 20.0):
    """The anchors of :func:`decode_aligned` for a run: ``(anchors, anchor_window_ms, kw)`` (``kw``: its
    ``anchor_ref_ms`` and, for the phase decoder, ``ref_cycle_ms``). The cycle decoder (``pcurve`` None):
    ``onsets_ms`` are the cycle onsets, each window ``window_at(t)`` (ms) at the rate in force at run time ``t``.
    The phase decoder: ``onsets_ms`` every phase's onset (sorted) and ``phases`` their indices, each anchored to
    that phase's onset in the encoded cycle (:func:`phase_offsets` of ``pcurve``) and its windows following that
    phase's duration at ``rate_of(t)`` (Hz; :func:`phase_windows`). ``changes_ms``: the rate changes in the run
    (:func:`rate_anchors`). The same for a batch run (:func:`network_walk`) and a live one (``CPGSource``)."""
    on = np.asarray(onsets_ms, np.float64)
    if pcurve is None:
        a, ref, aw = rate_anchors(on, np.zeros(on.size), changes_ms, lambda t, k: float(window_at(t)),
                                  code_window_ms=code_window_ms)
        return a, aw, {"anchor_ref_ms": ref}
    ph = np.asarray(phases, np.int64)
    cache: dict = {}

    def pw(t, k):
        x = float(rate_of(t))
        if x not in cache:
            cache[x] = phase_windows(pcurve, x, window_ms=code_window_ms) * window_scale
        return float(cache[x][k])

    a, ref, aw = rate_anchors(on, np.asarray(phase_offsets(pcurve))[ph] / window_scale, changes_ms, pw, ph,
                              code_window_ms=code_window_ms)
    return a, aw, {"anchor_ref_ms": ref,
                   "ref_cycle_ms": float(sum(phase_durations_at(pcurve, SLOW_HZ))) / window_scale}


#: The decoders of :func:`network_walk`: ``cycle`` (:func:`decode_aligned`, windows from each cycle onset: the
#: default), ``phase`` (the same with every phase's onset as an anchor) and ``sliding`` (:func:`decode_sliding`
#: with its moving average: the decoder before the speed study)
DECODERS = ("cycle", "phase", "sliding")


def phase_curve(cfg: CPGConfig, tonic_hz=CURVE_RATES_HZ, *, cycles: int = 6) -> dict:
    """Each phase's duration (ms, from its onset to the next phase's; the last to the next cycle's onset) at each
    tonic rate: the NPG alone simulated, the median over ``cycles`` cycles after the start-up one.
    ``{rate: (d_0, ..., d_{K-1})}`` (their sum: the period there). The phases do not all scale like the cycle:
    the phase-anchored decoder scales each by its own (:func:`phase_windows`)."""
    from .. import Simulator, build_cpg
    from ..cpg import analysis
    from ..sim.inputs import RateSchedule

    npg = build_cpg(cfg.replace(pfn_size=0, n_joints=0))
    out = {}
    for rate in tonic_hz:
        T = cfg.run_ms(cycles + 2, rate)
        r = Simulator(npg.net, npg.inputs(T, tonic=RateSchedule.constant(float(rate))),
                      record_spikes=analysis.phase_markers(cfg.n_phases)).run(T)
        iv = analysis.phase_intervals(r, npg)
        on = iv[0][:, 0]
        d = np.full((max(on.size - 2, 0), cfg.n_phases), np.nan)
        for c in range(d.shape[0]):  # the cycles after the start-up one
            a, b = on[c + 1], on[c + 2]
            t = [a] + [float(x[np.searchsorted(x[:, 0], a)][0]) if np.searchsorted(x[:, 0], a) < x.shape[0] else np.nan
                       for x in iv[1:]] + [b]
            d[c] = np.diff(t)
        ok = np.isfinite(d).all(axis=1)
        if not ok.any():
            raise RuntimeError(f"the CPG's phases did not run at {rate:g} Hz")
        out[float(rate)] = tuple(float(x) for x in np.median(d[ok], axis=0))
    return out


def phase_durations_at(pcurve: dict, tonic_hz: float) -> np.ndarray:
    """Each phase's duration ``(K,)`` (ms) at ``tonic_hz`` on a :func:`phase_curve`, interpolated in log rate
    (clamped at its ends)."""
    pts = sorted((float(r), np.asarray(v, np.float64)) for r, v in pcurve.items() if v is not None)
    if len(pts) < 2:
        raise ValueError(f"phase curve {pcurve}: needs at least two rates")
    r, d = np.log([x for x, _ in pts]), np.stack([v for _, v in pts])
    return np.array([np.interp(np.log(tonic_hz), r, d[:, k]) for k in range(d.shape[1])])


def phase_windows(pcurve: dict, tonic_hz: float, *, base_hz: float = SLOW_HZ, window_ms: float = 20.0) -> np.ndarray:
    """The decoding window (ms) of each phase ``(K,)`` at ``tonic_hz``: ``window_ms`` scaled by that phase's
    duration there over its duration at ``base_hz`` (the rate the pattern was encoded at)."""
    return window_ms * phase_durations_at(pcurve, tonic_hz) / phase_durations_at(pcurve, base_hz)


def phase_offsets(pcurve: dict, base_hz: float = SLOW_HZ) -> tuple[float, ...]:
    """Each phase's onset in the encoded cycle (ms from phase 0's): the durations at ``base_hz`` summed."""
    return tuple(float(x) for x in np.append(0.0, np.cumsum(phase_durations_at(pcurve, base_hz))[:-1]))


def network_walk(cfg: CPGConfig, W, curve: dict, schedule, seconds: float = 20.0, *, gait="walk",
                 tick_ms: float = allbot.SERVO_FRAME_MS, x64: bool = False, warmup_ms: float = WARMUP_MS,
                 decoder: str = "cycle", pcurve: dict | None = None, window_scale: float = 1.0) -> NetworkWalk:
    """Simulate the whole CPG (the engine, one continuous run) with PFN->motor weights ``W`` ``(n_pfn, 200)``
    under a tonic ``schedule`` (a :class:`~cpgjax.sim.inputs.RateSchedule`, times from the run's start), and decode
    its motor spikes into servo commands at each control tick after ``warmup_ms`` with ``decoder`` (one of
    :data:`DECODERS`); the window follows the period at the rate in force (:func:`window_for_rate` on
    ``curve``): for ``cycle`` at each cycle onset; ``phase`` anchors every phase's onset in the run to its onset
    in the encoded cycle (at 250 Hz), each phase's window following that phase's own duration at the rate in
    force at its onset (``pcurve``: :func:`phase_curve`, measured when None). ``window_scale``: the encoded
    window over ``code.window_ms`` at the encoded rate (:func:`window_scale`: a pattern encoded in whole windows
    per cycle, ``gait_targets(windows_per_cycle=n)``; 1: 20 ms windows)."""
    if decoder not in DECODERS:
        raise ValueError(f"decoder {decoder!r}: expected one of {DECODERS}")
    if not (np.isfinite(window_scale) and 0.5 < window_scale < 2.0):
        raise ValueError(f"window_scale = {window_scale!r}: expected the encoded window over the code's, near 1")
    from .. import Simulator, build_cpg
    from ..cpg import analysis

    cpg = build_cpg(cfg, motor_weights=np.asarray(W, np.float64))
    T = warmup_ms + 1000.0 * seconds
    r = Simulator(cpg.net, cpg.inputs(T, tonic=schedule), record_spikes=analysis.phase_markers(cfg.n_phases) + ["motor"], x64=x64).run(T)
    m0 = int(cpg.indices("motor")[0])
    sel = r.senders >= m0
    nn, tt = r.senders[sel] - m0, r.times[sel]
    n_t = int(round(1000.0 * seconds / tick_ms))
    ticks = warmup_ms + (np.arange(n_t) + 1) * tick_ms
    code = PopulationCode.of(cfg)
    seg_win = np.array([window_for_rate(curve, x, window_ms=code.window_ms) for x in schedule.rates]) * window_scale
    seg_t = np.asarray(schedule.times, np.float64)
    seg_of = lambda t: np.maximum(np.searchsorted(seg_t, t, side="right") - 1, 0)  # noqa: E731  (run time -> segment)
    win_at = lambda t: seg_win[seg_of(t)]  # noqa: E731
    win = win_at(ticks)
    sh = tt - warmup_ms
    on = analysis.cycle_onsets(r, cpg)
    changes = seg_t[(seg_t > 0) & (seg_t < T)]  # the schedule's rate changes during the run
    if decoder == "sliding":
        cmd = decode_sliding(nn, sh, tick_ms, n_t, win, code)
        raw = decode_sliding(nn, sh, tick_ms, n_t, win, code, smoothing=None)
        lag = win / 2  # each command counts the window ending at its tick
    else:
        rates = np.asarray(schedule.rates, np.float64)
        rate_of = lambda t: rates[seg_of(t)]  # noqa: E731
        if decoder == "phase":
            iv = analysis.phase_intervals(r, cpg)
            real = np.concatenate([iv[k][:, 0] for k in range(cfg.n_phases)])
            phase = np.concatenate([np.full(iv[k].shape[0], k) for k in range(cfg.n_phases)])
            o = np.argsort(real, kind="stable")
            a, aw, kw = aligned_anchors(real[o], phase[o], changes, rate_of, win_at, window_scale=window_scale,
                                        pcurve=pcurve if pcurve is not None else phase_curve(cfg),
                                        code_window_ms=code.window_ms)
        else:
            a, aw, kw = aligned_anchors(on, None, changes, rate_of, win_at, code_window_ms=code.window_ms)
        cmd = raw = decode_aligned(nn, sh, a - warmup_ms, tick_ms, n_t, lambda t: win_at(t + warmup_ms), code,
                                   anchor_window_ms=aw, **kw)
        lag = 1.5 * win  # the line through window ends (each the gait at its window's middle), read one window late
    wanted = gait_at_run(gait, on, ticks - lag)
    return NetworkWalk(cmd, raw, wanted, on, analysis.phase_intervals(r, cpg), win, nn, sh)


def decoded_error(walk: NetworkWalk) -> tuple[float, np.ndarray]:
    """Overall and per-joint RMSE (degrees) of the raw decoded angles against the gait, over complete cycles."""
    ok = ~np.isnan(walk.wanted[:, 0])
    return rmse_deg(walk.raw[ok], walk.wanted[ok])


def train_config(**kw):
    """The trainer's settings for a gait: ReSuMe from drawn weights with the settings found best for it
    (:func:`cpgjax.learn.presets.drawn`) with the coding window as the rule's window (``TrainConfig.window_ms``); ``kw`` overrides."""
    from ..learn.presets import drawn

    _, tc = drawn()
    base = dict(window_ms=PopulationCode().window_ms, epochs=600)
    base.update(kw)
    if "tonic_hz" in base:
        base["tonic_hz"] = tuple(base["tonic_hz"])
    return tc.replace(**base)


class WalkTraining(NamedTuple):
    W: np.ndarray  # (n_pfn, 200) float32 the chosen encoding's weights
    best: int  # the chosen encoding (seed)
    gait_targets: list  # per encoding: GaitTargets
    history: dict  # the trainer's per-epoch figures (decoded_rmse_deg: of encoding 0's pool)
    final_rmse_deg: np.ndarray  # (B,) each encoding's decoded RMSE on the monitor's cycle at the end
    cycle_ms: float
    fit: object  # cpgjax.learn.train.FitResult


def _gait_problem(cfg: CPGConfig, tc, gait, seeds, margin_ms: float, placement: str, quantizer: str):
    """The training problem of ``gait`` encoded once per seed in ``seeds`` (one target each, side by side), on
    the CPG's shortest training cycle (a first ``prepare`` measures it; its upstream run is reused)."""
    from ..learn import train as train_mod

    probe = train_mod.prepare(cfg, tc, n_random=1, pool_sizes=(1, 1))  # the cycle length
    gts = [gait_targets(gait, probe.cycle_ms, code=PopulationCode.of(cfg), seed=int(s), margin_ms=margin_ms,
                        placement=placement, quantizer=quantizer) for s in seeds]
    t = Targets(np.array([g.targets.n_motor[0] for g in gts]),
                np.concatenate([np.full(g.targets.neuron.size, b) for b, g in enumerate(gts)]),
                np.concatenate([g.targets.neuron for g in gts]), np.concatenate([g.targets.time_ms for g in gts]))
    return train_mod.prepare(cfg, tc, t, upstreams=probe.upstreams), gts


def train_walk(cfg: CPGConfig, tc, *, gait="walk", encodings: int = 4, seed: int = 0, margin_ms: float = MARGIN_MS,
               placement: str = "random", quantizer: str = "nearest", out_dir: str | None = None,
               resume: bool = False, progress: bool = True) -> WalkTraining:
    """Encode ``gait`` over the CPG's cycle ``encodings`` times (seeds ``seed, seed + 1, ...``: which neurons
    fire, and when in each window), train them side by side (one batch), and keep the one whose pool decodes
    closest to the gait on the first training cycle."""
    from ..learn import train as train_mod

    p, gts = _gait_problem(cfg, tc, gait, range(seed, seed + encodings), margin_ms, placement, quantizer)
    code = PopulationCode.of(cfg)
    spikes = _pool_spikes(p)  # every pool has the same span and size: one compilation for the monitor and all
    fr = train_mod.fit(p, out_dir=out_dir, resume=resume, progress=progress,
                       monitor=decoded_error_monitor(p, gts[0], code=code, spikes=spikes))
    Wall = fr.trainer.weights()
    finals = [_decoded_rmse(spikes, Wall[b], gts[b], code)["decoded_rmse_deg"] for b in range(encodings)]
    best = int(np.argmin(finals))
    return WalkTraining(Wall[best], best, gts, fr.trainer.state.history, np.asarray(finals), p.cycle_ms, fr)


#: named walking CPG exports shipped with cpgjax (``load_walk_cpg(name)``, ``--weights NAME`` on the command
#: line): ``shipped`` the default (a readout constructed to hold at every tonic rate: ``benchmarks/walk_cpg.py
#: --shipped``), ``learned`` the earlier ReSuMe-trained one (trained at 250 and 500 Hz: ``benchmarks/walk_cpg.py``)
WALK_CPG_PRESETS = {"shipped": "walk_cpg", "learned": "walk_cpg_learned"}


def shipped_dir(preset: str = "shipped") -> str:
    """Folder of a shipped walking CPG (an export: ``weights.npz``, ``cpg_config.json``; ``preset`` one of
    :data:`WALK_CPG_PRESETS`): ``cpgjax/assets/walk_cpg`` in an installed wheel, else the checkout's
    ``assets/walk_cpg`` (``assets/walk_cpg_learned`` for ``learned``). ``benchmarks/walk_cpg.py`` regenerates
    them."""
    import os

    from ..robot.model import asset_dir

    if preset not in WALK_CPG_PRESETS:
        raise ValueError(f"walking CPG preset {preset!r}: expected one of {', '.join(WALK_CPG_PRESETS)}")
    return os.path.join(os.path.dirname(asset_dir()), WALK_CPG_PRESETS[preset])


def walk_cpg_dir(path: str | None = None) -> str:
    """The export folder ``path`` names: a preset's folder (:data:`WALK_CPG_PRESETS`; None: the shipped one), else
    ``path`` itself."""
    path = path or "shipped"
    return shipped_dir(path) if path in WALK_CPG_PRESETS else path


class WalkCPG(NamedTuple):
    cpg_config: CPGConfig
    W: np.ndarray  # (n_pfn, n_motor) float32
    period_curve: dict  # {rate Hz: period ms}
    meta: dict  # the export's cpg_config.json


def decoder_of(w: WalkCPG) -> str:
    """The decoder a walking CPG export names (``decoder`` in its ``cpg_config.json``): the one it was made and
    judged with; ``sliding`` for an export that names none (made before the cycle-aligned decoder)."""
    d = w.meta.get("decoder", "sliding")
    if d not in DECODERS:
        from ..learn.checkpoint import CheckpointError

        raise CheckpointError(f"cpg_config.json: decoder {d!r}; expected one of {DECODERS}")
    return d


def window_scale(w: WalkCPG) -> float:
    """The encoded window over the code's window at the encoded rate: ``cycle_ms / (n * window_ms)`` for an
    export encoded in ``windows_per_cycle = n`` whole windows (``cpg_config.json``), else 1."""
    n = w.meta.get("windows_per_cycle")
    if n is None:
        return 1.0
    if not (isinstance(n, int) and n >= 1 and "cycle_ms" in w.meta):
        from ..learn.checkpoint import CheckpointError

        raise CheckpointError(f"cpg_config.json: windows_per_cycle {n!r} needs a whole number >= 1 and cycle_ms")
    return float(w.meta["cycle_ms"]) / (n * PopulationCode.of(w.cpg_config).window_ms)


def decoding_of(w: WalkCPG) -> dict:
    """How a walking CPG export is decoded: ``network_walk``'s ``decoder`` and ``window_scale`` for it."""
    return {"decoder": decoder_of(w), "window_scale": window_scale(w)}


def load_walk_cpg(path: str | None = None) -> WalkCPG:
    """The walking CPG of an export folder, or of a preset's name (:data:`WALK_CPG_PRESETS`; default: the
    shipped one), checked (digest, shapes)."""
    from ..learn.checkpoint import CheckpointError, load_export

    path = walk_cpg_dir(path)
    e = load_export(path)
    meta = e.meta
    if e.W.shape[0] != 1 or int(e.n_motor[0]) != e.cpg_config.n_motor or e.cpg_config.n_joints != allbot.N_SERVOS:
        raise CheckpointError(f"{path}: not a walking CPG (one pool of {allbot.N_SERVOS} joints x N motor neurons; "
                              f"has {e.W.shape[0]} pool(s) of {e.n_motor.tolist()} for {e.cpg_config.n_joints} joints)")
    curve = {float(k): (None if v is None else float(v)) for k, v in meta.get("period_curve_ms", {}).items()}
    if sum(v is not None for v in curve.values()) < 2:
        raise CheckpointError(f"{path}: cpg_config.json has no 'period_curve_ms' (two rates or more)")
    cfg = e.cpg_config.replace(seed=int(e.instance_seed[0]))
    return WalkCPG(cfg, e.W[0, :, : cfg.n_motor], curve, meta)


def finetune_walk(cfg: CPGConfig, tc, W, encoding_seed: int, *, gait="walk", margin_ms: float = MARGIN_MS,
                  placement: str = "random", quantizer: str = "nearest", progress: bool = True):
    """Continue training one encoding's weights ``W`` ``(n_pfn, 200)`` under ``tc`` (e.g. at several tonic
    rates, the targets time-normalised): the same targets as :func:`train_walk` drew for ``encoding_seed``.
    Returns ``(W, history)``."""
    from ..learn import train as train_mod

    p, (gt,) = _gait_problem(cfg, tc, gait, [encoding_seed], margin_ms, placement, quantizer)
    W0 = np.asarray(W, np.float64)
    if W0.shape != (p.pfn_sign.shape[1], gt.targets.n_motor[0]):
        raise ValueError(f"W has shape {W0.shape}; expected ({p.pfn_sign.shape[1]}, {gt.targets.n_motor[0]})")
    p = p._replace(init_weights=(lambda n: W0[:, :n],))  # start from the given weights, not the CPG's draw
    fr = train_mod.fit(p, progress=progress, monitor=decoded_error_monitor(p, gt, code=PopulationCode.of(cfg)))
    return fr.trainer.weights()[0], fr.trainer.state.history


#: Tonic rates (Hz) a constructed walking readout is calibrated at (:func:`construct_walk`): the network's own
#: timing there, no target given; 250 Hz is the reference, and 350, 450 and 550 Hz are left out to judge it.
CALIBRATE_HZ: tuple[float, ...] = (200.0, 300.0, 400.0, 500.0, 600.0)


def _window_aim(gt: GaitTargets, cfg: CPGConfig) -> dict:
    """``construct_readout``'s arguments for a readout aimed at ``gt``'s coding windows: the windows, and the
    weight that fires one spike per arrival however closely a fast rate packs a run of windows
    (``readout.WINDOW_WEIGHT_PA``), with its latency."""
    from ..learn import readout as readout_mod

    w, lat = readout_mod.latency_curve(cfg.resolution)
    k = int(np.argmin(np.abs(w - readout_mod.WINDOW_WEIGHT_PA)))
    return {"window_ends_ms": gt.window_ends_ms, "weight_pa": float(w[k]), "latency_ms": float(lat[k])}


def construct_walk(cfg: CPGConfig, gait="walk", *, calibrate_hz=CALIBRATE_HZ, cycles=range(2, 8), seed: int = 0,
                   quantizer: str = "diffuse", margin_ms: float = MARGIN_MS, residual_weight: float = 0.75,
                   tune_latency: bool = False, normalise: str = "cycle", windows_per_cycle: int | None = None,
                   mirror: bool = False, motor_timing: bool = False, group: int = 1, aim: str = "time"):
    """A walking readout **constructed, not learned** (:func:`cpgjax.learn.readout.construct_readout`): the gait
    encoded over the CPG's cycle at 250 Hz (:func:`gait_targets`, encoding ``seed``), each desired spike played
    by one strong synapse from a PFN neuron chosen for its timing at 250 Hz and, time-normalised, at every rate
    of ``calibrate_hz`` (the network's own timing there: no target is given at those rates), in ``cycles`` of
    each run (0: the first). ``tune_latency``: each synapse's weight sets its motor spike's latency
    (``construct_readout(..., tune_latency=True)``), so the PFN neuron is chosen by its timing across rates alone
    among those arriving in the latency window. ``normalise``: ``cycle`` (for the cycle decoder) or ``phase``
    (each phase's time normalised apart, for the phase decoder). ``windows_per_cycle``: see
    :func:`gait_targets` (``"whole"``: the nearest whole number of windows in the cycle at 250 Hz, made even
    with ``mirror``); ``mirror``: the right legs' counts are the left partners' half a cycle on; on a CPG with
    ``mirror_halves`` the readout is mirrored too: each right leg's motor neuron gets its left partner's synapses
    from the PFN neurons half a cycle on (:func:`cpgjax.cpg.builder.mirror_pfn`), so that it plays the partner's
    spikes half a cycle later, timing errors included (the targets returned: :func:`mirrored_spikes`).
    ``motor_timing``: candidates judged across rates by the motor spikes they cause; ``group``: PFN neurons per
    desired spike, chosen so that their moves across rates cancel (both ``construct_readout``). ``aim``:
    ``"time"`` aims each desired spike at its time; ``"window"`` only at its coding window (the decoder counts
    spikes per window): the PFN neuron whose motor spike stays deepest inside it at every rate is chosen
    (``construct_readout(window_ends_ms=...)``) with synapses of ``readout.WINDOW_WEIGHT_PA`` (one spike per
    arrival at any rate), and the targets returned are the spikes played. Returns
    ``(W (n_pfn, n_motor) float32, GaitTargets, info)``."""
    from ..cpg.builder import build_cpg, mirror_pfn
    from ..learn import readout as readout_mod

    if aim not in ("time", "window"):
        raise ValueError(f"aim {aim!r}: expected 'time' or 'window'")
    cycles = [int(c) for c in cycles]
    if not cycles or min(cycles) < 0:
        raise ValueError(f"cycles {cycles}: expected cycle indices >= 0 (0: the first)")
    others = readout_mod.calibration_upstreams(cfg, calibrate_hz, cycles)
    ref, = readout_mod.calibration_upstreams(cfg, [SLOW_HZ], cycles)
    if ref.n_cycles < max(cycles) + 1:
        raise RuntimeError(f"the CPG ran {ref.n_cycles} complete cycles at {SLOW_HZ:g} Hz; cycles {cycles} need more")
    cycle_ms = float(np.median(np.diff(ref.onsets)[cycles]) * cfg.resolution)
    code = PopulationCode.of(cfg)
    if windows_per_cycle == "whole":
        windows_per_cycle = whole_windows(cycle_ms, code.window_ms, even=mirror)
    gt = gait_targets(gait, cycle_ms, code=code, seed=seed, margin_ms=margin_ms, quantizer=quantizer,
                      windows_per_cycle=windows_per_cycle, mirror=mirror)
    mirror_net = bool(mirror and cfg.mirror_halves)
    mp = mirror_pfn(cfg) if mirror_net else None
    if mirror_net:
        gt = mirrored_spikes(gt, code)
    sign = np.where(build_cpg(cfg).pfn_inhibitory, -1, 1)
    W, info = readout_mod.construct_readout(ref, gt.targets, sign, cycles=cycles, others=others,
                                            residual_weight=residual_weight, tune_latency=tune_latency,
                                            normalise=normalise, mirror=mp, motor_timing=motor_timing,
                                            group=group, **_window_aim(gt, cfg) if aim == "window" else {})
    if mirror_net:  # each right leg's neuron: its partner's synapses from the PFN neurons half a cycle on
        from ..robot.gaits import MIRROR_PAIRS

        N = code.neurons_per_joint
        for a, b in MIRROR_PAIRS:
            W[0, :, b * N:(b + 1) * N] = W[0, mp, a * N:(a + 1) * N]
    if aim == "window":
        gt = gt._replace(targets=readout_mod.played_targets(ref, W[:, :, : cfg.n_motor], cycles, normalise=normalise,
                                                            latency_ms=info["latency_ms"]))
    info = {**info, "calibration_rates_hz": [float(r) for r in calibrate_hz], "cycles": cycles, "cycle_ms": cycle_ms,
            "windows_per_cycle": windows_per_cycle, "mirror": mirror, "mirrored_readout": mirror_net, "aim": aim}
    return W[0, :, : cfg.n_motor], gt, info
