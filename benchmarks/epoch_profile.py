"""Where a training epoch spends its time, and how far it is from the bare simulation of the same neurons.

For each settings (``plain``: the paper's plain rule on the default network; ``drawn``: ReSuMe's best settings from
drawn weights, ``presets.drawn``, on their network; ``recommended``: ``presets.recommended``, every target starting
at its constructed readout, on its network) and batch
size B, targets on pools of 100 as in ``vs_nest.py``: rounds interleave two epochs of the batch trainer with one
bare scan (a ``lax.scan`` stepping the same B x 100 LIF neurons through one cycle with no input, NEST's two-channel
update; ``vs_nest.bare_scan``), and report seconds per target-epoch, the ratio per round (median and range) and the
memory per target (the epoch program's arguments and temporaries over the batch, from XLA's memory analysis).
Then one profiled run (``jax.profiler``, two epochs) gives the time of each kind of XLA operation, summed over the
devices, per target-epoch: the motor loop (a loop compiled as one kernel), matrix products, scatters, gathers, sorts,
and elementwise work and copies; and the five largest operations.

The script runs on older commits of this project too (it uses the trainer's public ``Trainer.step``), so the
profile before a change is made with the same script (``benchmarks/README.md``, "The epoch's profile").

    python benchmarks/epoch_profile.py                       # results/epoch_profile.json, ~10 min
    python benchmarks/epoch_profile.py --batches 256 --settings plain --out NAME.json
    python benchmarks/epoch_profile.py --tiny                # a tiny network and batch, no file (the tests)
"""
from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import sys
import tempfile
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

import jax  # noqa: E402

from common import epoch_memory, report  # noqa: E402
from cpgjax import CPGConfig  # noqa: E402
from cpgjax.learn import targets as T  # noqa: E402
from cpgjax.learn.resume import ReSuMe  # noqa: E402
from cpgjax.learn.train import TrainConfig, Trainer, prepare  # noqa: E402
from vs_nest import bare_scan  # noqa: E402

KINDS = ("motor loop (one kernel)", "matrix products", "scatters", "gathers", "sorts", "elementwise and copies")


def kind_of(op: str) -> str:
    """The kind of an XLA:CPU operation from its name in the compiled program."""
    if op.startswith(("call", "while")):
        return KINDS[0]
    if "dot" in op or "ynn" in op:
        return KINDS[1]
    for k in ("scatter", "gather", "sort"):
        if k in op:
            return KINDS[("scatter", "gather", "sort").index(k) + 2]
    return KINDS[5]


def problem(settings: str, B: int, pool: int, tiny: bool):
    if settings == "plain":
        cfg = CPGConfig(n_joints=1, neurons_per_joint=pool)
        tc = TrainConfig(rule=ReSuMe(), epochs=10**6, train_cycles=3 if tiny else 8)
    elif settings in ("drawn", "recommended"):
        from cpgjax.learn.presets import PRESETS

        cfg, tc = PRESETS[settings]()
        cfg = cfg.replace(n_joints=1, neurons_per_joint=pool)
        tc = tc.replace(epochs=10**6)  # no target stops in the timed epochs
    else:
        raise SystemExit(f"--settings {settings!r}: expected plain, drawn or recommended")
    if tiny:
        cfg = cfg.replace(phase_durations=(300.0, 300.0), pfn_size=100, pfn_indegree=50)
        tc = tc.replace(skip_cycles=0, train_cycles=3)
    # the cycle and the upstream run (a constructed start is built once, for the batch's own targets)
    p0 = prepare(cfg, tc.replace(start="drawn") if getattr(tc, "start", "drawn") != "drawn" else tc, None,
                 n_random=1, pool_sizes=[pool], target_seed=0)
    tg = T.random_targets(B, p0.cycle_ms, seed=0, pool_sizes=[pool] * B)
    return prepare(cfg, tc, tg, upstreams=p0.upstreams)


def profile(tr: Trainer, B: int, epochs: int = 2) -> dict:
    """Device time per kind of operation (summed over the devices) per target-epoch, and the largest operations."""
    with tempfile.TemporaryDirectory() as d:
        jax.profiler.start_trace(d)
        for _ in range(epochs):
            tr.step()
        jax.profiler.stop_trace()
        files = glob.glob(os.path.join(d, "**", "*.trace.json.gz"), recursive=True)
        events = json.load(gzip.open(files[0]))["traceEvents"] if files else []
    per_op = collections.Counter()
    for e in events:
        a = e.get("args") or {}
        if e.get("ph") == "X" and a.get("hlo_module") == "jit_bucket_epoch" and "hlo_op" in a:
            per_op[a["hlo_op"]] += e.get("dur", 0) * 1e-6  # us -> s
    scale = 1.0 / (epochs * B)
    kinds = {k: 0.0 for k in KINDS}
    for op, s in per_op.items():
        kinds[kind_of(op)] += s * scale
    return {"device_s_per_target_epoch": kinds, "total_device_s_per_target_epoch": sum(kinds.values()),
            "largest": [[op, s * scale] for op, s in per_op.most_common(5)]}


def one_case(settings: str, B: int, rounds: int, pool: int, tiny: bool) -> dict:
    p = problem(settings, B, pool, tiny)
    tr = Trainer(p)
    tr.step()  # compiles
    bare = bare_scan(B, pool, int(p.inputs.n_steps.max()))
    rows = []
    for _ in range(rounds):
        t = time.perf_counter()
        tr.step()
        tr.step()
        e = (time.perf_counter() - t) / (2 * B)
        t = time.perf_counter()
        bare()
        b = (time.perf_counter() - t) / B
        rows.append({"epoch_s_per_target": e, "bare_s_per_target": b, "ratio": e / b})
    r = [x["ratio"] for x in rows]
    out = {"settings": settings, "B": B, "pool": pool, "n_pfn": int(p.pfn_sign.shape[1]),
           "simulations_per_epoch": 2 if p.train_config.margin_mv else 1, "rounds": rows,
           "epoch_s_per_target": float(np.median([x["epoch_s_per_target"] for x in rows])),
           "bare_s_per_target": float(np.median([x["bare_s_per_target"] for x in rows])),
           "over_bare": float(np.median(r)), "over_bare_range": [float(min(r)), float(max(r))]}
    out["memory"] = epoch_memory(tr)
    out["profile"] = profile(tr, B)
    print(f"{settings} B={B}: {out['over_bare']:.2f}x the bare scan [{min(r):.2f}, {max(r):.2f}]", flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--settings", default="plain,recommended", help="comma separated: plain, drawn, recommended")
    ap.add_argument("--batches", default="256,1024")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--pool", type=int, default=100)
    ap.add_argument("--tiny", action="store_true", help="a tiny network and batch, no file (the test suite)")
    ap.add_argument("--out", default="epoch_profile.json", help="file name in benchmarks/results")
    a = ap.parse_args(argv)
    settings = a.settings.split(",")
    batches = [4] if a.tiny else [int(x) for x in a.batches.split(",")]
    rounds = 2 if a.tiny else a.rounds
    cases = [one_case(s, B, rounds, a.pool, a.tiny) for s in settings for B in batches]
    out = {"cases": cases, "device": str(jax.devices()[0].device_kind), "n_devices": jax.device_count()}
    return report(out, os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", a.out), write=not a.tiny)


if __name__ == "__main__":
    main()
