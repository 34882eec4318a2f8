"""The paper's experiment: random targets (pools of 5..250 motor neurons, 1-3 desired spikes per neuron and
cycle, uniform over the cycle) trained at once, then judged in the full network.

    python benchmarks/random_targets.py [--n-targets 256] [--epochs 300] [--density] [--tiny]
    python benchmarks/random_targets.py --density-only --density-targets 16   # the sweep alone, added to the file

Writes benchmarks/results/random_targets.json (not with --tiny, the size the test suite runs).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from common import dict_arg, epoch_memory, report  # noqa: E402
from cpgjax.learn.presets import PRESETS  # noqa: E402
from cpgjax.learn.evaluate import evaluate  # noqa: E402
from cpgjax.learn.train import fit, prepare  # noqa: E402
from cpgjax.learn.upstream import coverage  # noqa: E402


def same_settings(saved: dict, now: dict, default: dict) -> bool:
    """The saved settings are the current ones; a field added since (absent from ``saved``) must hold its
    default, which the saved run then used too."""
    for k, v in now.items():
        if k not in saved:
            if v != default.get(k):
                return False
        elif isinstance(v, dict) and isinstance(saved[k], dict):
            if not same_settings(saved[k], v, default.get(k, {})):
                return False
        elif saved[k] != v:
            return False
    return not (set(saved) - set(now))


def saved_results(path, cfg, tc) -> dict:
    """The results file, which must hold a run with the current settings (for the --*-only modes)."""
    import json

    from cpgjax import CPGConfig
    from cpgjax.learn.checkpoint import config_to_dict
    from cpgjax.learn.train import TrainConfig

    with open(path) as f:
        out = json.load(f)
    if not (same_settings(out.get("cpg_config", {}), config_to_dict(cfg), config_to_dict(CPGConfig())) and
            same_settings(out.get("train_config", {}), config_to_dict(tc), config_to_dict(TrainConfig()))):
        raise SystemExit(f"{path} was made with other settings; run the main experiment first")
    return out


def aim_stats(p, cfg, tc) -> dict:
    """How many desired times the rule aims elsewhere (TrainConfig.aim_gap_ms, end_guard_ms), in the first
    training cycle, in float64 (a move is one of at least 0.05 ms: float32 rounding is not a move)."""
    if tc.aim_gap_ms is None and tc.end_guard_ms is None:
        return {}
    import jax

    from cpgjax.learn.step import aim_times

    ci = p.inputs
    with jax.enable_x64(True):
        g = np.asarray(aim_times(p.targets.time_ms, ci.ev_time[0, 0], ci.ev_rows[0, 0] < p.pfn_sign.shape[1],
                                 ci.n_steps[0, 0] * cfg.resolution, tc.aim_gap_ms, tc.aim_lag_ms, tc.end_guard_ms))
    d = g - p.targets.time_ms
    moved = np.abs(d) >= 0.05
    return {"share_desired_aimed_elsewhere": float(np.mean(moved)),
            "share_desired_aimed_later_gap": float(np.mean(d >= 0.05)),
            "share_desired_aimed_earlier_end": float(np.mean(d <= -0.05)),
            "aim_move_ms_mean": float(np.abs(d[moved]).mean()) if moved.any() else 0.0,
            "aim_move_ms_max": float(np.abs(d).max())}


def run(cfg, tc, *, n_targets, pools, spikes, seed, cycles, progress=True):
    t0 = time.perf_counter()
    p = prepare(cfg, tc, None, n_random=n_targets, pool_sizes=pools, spikes_per_neuron=spikes, target_seed=seed)
    t1 = time.perf_counter()
    res = fit(p, progress=progress)
    t2 = time.perf_counter()
    tr = res.trainer
    ev = evaluate(cfg, p.targets, tr.weights(), cycles=cycles, x64=tc.x64)
    t3 = time.perf_counter()
    stopped = tr.stopped_epochs()
    steady = [c for c in range(len(cycles)) if cycles[c] >= 6]
    from cpgjax.learn import metrics as M

    s = M.aggregate([row[j] for row in ev.errors for j in steady])  # the judged (steady) cycles
    early = M.aggregate([row[j] for row in ev.errors for j in range(len(cycles)) if cycles[j] < 6])
    cov = coverage(p.upstreams[0][0], tc.skip_cycles + tc.train_cycles - 1)
    learned_b = [all(row[j].learned(tc.tol_ms) for j in steady) for row in ev.errors]
    failed = []  # what the targets not learned were: pool, wrong-count neuron-cycles, mean shift over the judged cycles
    for b, row in enumerate(ev.errors):
        if not learned_b[b]:
            sh = np.concatenate([row[j].shifts for j in steady])
            failed.append({"target": b, "n_motor": int(p.targets.n_motor[b]),
                           "wrong_neuron_cycles": int(sum(row[j].n_neurons - row[j].right for j in steady)),
                           "mean_shift_ms": float(sh.mean()) if sh.size else None})
    out = {
        "n_targets": p.targets.n_targets, "mean_shift_ms": s["mean_shift_ms"], "median_shift_ms": s["median_shift_ms"],
        "share_learned": float(np.mean(learned_b)), "not_learned": failed, **aim_stats(p, cfg, tc),
        "share_learned_cycles_1_9": float(np.mean(ev.learned)),
        "share_learned_cycles_1_3": float(np.mean([all(row[j].learned(tc.tol_ms) for j in range(len(cycles))
                                                       if 1 <= cycles[j] <= 3) for row in ev.errors])),
        "startup_cycles_1_5": early,
        "share_neurons_right": s["share_neurons_right"], "share_spikes_within_1ms": s["share_spikes_within_1ms"],
        "missed_rate": s["missed_rate"], "extra_rate": s["extra_rate"],
        "epochs_median": float(np.median(np.where(stopped >= 0, stopped + 1, tr.state.epoch))),
        "share_stopped_in_training": float(np.mean(stopped >= 0)), "epochs_run": tr.state.epoch,
        "wall_s": t3 - t0, "upstream_s": t1 - t0, "train_s": t2 - t1, "eval_s": t3 - t2,
        "pfn_coverage_1ms": 1 - cov["no_arrival_1ms"], "pfn_coverage_3ms": 1 - cov["no_arrival_3ms"],
        "pfn_coverage_5ms": 1 - cov["no_arrival_5ms"], "judged_cycles": [int(cycles[j]) for j in steady], "evaluated_cycles": list(map(int, cycles)),
        "pool_sizes": [int(x) for x in pools], "spikes_per_neuron": [int(x) for x in spikes],
    }
    out["construction"] = p.construction  # a constructed start: how near its chosen synapses could aim (None: drawn)
    out["memory"] = epoch_memory(tr)  # after the judging (it trains one more epoch)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-targets", type=int, default=256)
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--density", action="store_true", help="also the density sweep (1-3, 5, 10 spikes per neuron)")
    ap.add_argument("--density-targets", type=int, default=32)
    ap.add_argument("--density-only", action="store_true",
                    help="only the density sweep, written into the existing results file's 'density' entry")
    ap.add_argument("--aim-stats-only", action="store_true",
                    help="only recompute the aim figures (share of desired times aimed elsewhere) into the results file")
    ap.add_argument("--tiny", action="store_true", help="a tiny run that only keeps the script working (tests)")
    ap.add_argument("--preset", default="recommended", choices=sorted(PRESETS),
                    help="the network and training settings (cpgjax.learn.presets): recommended (a constructed start "
                         "the rule tunes) or drawn (ReSuMe from drawn weights)")
    ap.add_argument("--cpg", default="{}", help="CPGConfig fields changed from the preset's network (a dict literal)")
    ap.add_argument("--train", default="{}", help="TrainConfig fields changed from the preset's settings, e.g. "
                    "\"{'skip_cycles': 1, 'train_cycles': 8}\" (training over the start-up cycles); 'rule' takes a "
                    "dict of the rule's own fields, e.g. \"{'rule': {'tau_d': 4.0, 'tau_l': 4.0}}\"")
    ap.add_argument("--out", default="random_targets.json", help="results file name under results/")
    a = ap.parse_args()
    cfg, tc = PRESETS[a.preset]()
    cpg_kw, train_kw = dict_arg(ap, "--cpg", a.cpg), dict_arg(ap, "--train", a.train)
    try:
        if isinstance(train_kw.get("rule"), dict):  # the rule's own fields, e.g. {'rule': {'tau_d': 4.0, 'tau_l': 4.0}}
            train_kw["rule"] = tc.rule.replace(**train_kw["rule"])
        cfg, tc = cfg.replace(**cpg_kw), tc.replace(**train_kw)
    except (TypeError, ValueError) as e:
        ap.error(f"--cpg {a.cpg!r} / --train {a.train!r}: {e}")
    if a.epochs:
        tc = tc.replace(epochs=a.epochs)
    cycles = list(range(1, 10))
    pools = (5, 250)
    if a.tiny:
        from cpgjax import CPGConfig

        cfg = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=200, pfn_indegree=100, w_drive=(200.0, 1100.0),
                        **cpg_kw)
        tc = tc.replace(epochs=3, train_cycles=2, construct_hz=(500.0,))
        a.n_targets, pools, cycles = 3, (3, 8), [1, 6]
    from cpgjax.learn.checkpoint import config_to_dict

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", os.path.basename(a.out))
    if a.aim_stats_only:
        out = saved_results(path, cfg, tc)
        p = prepare(cfg, tc, None, n_random=out["n_targets"], pool_sizes=pools, spikes_per_neuron=(1, 3),
                    target_seed=a.seed)
        out.update(aim_stats(p, cfg, tc))
        report(out, path, write=True)
        return
    if a.density_only:
        out = saved_results(path, cfg, tc)
        a.density = True
    else:
        out = run(cfg, tc, n_targets=a.n_targets, pools=pools, spikes=(1, 3), seed=a.seed, cycles=cycles,
                  progress=not a.tiny)
        out["cpg_config"] = config_to_dict(cfg)
        out["train_config"] = config_to_dict(tc)
    if a.density:
        out["density"] = {}
        for spikes in ((1, 3), (5, 5), (10, 10)):
            d = run(cfg, tc.replace(max_spikes=max(8, 2 * spikes[1])), n_targets=a.density_targets, pools=pools,
                    spikes=spikes, seed=a.seed + 1, cycles=cycles)
            out["density"][f"{spikes[0]}-{spikes[1]}"] = d
    report(out, path, write=not a.tiny)


if __name__ == "__main__":
    main()
