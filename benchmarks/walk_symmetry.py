"""How often a constructed walking CPG walks straight at every speed, over several networks: the heading of one
20 s walk is close to chaotic, so one network's sweep says little about a design.

    python benchmarks/walk_symmetry.py --jobs 2   # results/walk_symmetry.json (3-15 min per network and variant)
    python benchmarks/walk_symmetry.py --tiny     # one small network, one variant, 2 s walks, no file

Each variant is a ``walk_cpg.py --readout constructed`` design (flags below); for each network seed it is built
(the network, its calibration at 200-600 Hz, the readout) and walked from a standing start at every tonic rate of
``gait.py``'s sweep (200-600 Hz in 50 Hz steps) and through the 250 -> 500 Hz ramp, the floors of
``gait.speed_floors`` judged per network. The table: per variant, the share of walks (rates and the ramp, all
networks) that stay within 15 deg, the median and largest |drift|, the networks that meet every floor.
"""
from __future__ import annotations

import os
import sys
import tempfile

import numpy as np

from common import report, walk_args

HERE = os.path.dirname(os.path.abspath(__file__))

#: name -> walk_cpg.py flags (all with --readout constructed: the tonic input reaching the PFN, 500 per phase)
VARIANTS = {
    "cycle": [],  # gait_speed_constructed.json's design: cycle-normalised, 20 ms windows
    "mirrored": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase"],
    "mirrored_jitter_0.05": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase",
                             "--tonic-jitter", "0.05"],
    # the same on a larger PFN: more candidates for each desired spike, chosen for their timing across rates
    "mirrored_pfn1500": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase",
                         "--pfn-size", "1500"],
    "mirrored_pfn2500": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase",
                         "--pfn-size", "2500"],
    # the same, each desired spike aimed at its coding window only: the PFN neuron whose motor spike stays
    # deepest inside it at every calibration rate
    "mirrored_pfn2500_window": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase",
                                "--pfn-size", "2500", "--aim", "window"],
    "mirrored_window": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase", "--aim", "window"],
    # the same with the leaky error diffusion (cpgjax.cpg.coding: 3/4 of each window's rounding error carried)
    "mirrored_window_leaky": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase", "--aim", "window",
                              "--quantizer", "leaky"],
    "mirrored_pfn1000_window": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase",
                                "--pfn-size", "1000", "--aim", "window"],
    "mirrored_pfn1500_window": ["--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase",
                                "--pfn-size", "1500", "--aim", "window"],
}


#: the variants run by default: the baseline and the mirrored designs on the default and larger PFNs
DEFAULT_VARIANTS = ("cycle", "mirrored", "mirrored_pfn1500", "mirrored_pfn2500")


def _run_job(job):
    name, seed, T, tiny = job
    if HERE not in sys.path:  # a spawned worker
        sys.path.insert(0, HERE)
    return name, seed, run_one(VARIANTS[name], seed, T, tiny)


def _args(ap):
    ap.add_argument("--seeds", default="0,1,2", help="network seeds (CPGConfig.seed), comma separated")
    ap.add_argument("--variants", default=",".join(DEFAULT_VARIANTS), help=f"of {', '.join(VARIANTS)}")
    ap.add_argument("--jobs", type=int, default=1, help="networks built and walked at once, one process each "
                    "(each run is one-threaded: up to the cores)")


def run_one(flags, seed: int, T: float, tiny: bool) -> dict:
    import gait
    import walk_cpg

    from cpgjax.tasks import walking

    out = tempfile.mkdtemp(prefix="walk-sym-")
    res = walk_cpg.main(["--readout", "constructed", *flags, "--seed", str(seed), "--out", out,
                         "--results", os.path.join(out, "walk_cpg.json")] + (["--tiny"] if tiny else []))
    w = walking.load_walk_cpg(out)
    rates = gait.SWEEP_HZ[::4] if tiny else gait.SWEEP_HZ
    row = {"cpg_rate_sweep": gait.cpg_rate_sweep(w, T, rates, 0.0), "cpg_ramp": gait.cpg_ramp(w, T, 0.0)}
    row["speed_floors"] = gait.speed_floors(row)
    row["construction"] = {k: res["construction"][k] for k in ("candidates", "aim_error", "residual_of_chosen")}
    return row


def summary(runs: list) -> dict:
    drifts = np.array([r["heading_drift_deg"] for run in runs for r in run["cpg_rate_sweep"]]
                      + [run["cpg_ramp"]["heading_drift_deg"] for run in runs])
    fl = [run["speed_floors"] for run in runs]
    return {"walks": int(drifts.size), "share_within_15deg": float(np.mean(np.abs(drifts) < 15)),
            "median_abs_drift_deg": float(np.median(np.abs(drifts))), "max_abs_drift_deg": float(np.abs(drifts).max()),
            "networks": len(runs), "networks_meeting_every_floor": int(sum(all(v for k, v in f.items()
                                                                             if k != "rates_failing_drift") for f in fl)),
            "networks_straight_everywhere": int(sum(f["heading_drift_below_15deg"] for f in fl)),
            "networks_rising": int(sum(f["forward_rises_with_rate"] for f in fl)),
            "falls": int(sum(not f["no_fall"] for f in fl)),
            "rates_failing_drift": [f["rates_failing_drift"] for f in fl]}


def main(argv=None):
    a, T = walk_args(argv, "walk_symmetry", extra=_args)
    sys.path.insert(0, HERE)
    names = [v.strip() for v in a.variants.split(",") if v.strip()]
    bad = [v for v in names if v not in VARIANTS]
    if bad:
        raise SystemExit(f"--variants {bad}: expected some of {', '.join(VARIANTS)}")
    try:
        seeds = [int(x) for x in a.seeds.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"--seeds {a.seeds!r}: expected integers, comma separated") from None
    if a.jobs < 1:
        raise SystemExit(f"--jobs {a.jobs}: expected at least 1")
    if a.tiny:
        names, seeds = names[1:2], seeds[:1]
    jobs = [(name, s, T, a.tiny) for name in names for s in seeds]
    if a.jobs == 1:
        done = [_run_job(j) for j in jobs]
    else:  # spawned, not forked: JAX's threads do not survive a fork
        import concurrent.futures as cf
        import multiprocessing as mp

        with cf.ProcessPoolExecutor(a.jobs, mp_context=mp.get_context("spawn")) as ex:
            done = list(ex.map(_run_job, sorted(jobs, key=lambda j: -_cost(j[0]))))  # the longest first
    got = {(name, s): row for name, s, row in done}
    out = {"variants": {}, "seeds": seeds, "warmup_ms": 0.0}
    for name in names:
        runs = {str(s): got[name, s] for s in seeds}
        out["variants"][name] = {"flags": VARIANTS[name], "summary": summary(list(runs.values())), "runs": runs}
        print(name, out["variants"][name]["summary"], flush=True)
    return report(out, a.out, write=not a.tiny)


def _cost(name: str) -> int:
    """PFN neurons per phase of a variant (its run's cost grows with it)."""
    f = VARIANTS[name]
    return int(f[f.index("--pfn-size") + 1]) if "--pfn-size" in f else 500


if __name__ == "__main__":
    main()
