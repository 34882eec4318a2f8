"""The paper's experiment end to end, this commit against an older one on the same machine, round by round.

    python benchmarks/end_to_end.py                       # results/end_to_end.json: eb37679 against HEAD, 1 round
    python benchmarks/end_to_end.py --old REV --rounds 2  # another commit, more rounds (each ~1 h for eb37679)
    python benchmarks/end_to_end.py --tiny                # HEAD against HEAD at the tests' size, no file

Each commit's own ``benchmarks/random_targets.py`` runs with its own defaults (256 targets, that commit's
recommended settings: the job a user of that commit runs) from a clean worktree of the commit (``git worktree``,
removed after), in a fresh process, one after the other: old, new, old, new, ... (``--new-first``: new, old, ...).
The figures are the whole process's wall time (start-up, compilation, the upstream runs, training and judging)
and the split each run wrote into its results file. ``--new-out`` keeps the last new run's results file (e.g. as
``random_targets.json``: it records this commit).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

from common import report

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OLD = "eb37679"  # the trainer before the one-kernel motor loop and the blocked pair sums


def _git(*args) -> str:
    r = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"git {' '.join(args)}: {r.stderr.strip()}")
    return r.stdout.strip()


def run_at(rev: str, args: list, out_name: str | None) -> dict:
    """Run ``random_targets.py args`` from a clean worktree of ``rev``; its wall time and results file."""
    tmp = tempfile.mkdtemp(prefix="cpgjax_e2e_")
    tree = os.path.join(tmp, "tree")
    _git("worktree", "add", "-q", "--detach", tree, rev)
    try:
        cmd = [sys.executable, os.path.join(tree, "benchmarks", "random_targets.py"), *args]
        if out_name:
            cmd += ["--out", out_name]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode:
            raise SystemExit(f"random_targets.py at {rev} failed ({r.returncode}):\n{r.stderr[-3000:]}")
        res = {}
        if out_name:
            with open(os.path.join(tree, "benchmarks", "results", out_name)) as f:
                res = json.load(f)
        return {"process_wall_s": wall, "results": res}
    finally:
        _git("worktree", "remove", "--force", tree)
        shutil.rmtree(tmp, ignore_errors=True)


KEEP = ("n_targets", "share_learned", "mean_shift_ms", "share_spikes_within_1ms", "wall_s", "upstream_s", "train_s",
        "eval_s", "epochs_run")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", default=OLD, help="the older commit")
    ap.add_argument("--new", default="HEAD", help="the newer commit")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--new-first", action="store_true", help="each round runs the new commit first (a failing new run "
                    "then shows before the old one has run)")
    ap.add_argument("--tiny", action="store_true", help="random_targets.py --tiny at both, no file (the tests)")
    ap.add_argument("--new-out", default=None, help="keep the last new run's results file under results/ by this name")
    ap.add_argument("--out", default="end_to_end.json")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        raise SystemExit(f"--rounds {a.rounds}: expected 1 or more")
    revs = {"old": _git("rev-parse", "--short", a.old), "new": _git("rev-parse", "--short", a.new)}
    args = ["--tiny"] if a.tiny else []
    rounds = []
    for k in range(a.rounds):
        row = {}
        for side in (("new", "old") if a.new_first else ("old", "new")):
            r = run_at(revs[side], args, None if a.tiny else f"e2e_{side}.json")
            row[side] = {"process_wall_s": r["process_wall_s"], **{x: r["results"][x] for x in KEEP if x in r["results"]}}
            if side == "new" and a.new_out and r["results"]:
                with open(os.path.join(HERE, "results", a.new_out), "w") as f:
                    json.dump(r["results"], f, indent=2)
            print(f"round {k + 1}, {side} ({revs[side]}): {r['process_wall_s']:.0f} s", flush=True)
        row["speedup"] = speedup([row])["speedup_median"]
        rounds.append(row)
    out = {"old_commit": revs["old"], "new_commit": revs["new"], "rounds": rounds, **speedup(rounds)}
    return report(out, os.path.join(HERE, "results", a.out), write=not a.tiny)


def speedup(rounds: list) -> dict:
    """The old run's process wall time over the new one's, per round: median and range (the range led by the
    conservative end, the smallest)."""
    import numpy as np

    sp = [r["old"]["process_wall_s"] / r["new"]["process_wall_s"] for r in rounds]
    return {"speedup_median": float(np.median(sp)), "speedup_range": [float(min(sp)), float(max(sp))]}


if __name__ == "__main__":
    main()
