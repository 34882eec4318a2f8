"""Speed modulation of trained CPGs (the paper's Fig. 4): weights trained at 250 Hz, the full network run at
150..600 Hz. Reports the period per rate and how much of each learned pattern survives after time
normalisation (spike times of a cycle scaled by period_250 / period_rate), and beside it with each phase's time
normalised on its own (a spike in phase k mapped linearly from that cycle's phase k onto the 250 Hz run's
median phase k): ``share_survives_per_phase``.

A pattern *survives* at a rate when, in every judged cycle, at least 95% of its neurons fire as often as at
250 Hz and the mean normalised shift against the 250 Hz output is within 3 ms (against the 250 Hz output, so
that learning errors do not count twice; the same figure against the desired pattern is reported too).

    python benchmarks/speed_modulation.py [--dir TRAINING_DIR] [--n-targets 16] [--train-rates 250,500] [--preset drawn]
                                          [--cpg "{...}"] [--train "{...}"] [--out speed_modulation.json] [--tiny]

``--cpg``: CPGConfig fields (a Python dict literal) changed from the recommended network, e.g. the tonic input
reaching the PFN (``w_tonic_pfn``).

Without ``--dir`` it trains ``--n-targets`` random targets first. Writes benchmarks/results/speed_modulation.json.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from common import dict_arg, report  # noqa: E402
from cpgjax.cpg import analysis  # noqa: E402
from cpgjax.learn import metrics as M  # noqa: E402
from cpgjax.learn import targets as T  # noqa: E402
from cpgjax.learn.checkpoint import load_weights  # noqa: E402
from cpgjax.cli.train import train_run  # noqa: E402
from cpgjax.learn.presets import PRESETS, recommended  # noqa: E402
from cpgjax.sim.engine import stamps_of  # noqa: E402
from cpgjax.learn.evaluate import run_full  # noqa: E402
from cpgjax.sim.inputs import RateSchedule  # noqa: E402
from cpgjax.learn.train import prepare  # noqa: E402


def cycles_of(cfg, W, n_motor, rate, n_cycles):
    """Per target, per judged cycle, per neuron: spike times from the cycle onset; the periods; and per judged
    cycle the phase boundaries from its onset ``(K + 1,)``: each phase's start, then the next cycle's onset."""
    t_sim = cfg.run_ms(n_cycles + 7.5, rate, margin=1.25)
    res, cpg, off = run_full(cfg, W, n_motor, t_sim, tonic=RateSchedule.constant(rate))
    on = analysis.cycle_onsets(res, cpg)
    iv = analysis.phase_intervals(res, cpg)
    a, _ = cpg.net.populations["motor"]
    s, t = res.of("motor")
    st, on_st = stamps_of(t, cfg.resolution), stamps_of(on, cfg.resolution)
    out = []
    judged = list(range(6, min(6 + n_cycles, on.size - 1)))  # after the start-up transient
    for j in range(len(n_motor)):
        m = (s >= a + off[j]) & (s < a + off[j + 1])
        nn, ss = s[m] - a - off[j], st[m]
        per_cycle = []
        for c in judged:
            k = (ss >= on_st[c]) & (ss < on_st[c + 1])
            rel = (ss[k] - on_st[c]) * cfg.resolution
            per_cycle.append([rel[nn[k] == i] for i in range(int(n_motor[j]))])
        out.append(per_cycle)
    bounds = []
    for c in judged:
        starts = [float(ivk[(ivk[:, 0] >= on[c] - 1e-9) & (ivk[:, 0] < on[c + 1])][0, 0]) - on[c]
                  if ((ivk[:, 0] >= on[c] - 1e-9) & (ivk[:, 0] < on[c + 1])).any() else np.nan for ivk in iv]
        bounds.append(np.array(starts + [on[c + 1] - on[c]]))
    return out, (np.diff(on)[judged[0]: judged[-1] + 1] if len(judged) else np.zeros(0)), bounds


def per_phase_warp(bounds, ref_bounds):
    """The map of each cycle's times onto the reference cycle, phase by phase: ``warp(c, t)`` maps times ``t``
    (ms from cycle c's onset) linearly from ``bounds[c]`` onto ``ref_bounds`` (both ``(K + 1,)``)."""
    def warp(c, t):
        b = bounds[c]
        if not np.all(np.isfinite(b)) or not np.all(np.diff(b) > 0):
            return np.asarray(t) * (ref_bounds[-1] / b[-1])  # a phase missing: the whole-cycle map
        return np.interp(t, b, ref_bounds, left=None, right=None)
    return warp


def fidelity(ref_cycles, cycles, warp):
    """(share of neurons with the reference count, mean |shift| after ``warp``) per judged cycle, worst cycle.
    ``warp``: a number (every time scaled by it) or ``warp(c, times)``."""
    if not callable(warp):
        scale = warp
        warp = lambda c, t: np.asarray(t) * scale  # noqa: E731
    worst_right, worst_shift = 1.0, 0.0
    for c, cyc in enumerate(cycles):
        ref = ref_cycles[min(c, len(ref_cycles) - 1)] if isinstance(ref_cycles[0], list) else ref_cycles
        e = M.pool_errors(ref, [warp(c, np.asarray(x)) for x in cyc])
        worst_right = min(worst_right, e.right / e.n_neurons)
        worst_shift = max(worst_shift, e.mean_shift_ms)
    return worst_right, worst_shift


def training_summary(info: dict, blocks: int = 10) -> dict:
    """How the training went, from a training folder's ``train.json``: epochs run, each target's stopping epoch
    (-1: never), the training time, and the share of motor neurons right in training over each tenth of the
    epochs (mean per block: a plateau shows as equal blocks), and the PFN jitter trained over, if any."""
    right = np.asarray(info["history"]["share_neurons_right"], float)
    parts = np.array_split(right, min(blocks, right.size)) if right.size else []
    return {"epochs_run": int(info["epochs_run"]), "stopped_epoch": [int(x) for x in info["stopped_epoch"]],
            "train_s": float(info["train_s"]),
            "share_neurons_right_by_tenth": [round(float(x.mean()), 4) for x in parts],
            # trained over jittered copies of the PFN raster (speed_jitter.py): their spread and number
            "upstream_jitter": info.get("upstream_jitter")}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default=None, help="a training folder (cpgjax train --out DIR)")
    ap.add_argument("--n-targets", type=int, default=16)
    ap.add_argument("--rates", default="150,200,250,300,400,500,600")
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--train-rates", default="250", help="tonic rates trained on (comma list; the paper trained on "
                    "several in rare cases: TrainConfig.tonic_hz, the pattern scaled to each rate's period)")
    ap.add_argument("--cpg", default="{}", help="CPGConfig fields changed from the preset's network (a dict literal)")
    ap.add_argument("--preset", default="recommended", choices=sorted(PRESETS),
                    help="the network and training settings (cpgjax.learn.presets): recommended (a constructed start "
                         "the rule tunes) or drawn (ReSuMe from drawn weights)")
    ap.add_argument("--train", default="{}", help="TrainConfig fields changed from the preset's settings (a dict "
                    "literal), e.g. \"{'construct_residual': 0.5}\"")
    ap.add_argument("--out", default="speed_modulation.json", help="results file name under results/")
    ap.add_argument("--tiny", action="store_true")
    a = ap.parse_args()
    rates = [float(x) for x in a.rates.split(",")]
    cpg_kw = dict_arg(ap, "--cpg", a.cpg)
    if a.dir is None:
        cfg, tc = PRESETS[a.preset]()
        try:
            cfg = cfg.replace(**cpg_kw)
        except (TypeError, ValueError) as e:
            ap.error(f"--cpg: {e}")
        try:
            tc = tc.replace(**dict_arg(ap, "--train", a.train))
        except (TypeError, ValueError) as e:
            ap.error(f"--train: {e}")
        tc = tc.replace(tonic_hz=tuple(float(x) for x in a.train_rates.split(",")))
        n, pools = a.n_targets, (5, 250)
        if a.tiny:
            from cpgjax import CPGConfig

            cfg = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=200, pfn_indegree=100, w_drive=(200.0, 1100.0),
                            **cpg_kw)
            tc = tc.replace(epochs=3, train_cycles=2, construct_hz=(500.0,))
            n, pools, rates, a.cycles = 2, (3, 6), [250.0, 500.0], 1
        a.dir = tempfile.mkdtemp(prefix="speedmod-")
        p = prepare(cfg, tc.replace(start="drawn"), None, n_random=n, pool_sizes=pools, target_seed=7)  # the targets
        train_run(cfg, tc, p.targets, a.dir, progress=not a.tiny)
    elif cpg_kw or a.preset != "recommended" or a.train != "{}":
        ap.error("--cpg, --train and --preset apply to the network trained here; with --dir the network is the "
                 "checkpoint's")
    cfg, W, n_motor = load_weights(a.dir)
    tg = T.load(os.path.join(a.dir, "targets.npz"))
    runs, periods, bounds = {}, {}, {}
    for r in rates:
        runs[r], periods[r], bounds[r] = cycles_of(cfg, W, n_motor, r, a.cycles)
        print(f"{r:g} Hz: period {np.median(periods[r]) if periods[r].size else float('nan'):.1f} ms", flush=True)
    base = 250.0 if 250.0 in rates else rates[0]
    P0 = float(np.median(periods[base]))
    ref_bounds = np.nanmedian(np.array(bounds[base]), axis=0)
    table = {}
    for r in rates:
        if not periods[r].size:
            table[f"{r:g}"] = {"period_ms": None, "share_survives": 0.0}
            continue
        scale = P0 / float(np.median(periods[r]))
        warp = per_phase_warp(bounds[r], ref_bounds)
        surv, surv_des, rights, surv_ph = [], [], [], []
        for b in range(tg.n_targets):
            right, shift = fidelity(runs[base][b], runs[r][b], scale)
            surv.append(right >= 0.95 and shift <= 3.0)
            right_p, shift_p = fidelity(runs[base][b], runs[r][b], warp)
            surv_ph.append(right_p >= 0.95 and shift_p <= 3.0)
            right_d, shift_d = fidelity(tg.of(b), runs[r][b], scale)
            surv_des.append(right_d >= 0.95 and shift_d <= 3.0)
            rights.append(right)
        table[f"{r:g}"] = {"period_ms": float(np.median(periods[r])), "share_survives": float(np.mean(surv)),
                           "share_survives_per_phase": float(np.mean(surv_ph)),
                           "phase_ms": [float(x) for x in np.diff(np.nanmedian(np.array(bounds[r]), axis=0))],
                           "share_survives_vs_desired": float(np.mean(surv_des)),
                           "neurons_same_count_worst_cycle": float(np.mean(rights))}
    from cpgjax.learn.checkpoint import config_to_dict

    rec_cfg, rec_tc = recommended()
    ref_d, got_d, ref_t = config_to_dict(rec_cfg), config_to_dict(cfg), config_to_dict(rec_tc)
    changes = {k: v for k, v in got_d.items() if ref_d.get(k) != v}  # the trained network against the recommended one
    train_rates, training = a.train_rates, None
    info = os.path.join(a.dir, "train.json")
    if os.path.exists(info):
        import json

        with open(info) as f:
            info = json.load(f)
        tcd = info["train_config"]
        training = training_summary(info)
        train_rates = ",".join(f"{r:g}" for r in tcd.get("tonic_hz", tcd.get("tonic_rates", ())))  # either name
        changes.update({f"train.{k}": v for k, v in tcd.items()
                        if k in ("margin_mv", "weight_noise", "epochs", "start", "construct_residual", "construct_hz")
                        and v != ref_t.get(k)})
    construction = info.get("construction") if isinstance(info, dict) else None  # a constructed start, tuned
    made = os.path.join(a.dir, "construct.json")
    if os.path.exists(made):  # weights constructed, not trained (speed_construct.py)
        import json

        with open(made) as f:
            construction = json.load(f)
    acc = [[M.pool_errors(tg.of(b), cyc) for cyc in runs[base][b]] for b in range(tg.n_targets)]
    agg = M.aggregate([e for row in acc for e in row])
    accuracy = {"rate_hz": base, "share_learned": float(np.mean([all(e.learned(3.0) for e in row) for row in acc])),
                "mean_shift_ms": agg["mean_shift_ms"], "share_neurons_right": agg["share_neurons_right"]}
    out = {"cpg_changes": changes, "accuracy_at_base_rate": accuracy, "n_targets": tg.n_targets, "train_rates": train_rates,
           "training": training, "construction": construction, "rates": table,
           "period_ms": {k: v["period_ms"] for k, v in table.items()},
           **{f"share_pattern_survives_{k}hz": table[k]["share_survives"] for k in table if k != f"{base:g}"},
           **{f"share_pattern_survives_{k}hz_per_phase": table[k].get("share_survives_per_phase") for k in table
              if k != f"{base:g}"}}
    report(out, os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", os.path.basename(a.out)),
           write=not a.tiny)


if __name__ == "__main__":
    main()
