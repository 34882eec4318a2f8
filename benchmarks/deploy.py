"""Deployment figures: the live CPG's real-time factor, streams through the firmware stand-in and through the
real firmware on simavr, and the firmware's pulse-width errors.

    python benchmarks/deploy.py           # writes benchmarks/results/deploy.json and prints it
    python benchmarks/deploy.py --tiny    # a few seconds, no file (keeps the script working in the tests)
    python benchmarks/deploy.py --only-walking-cpg --runs 4   # results/deploy_walking_cpg.json: beside the learned one

* live CPG: the default CPG (4 phases, 8 x 25 motor neurons) with 150 (the deploy default), 250 and 500
  (the paper's largest) PFN neurons per phase and constructed readout weights, run as ``cpgjax deploy cpg``
  runs it (100 ms chunks, background thread); real-time factor = simulated / compute time, per run of
  ``--cpg-seconds`` after a warm-up (compilation and the first cycle excluded), rounds interleaved, median
  over ``--runs``.
* streams at 50 Hz: a gait through the Python stand-in on a pty (``--stream-seconds``); the live CPG through
  the stand-in (does the driver keep its schedule?); a gait through the compiled firmware on simavr.
* pulse widths: the firmware on simavr, 7 poses x 8 servos, error in degrees after flips and offsets.
* the walking CPG (the shipped export unless ``--weights``), live as ``cpgjax deploy cpg`` runs it, 20 s through
  the firmware on simavr with ``+`` typed 7 times at half time: frames lost, the pulses against the sent angles,
  its real-time factor while streaming.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from common import report
from cpgjax.robot.allbot import CONTROL_DT_S as DT


def live_cpg_rtf(pfn_size: int, seconds: float, runs: int) -> tuple[dict, object]:
    """Real-time factor of the live CPG source as ``cpgjax deploy cpg`` runs it (100 ms chunks in a
    background thread): simulated time / compute time, per run, after a warm-up."""
    from cpgjax import CPGConfig, build_cpg
    from cpgjax.live.sources import CPGSource, gait_readout_weights

    cfg = CPGConfig(pfn_size=pfn_size)
    cpg0 = build_cpg(cfg)
    t = time.perf_counter()
    W, info = gait_readout_weights(cpg0, "walk")
    t_readout = time.perf_counter() - t
    src = CPGSource(build_cpg(cfg, motor_weights=W))
    t = time.perf_counter()
    src.warm_up(1200.0)
    t_warm = time.perf_counter() - t
    return dict(neurons=cpg0.net.n, synapses=cpg0.net.n_synapses, pfn_size=cfg.pfn_size,
                readout_s=t_readout, warmup_s_incl_compile=t_warm, period_ms=info["period_ms"],
                seconds_per_run=seconds, runs=runs, rtf_per_run=[], engine_retries=0), src


def measure_rtf(srcs: dict, seconds: float, runs: int) -> None:
    """Interleaved rounds (this machine's speed drifts over minutes): each source runs ``seconds``."""
    for _ in range(runs):
        for info, src in srcs.values():
            c0, m0 = src.compute_s, src.sim_ms
            for _ in range(int(round(seconds / DT))):
                src.next(DT)
            info["rtf_per_run"].append((src.sim_ms - m0) / 1000.0 / (src.compute_s - c0))
    for info, src in srcs.values():
        info["rtf_median"] = float(np.median(info["rtf_per_run"]))
        info["engine_retries"] = src.sim.retries


def stream(source, port, seconds):
    from cpgjax.robot.serial import Driver

    with Driver(port, out=None) as d:
        s = d.stream(source, seconds).summary()
    return {k: s[k] for k in ("sent", "acked", "nacked", "lost", "latency_ms_median", "latency_ms_p99",
                              "latency_ms_max", "late_ticks", "max_lag_ms", "source_ms_median", "source_ms_max",
                              "wall_s")}


def firmware_figures(stream_s: float) -> dict:
    from cpgjax.robot import allbot, servo, simavr
    from cpgjax.robot.serial import Driver
    from cpgjax.live.sources import GaitSource

    miss = simavr.missing_tools()
    if miss:
        return {"skipped": f"missing {miss}"}
    us_per_deg = (allbot.PULSE_US[1] - allbot.PULSE_US[0]) / 180.0

    class Const:
        def __init__(self, a):
            self.a = a

        def next(self, dt):
            return self.a

    rng = np.random.default_rng(0)
    poses = [np.full(8, 45.0), np.array([30, 60, 90, 120, 10, 170, 45, 100.0])] + \
        [np.round(rng.uniform(0, 180, 8), 1) for _ in range(3)] + [np.zeros(8), np.full(8, 180.0)]
    with simavr.SimAVR() as board:
        errs = []
        with Driver(board.port, out=None) as d:
            for p in poses:
                d.stream(Const(p), 0.45)
                board.settle(d.link)
                errs.append((board.widths_us() - servo.pulse_us(servo.written_angles(p))) / us_per_deg)
        errs = np.array(errs)
        gait = stream(GaitSource("walk", 1.6), board.port, stream_s)
        sim_wall = board.sim_wall[-1] if board.sim_wall else None
    return dict(pulse_error_deg_max_abs=float(np.abs(errs).max()), pulse_error_deg_mean=float(errs.mean()),
                pulse_error_deg_std=float(errs.std()), poses=len(poses), stream_walk=gait,
                sim_us_vs_wall_us_last=sim_wall)


class _Keys:
    """Stand-in for a terminal: types ``keys`` once, at tick ``at`` (as a user pressing + or - would)."""

    def __init__(self, keys: str, at: int):
        self.keys, self.at, self.k = keys, at, 0

    def poll(self):
        self.k += 1
        return list(self.keys) if self.k == self.at + 1 else []


def follow_error_deg(pulses: np.ndarray, sent: np.ndarray, arrive_us: np.ndarray, jitter_us: float = 500.0) -> dict:
    """How closely the board's pulses follow what was sent: ``pulses`` ``(n, 3)`` (servo, rise us, width us; the
    board's simulated clock) from :meth:`SimAVR.snapshot`; ``sent`` ``(K, 8)`` the frames' angles and
    ``arrive_us`` ``(K,)`` when each was complete on the board (the same clock: the harness's record of when the
    host's bytes entered the UART, plus the UART's time per byte). The expected pulse replays the firmware on the
    frames as they arrived, late ones and bunched ones included: at every servo frame's update (the falling edge
    of the last servo's pulse) each servo's target is the last frame in, and the servo moves toward it by at
    most the slew limit (600 deg/s x 20 ms = 12 deg), in tenths as the firmware does; then flips and offsets
    (``written_angles``). A frame complete within ``jitter_us`` of an update (its parsing) may have been applied
    at it or at the next: the error is then the distance to the nearer of the two. Judged: the pulses after the
    third frame's arrival, of servo frames updated before the last frame's."""
    from cpgjax.robot import allbot, protocol, servo

    lo, hi = allbot.PULSE_US
    step = servo.slew_step_tenths()
    tgt = protocol.to_tenths(sent)  # (K, 8)
    arr = np.asarray(arrive_us, np.float64)
    last = pulses[pulses[:, 0] == allbot.N_SERVOS - 1]
    updates = np.sort(last[:, 1] + last[:, 2])  # each servo frame's update: the last servo's falling edge
    errs = []
    for i in range(allbot.N_SERVOS):
        q = pulses[pulses[:, 0] == i]
        t, a = q[:, 1], (q[:, 2] - lo) / (hi - lo) * 180.0
        j = np.searchsorted(updates, t) - 1  # the update each pulse shows
        has = j >= 0
        t, a, u = t[has], a[has], updates[j[has]]
        k1 = np.searchsorted(arr, u - jitter_us, side="right") - 1
        k2 = np.searchsorted(arr, u + jitter_us, side="right") - 1
        s_lo = s_hi = int(protocol.to_tenths(allbot.NEUTRAL_DEG))
        lo_t, hi_t = np.empty(t.size), np.empty(t.size)
        for m in range(t.size):
            cand = [tgt[k, i] if k >= 0 else s_lo for k in {int(k1[m]), int(k2[m])}]
            new = [int(servo.slew_tenths(x, T, step)) for x in (s_lo, s_hi) for T in cand]
            s_lo, s_hi = min(new), max(new)
            lo_t[m], hi_t[m] = s_lo, s_hi
        w = [servo.written_angles(np.column_stack([protocol.from_tenths(x)] * allbot.N_SERVOS))[:, i]
             for x in (lo_t, hi_t)]
        wl, wh = np.minimum(*w), np.maximum(*w)  # a flipped servo swaps the bounds
        ok = (k1 >= 2) & (u < arr[-1])
        errs.append(np.maximum(0.0, np.maximum(wl - a, a - wh))[ok])
    e = np.concatenate(errs)
    if not e.size:
        raise ValueError("no pulse of the board falls within the stream's frames: nothing to compare")
    return {"follow_error_deg_median": float(np.median(e)), "follow_error_deg_max": float(e.max()),
            "pulses_compared": int(e.size), "pulses_over_1deg": int(np.sum(e > 1.0))}


def walking_cpg_firmware(seconds: float, weights: str | None = None) -> dict:
    """``cpgjax deploy cpg`` as shipped (the shipped walking CPG, live; ``weights``: another export or preset)
    streamed through the compiled firmware on simavr, with ``+`` typed 7 times at half time (250 -> 487 Hz
    tonic): frames lost, how the pulse widths follow the sent angles, and the decoded period before and after the
    key."""
    from cpgjax.robot import simavr
    from cpgjax.live.deploy import make_source
    from cpgjax.robot.serial import Driver

    miss = simavr.missing_tools()
    if miss:
        return {"skipped": f"missing {miss}"}
    src = make_source("cpg", weights=weights, out=None)
    sent, ends = [], []
    n = int(round(seconds / DT))
    rate0, win0 = src.tonic_hz, src.window_ms
    with simavr.SimAVR() as board:
        with Driver(board.port, out=None) as d:
            def on_tick(k, t, a):
                sent.append(a.copy())
                ends.append(d.link.tx_bytes)  # the frame's last byte, counted in the host's bytes

            st = d.stream(src, seconds, on_tick=on_tick, keys=_Keys("+" * 7, n // 2))
            board.settle(d.link)  # a board behind the wall clock catches up; its late answers count
            s = st.summary()
            assert s["reconnects"] == 0, "the link reconnected: the host's byte count restarted"
        pulses = board.snapshot()
        arrive_us = simavr.byte_arrivals_us(board.received, ends, simavr.BYTE_US)
    src.close()
    sent = np.asarray(sent)

    def period_ms(x):  # the knee front-left's autocorrelation peak, in ms (None: under 2.2 s of it)
        if x.size < 110:
            return None
        x = x - x.mean()
        ac = np.correlate(x, x, "full")[x.size - 1:]
        return 20.0 * (25 + int(np.argmax(ac[25:100])))

    half = len(sent) // 2
    out = {k: s[k] for k in ("sent", "acked", "nacked", "lost", "late_ticks", "max_lag_ms", "latency_ms_median",
                             "latency_ms_p99", "source_ms_median", "wall_s")}
    out.update(follow_error_deg(pulses, sent, arrive_us))
    out.update(tonic_before_hz=rate0, tonic_after_hz=src.tonic_hz, window_before_ms=win0, window_after_ms=src.window_ms,
               decoded_period_before_ms=period_ms(sent[25:half, 4]), decoded_period_after_ms=period_ms(sent[half + 25:, 4]),
               rtf=src.rtf)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--cpg-seconds", type=float, default=5.0)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--stream-seconds", type=float, default=30.0)
    ap.add_argument("--no-firmware", action="store_true")
    ap.add_argument("--walking-seconds", type=float, default=20.0, help="the walking CPG through the firmware")
    ap.add_argument("--only-walking-cpg", action="store_true", help="only the walking CPG through the firmware (and "
                    "its real-time factor), into results/deploy_walking_cpg.json unless --out says otherwise")
    ap.add_argument("--weights", default=None, help="the walking CPG: an export folder or a preset (default: the "
                    "shipped one)")
    ap.add_argument("--out", default=None, help="results file (default: results/deploy.json)")
    a = ap.parse_args(argv)
    if a.tiny:
        a.cpg_seconds, a.runs, a.stream_seconds = 0.2, 1, 1.0
    from cpgjax.robot.emulator import Emulator
    from cpgjax.live.sources import GaitSource

    res = os.path.join(os.path.dirname(__file__), "results")
    if a.only_walking_cpg:  # and the learned preset beside it, round by round: the real-time factors side by side
        from cpgjax.tasks import walking

        w = walking.load_walk_cpg(a.weights)
        secs = 2.0 if a.tiny else a.walking_seconds
        runs = {"walking": [], "learned": []}
        for _ in range(1 if a.tiny else a.runs // 2):
            runs["walking"].append(walking_cpg_firmware(secs, a.weights))
            runs["learned"].append(walking_cpg_firmware(secs, "learned"))
        rtf = {k: [r.get("rtf") for r in v] for k, v in runs.items()}
        out = {"walk_cpg": w.meta.get("made_by", "?"), "pfn_size": w.cpg_config.pfn_size,
               "walking_cpg_firmware_simavr": runs["walking"][0], "rtf_per_round": rtf,
               "rtf_over_learned_per_round": [x / y for x, y in zip(rtf["walking"], rtf["learned"]) if x and y],
               "learned_cpg_firmware_simavr": runs["learned"][0]}
        return report(out, a.out or os.path.join(res, "deploy_walking_cpg.json"), write=not a.tiny)
    a.out = a.out or os.path.join(res, "deploy.json")
    out = {}
    sizes = (100,) if a.tiny else (150, 250, 500)  # 150: the deploy default; 500: the paper's largest PFN
    srcs = {n: live_cpg_rtf(n, a.cpg_seconds, a.runs) for n in sizes}
    measure_rtf(srcs, a.cpg_seconds, a.runs)
    out["live_cpg"] = {str(n): info for n, (info, _) in srcs.items()}
    with Emulator() as emu:
        out["stream_walk_emulator"] = stream(GaitSource("walk", 1.6), emu.port, a.stream_seconds)
    for n, (_, src) in srcs.items():
        if n in (100, 150, 500):
            with Emulator() as emu:
                c0, m0 = src.compute_s, src.sim_ms
                r = stream(src, emu.port, min(a.stream_seconds, 10.0))
                r["rtf_while_streaming"] = (src.sim_ms - m0) / 1000.0 / (src.compute_s - c0)
                out[f"stream_live_cpg_{n}_emulator"] = r
        src.close()
    if not a.no_firmware:
        out["firmware_simavr"] = firmware_figures(min(a.stream_seconds, 10.0))
        out["walking_cpg_firmware_simavr"] = walking_cpg_firmware(2.0 if a.tiny else a.walking_seconds, a.weights)
    return report(out, a.out, write=not a.tiny)


if __name__ == "__main__":
    main()
