"""Walking metrics of open-loop gaits on the ALLBOT VR408 model (MuJoCo), 20 s each.

    python benchmarks/gait.py           # writes benchmarks/results/gait.json and prints the table
    python benchmarks/gait.py --tiny    # 2 s each, no file (keeps the script working in the tests)
    python benchmarks/gait.py --sweep-only [--walk-cpg DIR|learned] [--warmup-ms MS]   # results/gait_sweep.json

The ``cpg_*`` runs drive the model with the shipped walking CPG (``assets/walk_cpg``, made by
``benchmarks/walk_cpg.py --shipped``; ``--walk-cpg learned`` for the learned one): the whole network simulated
by the engine in one continuous run per object, its motor spikes decoded as the export says (its coding windows
following the CPG's own phases), from a standing start: the walk is counted from the network's first cycle
(``--warmup-ms`` runs the network that long before it drives the model). The replay keys compare them with the
gait replayed at the CPG's own measured periods.
"""
from __future__ import annotations

import numpy as np

from common import replay_stretches, report, walk_args

from cpgjax.sim.inputs import RateSchedule
from cpgjax.robot import allbot
from cpgjax.tasks import walking
from cpgjax.robot.sim import gait_rollout, metrics, replay
from cpgjax.robot.allbot import CONTROL_DT_S as DT

NOMINAL_S = 1.6  # walk-forward period at nominal speed: the library's walkforward with speedms = 160


SWEEP_HZ = tuple(range(200, 601, 50))  # the tonic rates of cpg_rate_sweep
RAMP_HZ = (250.0, 500.0)  # cpg_ramp: from the first to the second over the walk, in 0.5 s steps


def main(argv=None):
    a, T = walk_args(argv, "gait", extra=_extra_args)
    if not (np.isfinite(a.warmup_ms) and a.warmup_ms >= 0):
        raise SystemExit(f"--warmup-ms {a.warmup_ms}: expected a time >= 0 ms")
    try:
        w = walking.load_walk_cpg(a.walk_cpg)
    except (OSError, ValueError) as e:  # CheckpointError is a ValueError
        raise SystemExit(f"--walk-cpg {a.walk_cpg!r}: {e}") from None
    if a.sweep_only:  # the speed-control runs alone, e.g. for a candidate export (--walk-cpg)
        if a.out == walk_args([], "gait")[0].out:
            a.out = a.out.replace("gait.json", "gait_sweep.json")
        rates = SWEEP_HZ[::4] if a.tiny else SWEEP_HZ
        out = {"walk_cpg": w.meta.get("made_by", "?"), "warmup_ms": a.warmup_ms,
               "cpg_rate_sweep": cpg_rate_sweep(w, T, rates, a.warmup_ms),
               "cpg_ramp": cpg_ramp(w, T, a.warmup_ms)}
        out["speed_floors"] = speed_floors(out)
        return report(out, a.out, write=not a.tiny)
    switch_t = 5.5 * NOMINAL_S  # the middle of the sixth cycle
    runs = {
        "nominal": ("walk", NOMINAL_S, NOMINAL_S),
        "fast": ("walk", NOMINAL_S / 2, NOMINAL_S / 2),
        "switch": ("walk", [(0.0, NOMINAL_S), (switch_t, NOMINAL_S / 2)], None),
        "second_gait": ("creep", 2.0, 2.0),
    }
    out = {}
    for name, (kind, sched, period) in runs.items():
        r = gait_rollout(kind, sched, T)
        out[name] = {"gait": kind, "period_schedule_s": sched, **metrics(r, period_s=period)}
        if name == "switch" and not a.tiny:
            x, t = r.pos[:, 0], r.t
            before = (x[(t >= switch_t - NOMINAL_S) & (t < switch_t)][-1] - x[t >= switch_t - NOMINAL_S][0]) / NOMINAL_S
            after = (x[t >= switch_t + NOMINAL_S / 2][0] - x[t >= switch_t][0]) / (NOMINAL_S / 2)
            out[name]["speed_before_cm_s"] = 100 * before
            out[name]["speed_first_fast_cycle_cm_s"] = 100 * after
    out["speed_ratio_fast_over_nominal"] = out["fast"]["speed_cm_s"] / out["nominal"]["speed_cm_s"]
    if not a.tiny:  # how speed depends on the period: it saturates where the servos stop tracking
        out["walk_period_sweep"] = {str(p): {k: v for k, v in metrics(gait_rollout("walk", p, T)).items()
                                             if k in ("forward_cm_20s", "fell", "heading_drift_deg", "joint_rmse_deg")}
                                    for p in (0.8, 0.88, 0.92, 0.96, 1.0, 1.04, 1.08, 1.1, 1.19, 1.2, 1.25, 1.3,
                                              1.4, 1.45, 1.5, 1.6, 1.68, 1.8, 2.0, 2.2, 2.4, 3.0)}
        out["walk_layouts"] = layout_study(T)
        out["trot_1s"] = metrics(gait_rollout("trot", 1.0, T))
    out["walk_cpg"], out["warmup_ms"] = w.meta.get("made_by", "?"), a.warmup_ms
    out.update(cpg_walks(w, T, a.warmup_ms))
    out["cpg_rate_sweep"] = cpg_rate_sweep(w, T, SWEEP_HZ[::4] if a.tiny else SWEEP_HZ, a.warmup_ms)
    out["cpg_ramp"] = cpg_ramp(w, T, a.warmup_ms)
    out["speed_floors"] = speed_floors(out)
    return report(out, a.out, write=not a.tiny)


def _extra_args(ap):
    ap.add_argument("--sweep-only", action="store_true", help="only cpg_rate_sweep and cpg_ramp")
    ap.add_argument("--walk-cpg", default=None, help="a walking CPG's export folder, or a preset's name "
                    f"({', '.join(walking.WALK_CPG_PRESETS)}; default: the shipped one)")
    ap.add_argument("--warmup-ms", type=float, default=0.0,
                    help="the network runs this long before it drives the robot (0, the default: a standing start, "
                    "the walk counted from the network's first cycle)")


def cpg_rate_sweep(w, T: float, rates=SWEEP_HZ, warmup_ms: float = 0.0) -> list:
    """The walking CPG at each constant tonic rate (the full network, one continuous run each, driven
    from ``warmup_ms`` into it; 0: from a standing start), and the walk gait replayed at the period the CPG
    measured there: the speed knob over its whole range."""
    rows = []
    for rate in rates:
        _, m = _cpg_run(w, RateSchedule.constant(float(rate)), T, warmup_ms)
        P = m["cpg_period_s"]
        rep = metrics(gait_rollout("walk", P, T)) if P else None
        rows.append({"rate_hz": float(rate), "cpg_period_s": P, "forward_cm_20s": m["forward_cm_20s"],
                     "heading_drift_deg": m["heading_drift_deg"], "fell": m["fell"],
                     "decoded_rmse_deg": m["decoded_rmse_deg"],
                     "replay_forward_cm_20s": rep["forward_cm_20s"] if rep else None,
                     "replay_heading_drift_deg": rep["heading_drift_deg"] if rep else None})
    return rows


def cpg_ramp(w, T: float, warmup_ms: float = 0.0) -> dict:
    """The tonic rate ramped from RAMP_HZ[0] to RAMP_HZ[1] over the walk in 0.5 s steps (after the network's
    ``warmup_ms`` at the first rate)."""
    n = max(2, int(round(T / 0.5)))
    times = (0.0,) + tuple(round(warmup_ms + 500.0 * k, 1) for k in range(1, n))
    rates = tuple(float(x) for x in np.linspace(RAMP_HZ[0], RAMP_HZ[1], n))
    _, m = _cpg_run(w, RateSchedule(times, rates), T, warmup_ms)
    keep = ("forward_cm_20s", "heading_drift_deg", "fell", "decoded_rmse_deg", "max_roll_deg", "max_pitch_deg")
    return {"ramp_hz": list(RAMP_HZ), "steps": n, **{k: m[k] for k in keep}}


def rises_with_rate(fwd) -> bool:
    """The rising floor: each forward distance (in rate order) >= the one before minus 5%; a missing one fails."""
    return None not in fwd and all(b >= 0.95 * a for a, b in zip(fwd, fwd[1:]))


def keeps_share_of_replay(fwd, replay, share: float = 0.8) -> bool:
    """Every forward distance >= ``share`` of the replayed gait's at the same period (a missing replay fails)."""
    return all(p and f >= share * p for f, p in zip(fwd, replay))


def speed_floors(out: dict) -> dict:
    """The walking robot at any speed: no fall, |heading drift| < 15 deg, forward >= 80% of the replay at the
    same period, forward rising with the rate (each >= the previous minus 5%), over the sweep and the ramp."""
    sw = out["cpg_rate_sweep"]
    fwd = [r["forward_cm_20s"] for r in sw]
    return {
        "no_fall": not any(r["fell"] for r in sw) and not out["cpg_ramp"]["fell"],
        "heading_drift_below_15deg": all(abs(r["heading_drift_deg"]) < 15 for r in sw)
                                     and abs(out["cpg_ramp"]["heading_drift_deg"]) < 15,
        "forward_ge_0.8_of_replay": keeps_share_of_replay(fwd, [r["replay_forward_cm_20s"] for r in sw]),
        "forward_rises_with_rate": rises_with_rate(fwd),
        "rates_failing_drift": [r["rate_hz"] for r in sw if abs(r["heading_drift_deg"]) >= 15],
    }


def layout_study(T: float) -> dict:
    """Which CPG phase layout to walk with: each layout's NPG period at 250 and 500 Hz (and in 20 ms control
    frames: at an odd number the model turns, see walk_gap.py's frame_parity), the walk replayed at those periods
    and at +-1 and +-2% around them (the replay's speed varies that much with the exact period): the mean
    forward distance at each, and their ratio, the gain the CPG could show at best; and the replay's heading
    drift at each period over three 20 s stretches."""
    out = {}
    for name, durs in (("4x400", (400.0,) * 4), ("4x300", (300.0,) * 4), ("4x320", (320.0,) * 4),
                       ("4x350", (350.0,) * 4), ("320_350_320_350", (320.0, 350.0, 320.0, 350.0))):
        curve = walking.period_curve(walking.walk_cpg_config(phase_durations=durs), (walking.SLOW_HZ, walking.FAST_HZ))
        fwd, drift = {}, {}  # drift: the heading at the period itself, three stretches (walk_gap's frame_parity)
        for rate, per_ms in curve.items():
            P = per_ms / 1000.0
            fwd[str(rate)] = [metrics(gait_rollout("walk", P * f, T))["forward_cm_20s"] for f in (0.98, 0.99, 1.0, 1.01, 1.02)]
            drift[str(rate)] = [x["heading_drift_deg"] for x in replay_stretches(P, T)]
        m = {r: float(np.mean(v)) for r, v in fwd.items()}
        out[name] = {"period_ms": {str(r): v for r, v in curve.items()}, "frames_per_period": {
                         str(r): v / allbot.SERVO_FRAME_MS for r, v in curve.items()}, "heading_drift_deg_3_starts": drift,
                     "forward_cm_20s_at_0.98_to_1.02": fwd,
                     "mean_forward_cm_20s": m, "gain_500_over_250": m[str(walking.FAST_HZ)] / m[str(walking.SLOW_HZ)]}
    return out


def _cpg_run(w, sched, T, warmup_ms: float = 0.0):
    """One walk from the full network, driven from ``warmup_ms`` into the run; ``body_lengths_per_cycle`` at the
    CPG's measured period (as the replayed runs report it at theirs; None for a schedule with a switch, as for
    the replayed switch)."""
    net = walking.network_walk(w.cpg_config, w.W, w.period_curve, sched, T, warmup_ms=warmup_ms,
                               **walking.decoding_of(w))
    r = replay(net.commands, DT)
    tot, per = walking.decoded_error(net)
    period = net.period_ms / 1000.0 if net.period_ms else None
    return net, {"tonic_schedule_hz": [[float(t) / 1000.0 - warmup_ms / 1000.0, float(x)]
                                       for t, x in zip(sched.times, sched.rates)],
                 "cpg_period_s": period, **metrics(r, period_s=period if len(sched.rates) == 1 else None),
                 "decoded_rmse_deg": tot, "decoded_rmse_deg_joint": [float(x) for x in per]}


def cpg_walks(w, T: float, warmup_ms: float = 0.0) -> dict:
    """The walking CPG ``w`` at 250 Hz, 500 Hz and switched mid-phase, and the replay at the same periods."""
    out = {}
    net250, out["cpg_250"] = _cpg_run(w, RateSchedule.constant(walking.SLOW_HZ), T, warmup_ms)
    P250 = out["cpg_250"]["cpg_period_s"]
    _, out["cpg_500"] = _cpg_run(w, RateSchedule.constant(walking.FAST_HZ), T, warmup_ms)
    P500 = out["cpg_500"]["cpg_period_s"]
    # the switch: the middle of phase 1 of the cycle running 8.8 s into the walk (after any warm-up)
    iv = net250.phase_intervals[1]
    t_mid = iv.mean(axis=1)
    t_sw = float(t_mid[np.argmin(np.abs(t_mid - (warmup_ms + min(8800.0, 440.0 * T))))])
    t_sw = round(t_sw, 1)
    _, out["cpg_switch"] = _cpg_run(w, RateSchedule((0.0, t_sw), (walking.SLOW_HZ, walking.FAST_HZ)), T, warmup_ms)
    out["cpg_switch"]["switch_in_phase"] = 1
    rep250 = metrics(gait_rollout("walk", P250, T)) if P250 else None
    rep500 = metrics(gait_rollout("walk", P500, T)) if P500 else None
    sp = lambda m: m["speed_cm_s"]  # noqa: E731
    out["replay_at_cpg_periods"] = {"period_250_s": P250, "period_500_s": P500, "replay_250": rep250,
                                    "replay_500": rep500}
    out["cpg_speed_over_replay"] = sp(out["cpg_250"]) / sp(rep250) if rep250 else None
    out["speed_ratio_500_over_250"] = sp(out["cpg_500"]) / sp(out["cpg_250"])
    out["replay_speed_ratio_same_periods"] = sp(rep500) / sp(rep250) if rep250 and rep500 else None
    out["decoded_rmse_deg"] = out["cpg_250"]["decoded_rmse_deg"]
    g = out["replay_speed_ratio_same_periods"]
    out["floors"] = {
        "no_fall": not any(out[k]["fell"] for k in ("cpg_250", "cpg_500", "cpg_switch")),
        "heading_drift_below_15deg": all(abs(out[k]["heading_drift_deg"]) < 15 for k in ("cpg_250", "cpg_500", "cpg_switch")),
        "cpg_speed_over_replay_ge_0.8": bool(out["cpg_speed_over_replay"] and out["cpg_speed_over_replay"] >= 0.8),
        "replay_gain_ge_1.25": bool(g and g >= 1.25),
        "cpg_gain_ge_0.9_of_replay_gain": bool(g and out["speed_ratio_500_over_250"] - 1 >= 0.9 * (g - 1)),
    }
    return out


if __name__ == "__main__":
    main()
