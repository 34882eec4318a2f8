"""A constructed readout across tonic rates: one strong PFN synapse per desired spike instead of learned weights.

Random targets as ``cpgjax train --random N`` draws them, on the recommended network (plus ``--cpg`` changes);
the weights come from :func:`cpgjax.learn.readout.construct_readout` (no training): the PFN neurons that fire
exactly once per cycle in the trainer's cycles at 250 Hz and at each ``--calibrate`` rate are the candidates, and
each desired spike gets the candidate whose arrival best aims it, weighing its largest time-normalised move
across the calibration rates by ``--residual-weight``. The result is a folder like ``cpgjax train --out``
(``targets.npz``, the weights, and ``construct.json``: how well the choice could aim); judge it with
``python benchmarks/speed_modulation.py --dir DIR --rates 200,250,300,400,500,600 --out speed_lever_NAME.json``.

    python benchmarks/speed_construct.py --out DIR [--n-targets 8] [--calibrate 300,400,500,600] [--cycles 1-9]
                                         [--judge speed_construct_startup.json]
                                         [--residual-weight 1 | --aim-window 1.5] [--tune-latency] [--train-epochs N]
                                         [--cpg "{'w_tonic_pfn': 100.0}"] [--tiny]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from common import lever_args, lever_problem, report  # noqa: E402
from cpgjax.learn import targets as T  # noqa: E402
from cpgjax.learn.checkpoint import export_weights  # noqa: E402
from cpgjax.learn.readout import constructed_start  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    lever_args(ap, "the folder to write (default: a temporary one)")
    ap.add_argument("--calibrate", default="300,400,500,600", help="calibration rates (Hz, comma list; '' none)")
    ap.add_argument("--cycles", default=None, help="FIRST-LAST: the cycles the candidates must fire once in (default: "
                    "the trainer's, 5-7); 1-9 takes the start-up cycles in, their spread then weighs as a residual")
    ap.add_argument("--residual-weight", type=float, default=1.0)
    ap.add_argument("--judge", default=None, help="also judge cycles 1-9 at 250 Hz in the full network and write "
                    "this results file (a name under results/)")
    ap.add_argument("--aim-window", type=float, default=None, help="ms: the least residual among the candidates "
                    "that aim within this (instead of the weighted sum)")
    ap.add_argument("--tune-latency", action="store_true", help="set each synapse's weight so that its motor "
                    "spike lands on the desired time (construct_readout's tune_latency)")
    ap.add_argument("--train-epochs", type=int, default=0, help="then train the constructed synapses' weights (only "
                    "those) with the recommended trainer for this many epochs at 250 Hz")
    a = ap.parse_args(argv)
    if a.train_epochs < 0:
        ap.error("--train-epochs must be >= 0")
    try:
        rates = [float(x) for x in a.calibrate.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--calibrate {a.calibrate!r}: expected a comma list of rates in Hz")
    cfg, tc, p = lever_problem(ap, a)
    if a.tiny:
        rates = rates[:1]
    cycles = list(range(tc.skip_cycles, tc.skip_cycles + tc.train_cycles))  # the trainer's cycles
    if a.cycles is not None:
        try:
            lo, hi = (int(x) for x in a.cycles.split("-"))
        except ValueError:
            ap.error(f"--cycles {a.cycles!r}: expected FIRST-LAST, e.g. 1-9")
        if not 0 <= lo <= hi < p.upstreams[0][0].n_cycles:
            ap.error(f"--cycles {a.cycles}: the upstream run has cycles 0-{p.upstreams[0][0].n_cycles - 1}")
        cycles = list(range(lo, hi + 1))
    try:
        p, info = constructed_start(p, calibrate_hz=rates, cycles=cycles, residual_weight=a.residual_weight,
                                    aim_window_ms=a.aim_window, tune_latency=a.tune_latency)
    except ValueError as e:
        ap.error(str(e))
    W = p.start_weights
    if a.train_epochs:  # the trainer's rule on the constructed synapses only, at the first rate
        from cpgjax.learn.train import fit

        tr = fit(p._replace(train_config=p.train_config.replace(epochs=a.train_epochs)), progress=False).trainer
        W = tr.weights()
        info["training"] = {"epochs": a.train_epochs, "support_only": True, "ran_epochs": int(tr.state.epoch),
                            "stopped": int((tr.stopped_epochs() >= 0).sum())}
    out = a.out or tempfile.mkdtemp(prefix="speedconstruct-")
    os.makedirs(out, exist_ok=True)
    T.save(os.path.join(out, "targets.npz"), p.targets)
    export_weights(out, cfg, W, p.targets.n_motor)
    info = {**info, "n_targets": p.targets.n_targets}
    with open(os.path.join(out, "construct.json"), "w") as f:
        json.dump(info, f)
    summary = {"out": out, **info}
    if a.judge is not None:  # the start-up and the steady cycles judged as random_targets.py does, at 250 Hz
        summary = {"construction": info, **judge_cycles(cfg, p.targets, W, tc.tol_ms),
                   "startup_map": startup_map(p.upstreams[0][0])}
        return report(summary, os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                                            os.path.basename(a.judge)), write=not a.tiny)
    print(json.dumps(summary))
    return summary


def startup_map(up) -> list:
    """Per cycle 1-9 of the 250 Hz upstream (those it has): its period (ms, onset to onset) and how far the PFN's
    arrivals (each neuron firing once there and in every steady cycle, 6-9) lie from their steady times, measured
    from that cycle's onset (median, 10th and 90th percentile, ms)."""
    from cpgjax.learn.readout import cycle_map

    cycles = list(range(1, min(10, up.n_cycles)))
    ref = cycle_map(up, [c for c in cycles if c >= 6] or cycles[-1:])
    out = []
    for c in cycles:
        m = cycle_map(up, [c])
        ok = m.reliable & ref.reliable
        d = m.time_ms[ok] - ref.time_ms[ok]
        out.append({"cycle": c, "period_ms": round(float((up.onsets[c + 1] - up.onsets[c]) * up.resolution), 3),
                    "pfn_move_median_ms": float(np.median(d)), "pfn_move_p10_ms": float(np.percentile(d, 10)),
                    "pfn_move_p90_ms": float(np.percentile(d, 90)), "n_pfn": int(ok.sum())})
    return out


def judge_cycles(cfg, targets, W, tol_ms: float) -> dict:
    """The weights in one continuous full-network run at 250 Hz, cycles 1-9: the share of targets learned (every
    neuron's count right, mean shift within ``tol_ms``, in each cycle) over cycles 1-3, 1-9 and 6-9 (the trainer's
    judged ones), each cycle's own share and mean shift, and the aggregate over cycles 6-9 and 1-5."""
    from cpgjax.learn import metrics as M
    from cpgjax.learn.evaluate import evaluate

    cycles = list(range(1, 10))
    ev = evaluate(cfg, targets, W, cycles=cycles)

    def learned(sel):
        return float(np.mean([all(row[j].learned(tol_ms) for j, c in enumerate(cycles) if c in sel) for row in ev.errors]))

    steady = M.aggregate([row[j] for row in ev.errors for j, c in enumerate(cycles) if c >= 6])
    per_cycle = [{"cycle": c, "share_learned": learned({c}),
                  "mean_shift_ms": M.aggregate([row[j] for row in ev.errors])["mean_shift_ms"]}
                 for j, c in enumerate(cycles)]
    return {"n_targets": targets.n_targets, "share_learned": learned(set(range(6, 10))),
            "mean_shift_ms": steady["mean_shift_ms"], "share_neurons_right": steady["share_neurons_right"],
            "share_spikes_within_1ms": steady["share_spikes_within_1ms"],
            "share_learned_cycles_1_3": learned({1, 2, 3}), "share_learned_cycles_1_9": learned(set(cycles)),
            "startup_cycles_1_5": M.aggregate([row[j] for row in ev.errors for j, c in enumerate(cycles) if c <= 5]),
            "per_cycle": per_cycle}


if __name__ == "__main__":
    main()
