"""Why the learned walking CPG walks slower than the replayed gait: what a perfect ReSuMe
would walk, and how much the model's speed moves with small changes of the commands.

    python benchmarks/walk_gap.py          # writes benchmarks/results/walk_gap.json (about 3 minutes)
    python benchmarks/walk_gap.py --tiny   # 2 s walks, no file (keeps the script working in the tests)

Every walk is the learned walking CPG's run at 250 Hz (the ``learned`` preset, ``assets/walk_cpg_learned``;
``walking.network_walk``, as ``gait.py --walk-cpg learned``'s ``cpg_250``), or a stand-in for it on the same cycle
onsets, replayed on the MuJoCo model for 20 s:

* ``cpg``: the network's motor spikes, decoded (smoothed: what drives the robot; and raw);
* ``ideal_code_<quantizer>_<placement>``: the encoded targets themselves (the spikes a perfect ReSuMe would
  produce), laid on the run's cycles (carried on at the median period past the last onset) and decoded the
  same way; each window's count rounded to the nearest level or error-diffused (``cpgjax.cpg.coding``); with
  the paper's random placement and with evenly spaced spikes (``placement='even'``), each decoded with the
  sliding windows the robot uses and with windows aligned to the cycle (the encoder's own windows: no
  straddling);
* ``gait``: the gait itself at the run's phase (no code), raw and through the same smoothing;
* ``noise``: the replayed gait at the CPG's period with Gaussian noise added to every command (0.5 and 3 deg,
  8 draws each): the spread of the model's speed and heading under small command changes;
* ``decoders_across_rates``: the perfect code (diffused, random placement) at every rate of ``gait.py``'s sweep,
  time-normalised onto cycles of the CPG's period there, decoded by the sliding windows (smoothed) and by the
  cycle-aligned decoder (``walking.decode_aligned``), beside the gait replayed at that period;
* ``start_spread``: 40 s of the network at 250 and at 500 Hz, and its 20 s stretches starting every 2 s, each
  walked from a standing start (and the replay's the same way): how much one 20 s walk's heading drift is
  the luck of when it starts;
* ``frame_parity``: the gait replayed at periods of an odd and an even number of 20 ms control frames (and at
  the CPG's own periods), three 20 s stretches each, on 20 ms frames and, for the odd ones, on 10 ms frames:
  at an odd number the walk's second half (the other diagonal pair) is read half a frame later than the
  first, and the model turns (the 4 x 320 ms CPG's periods were 69.0 and 49.0 frames; the shipped one's are
  72.4 and 51.7, with half-periods within 0.2 frames of a whole number).

Each walk also reports which geoms touch the floor and for what share of the control ticks.
"""
from __future__ import annotations

import numpy as np

from common import replay_stretches, report, walk_args
from gait import SWEEP_HZ

from cpgjax.cpg.coding import SMOOTHING_WINDOWS, PopulationCode
from cpgjax.sim.inputs import RateSchedule
from cpgjax.robot import allbot, gaits
from cpgjax.tasks import walking
from cpgjax.robot.sim import metrics, replay
from cpgjax.robot.allbot import CONTROL_DT_S as DT


def _walk(cmd) -> dict:
    """Forward distance, heading drift, fall, and each geom's share of control ticks in contact with the floor
    (``contact_share``: the feet's stance shares; any other geom touching would show here too)."""
    touch: dict = {}

    def count(m, d, k):
        for g in {m.geom(c.geom1).name if m.geom(c.geom2).name == "floor" else m.geom(c.geom2).name
                  for c in d.contact[: d.ncon]}:
            touch[g] = touch.get(g, 0) + 1

    m = metrics(replay(cmd, DT, on_frame=count))
    out = {k: m[k] for k in ("forward_cm", "heading_drift_deg", "fell")}
    out["contact_share"] = {g: n / len(cmd) for g, n in sorted(touch.items())}
    return out


def aligned_decode(neurons, times_ms, onsets_ms, window_ms, n_ticks, code: PopulationCode, tick_ms=20.0):
    """Commands ``(n_ticks, 8)``: at each tick the last complete window of the cycle's own grid (windows of
    ``window_ms`` from the current cycle's onset; causal: only onsets before the tick), else the sliding one."""
    j = np.asarray(neurons) // code.neurons_per_joint
    t_sp = np.asarray(times_ms, np.float64)
    out = np.zeros((n_ticks, code.n_joints))
    for k in range(n_ticks):
        t, w = (k + 1) * tick_ms, float(window_ms[k])
        c = np.searchsorted(onsets_ms, t, side="right") - 1
        q = np.floor((t - onsets_ms[c]) / w) if c >= 0 else 0
        a, b = (onsets_ms[c] + (q - 1) * w, onsets_ms[c] + q * w) if q >= 1 else (t - w, t)
        sel = (t_sp > a + 1e-6) & (t_sp <= b + 1e-6)
        out[k] = np.bincount(j[sel], minlength=code.n_joints)
    return np.degrees(code.angles_of(out))


def main(argv=None):
    a, T = walk_args(argv, "walk_gap")
    w = walking.load_walk_cpg("learned")
    code = PopulationCode.of(w.cpg_config)
    net = walking.network_walk(w.cpg_config, w.W, w.period_curve, RateSchedule.constant(walking.SLOW_HZ), T,
                               **walking.decoding_of(w))
    on = net.onsets_ms - walking.WARMUP_MS  # from the start of the drive
    n_t = net.commands.shape[0]
    ok = ~np.isnan(net.wanted[:, 0])
    smooth = lambda x: code.smooth(x, SMOOTHING_WINDOWS)[0]  # noqa: E731
    rmse = lambda x: walking.rmse_deg(x[ok], net.wanted[ok])[0] if ok.any() else None  # noqa: E731
    out = {"cpg_period_ms": net.period_ms,
           "cpg": {"smoothed": _walk(net.commands), "raw": _walk(net.raw), "raw_rmse_deg": rmse(net.raw)}}
    cyc = float(w.meta["cycle_ms"])  # the training cycle: these are the very targets ReSuMe was given
    # The run's cycles, carried on past its last onset at the median period, so that the stand-ins cover the
    # whole walk (without this their last 1.3 s held no spike: every command 0 deg).
    per = net.period_ms or cyc
    ext = np.append(on, on[-1] + per * np.arange(1, int(np.ceil((n_t * 20.0 - on[-1]) / per)) + 2))
    for quantizer, placement in [(q, p) for q in ("nearest", "diffuse") for p in ("random", "even")]:
        gt = walking.gait_targets("walk", cyc, code=code, seed=int(w.meta["encoding_seed"]), placement=placement,
                                  quantizer=quantizer)  # the default margin (walking.MARGIN_MS), as trained
        nn = np.concatenate([gt.targets.neuron for _ in ext[:-1]])
        tt = np.concatenate([a0 + gt.targets.time_ms * (b0 - a0) / gt.cycle_ms for a0, b0 in zip(ext[:-1], ext[1:])])
        sl = walking.decode_sliding(nn, tt, 20.0, n_t, net.window_ms, code, smoothing=None)
        al = aligned_decode(nn, tt, ext, net.window_ms, n_t, code)
        out[f"ideal_code_{quantizer}_{placement}"] = {
            "sliding_raw_rmse_deg": rmse(sl), "aligned_raw_rmse_deg": rmse(al),
            "silent_ticks": int(((sl == 0).all(1) | (al == 0).all(1)).sum()),  # every joint at 0: no spike
            "sliding_smoothed": _walk(smooth(sl)), "sliding_raw": _walk(sl),
            "aligned_smoothed": _walk(smooth(al)), "aligned_raw": _walk(al)}
    ticks = walking.WARMUP_MS + (np.arange(n_t) + 1) * 20.0
    g = walking.gait_at_run("walk", ext + walking.WARMUP_MS, ticks)
    g = np.where(np.isnan(g), np.nanmean(g, axis=0), g)
    out["gait_at_run_phase"] = {"raw": _walk(g), "smoothed": _walk(smooth(g))}
    P = (out["cpg_period_ms"] or 1379.9) / 1000.0
    t = np.arange(n_t) * DT
    base = gaits.commands(t, P, "walk")
    rng = np.random.default_rng(0)
    out["noise"] = {"replay": _walk(base)}
    for sd in (0.5, 3.0):
        runs = [_walk(base + rng.normal(0, sd, base.shape)) for _ in range(2 if a.tiny else 8)]
        f, h = np.array([r["forward_cm"] for r in runs]), np.array([r["heading_drift_deg"] for r in runs])
        out["noise"][f"{sd:g}_deg"] = {"forward_cm": f.tolist(), "heading_drift_deg": h.tolist(),
                                       "forward_cm_min_median_max": [f.min(), float(np.median(f)), f.max()],
                                       "fell": sum(r["fell"] for r in runs)}
    out["decoders_across_rates"] = decoders_across_rates(w, T, (250.0, 500.0) if a.tiny else SWEEP_HZ)
    out["start_spread"] = start_spread(w, T, windows=2 if a.tiny else 11)
    out["frame_parity"] = frame_parity(w, T)
    return report(out, a.out, write=not a.tiny)


def decoders_across_rates(w, T: float, rates=SWEEP_HZ) -> dict:
    """The perfect code (the shipped encoding's targets, diffused, random placement) played at each tonic rate
    of ``rates``: time-normalised onto cycles of the CPG's period there (``period_curve``; cycle onsets every
    period from the drive's start), decoded by the sliding windows with their moving average (the decoder the
    learned CPG is judged with) and by the cycle-aligned decoder (``walking.decode_aligned``); each walked
    ``T`` s beside the gait replayed at that period. What the decoder alone does to the walk at other rates.
    ``cycle_whole_windows``: the same encoding in a whole number of equal windows per cycle
    (``gait_targets(windows_per_cycle=n)``, n the nearest to 20 ms windows: none of the cycle left out) through
    the cycle decoder with its windows; ``cycle_whole_windows_mirrored``: that code with each right leg's counts
    its left partner's half a cycle on (``mirror=True``: the quantiser's error alike on both sides)."""
    code = PopulationCode.of(w.cpg_config)
    cyc = float(w.meta["cycle_ms"])
    gt, g_m = (walking.gait_targets("walk", cyc, code=code, seed=int(w.meta["encoding_seed"]), quantizer="diffuse",
                                    mirror=m) for m in (False, True))
    n_win = walking.whole_windows(cyc, code.window_ms, even=True)  # even: the mirrored code needs half a cycle
    scale = cyc / (n_win * code.window_ms)  # the whole windows over the code's
    gw, gm = (walking.gait_targets("walk", cyc, code=code, seed=int(w.meta["encoding_seed"]), quantizer="diffuse",
                                   windows_per_cycle=n_win, mirror=m) for m in (False, True))
    n_t = int(round(T / DT))
    out = {}
    for rate in rates:
        P = walking.period_at(w.period_curve, rate)
        s = P / cyc
        on = np.arange(int(1000.0 * T / P) + 2) * P

        def played(g):  # the code time-normalised onto every cycle of the period P
            return (np.tile(g.targets.neuron, on.size - 1),
                    np.concatenate([o + np.round(g.targets.time_ms * s / 0.1) * 0.1 for o in on[:-1]]))

        nn, tt = played(gt)
        win = walking.window_for_rate(w.period_curve, rate, window_ms=code.window_ms)
        row = {"period_s": P / 1000.0,
               "sliding_smoothed": _walk(walking.decode_sliding(nn, tt, 20.0, n_t, win, code)),
               "cycle": _walk(walking.decode_aligned(nn, tt, on, 20.0, n_t, win, code)),
               "cycle_mirrored": _walk(walking.decode_aligned(*played(g_m), on, 20.0, n_t, win, code)),
               "cycle_whole_windows": _walk(walking.decode_aligned(*played(gw), on, 20.0, n_t, win * scale, code)),
               "cycle_whole_windows_mirrored": _walk(walking.decode_aligned(*played(gm), on, 20.0, n_t, win * scale,
                                                                            code)),
               "replay": _walk(gaits.commands(np.arange(n_t) * DT, P / 1000.0, "walk"))}
        out[f"{rate:g}_hz"] = row
    return out


def frame_parity(w, T: float) -> dict:
    """The replayed gait's heading drift and forward distance over three ``T`` s stretches (starting at 0, 1/3
    and 2/3 of a ``2 T`` s replay) at periods of 49 frames (0.98 s) and 69 frames (1.38 s: the periods of the
    4 x 320 ms CPG), of 48 and 50 frames, and at the shipped CPG's periods; the odd ones
    also on 10 ms frames (an even number of those). Per period and frame: drifts, distances and the largest
    ``|drift|``."""
    per = {"odd_49_frames": 0.98, "even_48_frames": 0.96, "even_50_frames": 1.0, "odd_69_frames": 1.38}
    for rate in (walking.SLOW_HZ, walking.FAST_HZ):
        per[f"cpg_{rate:g}_hz"] = w.period_curve[rate] / 1000.0
    out = {}
    for name, P in per.items():
        row = {"period_s": P, "frames_per_period": 1000.0 * P / allbot.SERVO_FRAME_MS}
        for dt in ((DT, 0.01) if name.startswith("odd") else (DT,)):
            ms = replay_stretches(P, T, dt)
            h = [m["heading_drift_deg"] for m in ms]
            row[f"frame_{1000 * dt:g}_ms"] = {"heading_drift_deg": h, "forward_cm": [m["forward_cm"] for m in ms],
                                               "max_abs_drift_deg": float(np.max(np.abs(h)))}
        out[name] = row
    return out


def start_spread(w, T: float, windows: int) -> dict:
    """How much one 20 s walk's figures depend on when it starts: one run of the network of ``2 T`` seconds per
    rate, and its 20 s stretches starting every ``T / (windows - 1)`` s replayed each from a standing start;
    the gait replayed at the CPG's period the same way. Per rate: every stretch's forward distance and heading
    drift, and the share of stretches with ``|drift| < 15 deg`` (the issue's floor)."""
    out = {}
    n = int(round(T / DT))
    offs = np.linspace(0, n, windows).astype(int)
    for rate in (walking.SLOW_HZ, walking.FAST_HZ):
        net = walking.network_walk(w.cpg_config, w.W, w.period_curve, RateSchedule.constant(rate), 2 * T,
                                   **walking.decoding_of(w))
        P = net.period_ms / 1000.0
        base = gaits.commands(np.arange(2 * n) * DT, P, "walk")
        row = {"cpg_period_s": P, "starts_s": (offs * DT).tolist()}
        for name, cmd in (("cpg", net.commands), ("replay", base)):
            ms = [metrics(replay(cmd[o:o + n], DT)) for o in offs]
            f, h = [m["forward_cm"] for m in ms], [m["heading_drift_deg"] for m in ms]
            row[name] = {"forward_cm": f, "heading_drift_deg": h, "fell": sum(m["fell"] for m in ms),
                         "share_drift_below_15deg": float(np.mean(np.abs(h) < 15))}
        out[f"{rate:g}_hz"] = row
    return out


if __name__ == "__main__":
    main()
