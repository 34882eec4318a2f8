"""The trainer and the engine on a GPU, in one prepared run (for a machine lent for a few minutes).

    python benchmarks/gpu.py            # on a GPU: B = 1024 trainer epochs, scaling cases; writes results/gpu.json
    python benchmarks/gpu.py --tiny     # a few seconds on any device, no file (the tests keep it working)

* trainer: the recommended settings and the paper's plain rule, B targets (pools 5..250) trained side by side,
  per target-epoch after compilation (median of ``--epochs`` timed epochs), the compile time and, where the
  device reports it, its peak memory;
* engine: the scaling cases (random networks with generator input, and the default CPG) on the scatter kernels
  (the GPU's path: ``Simulator(one_kernel=False)``), float32 and float64, each timed after compilation; the
  float64 spike trains compared with the same network simulated on the CPU (differing spikes by neuron and step:
  0 means identical).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

import jax  # noqa: E402

from common import report  # noqa: E402
from cpgjax import CPGConfig, Simulator, build_cpg  # noqa: E402
from cpgjax.learn.presets import drawn  # noqa: E402
from cpgjax.learn.resume import ReSuMe  # noqa: E402
from cpgjax.learn.train import TrainConfig, Trainer, prepare  # noqa: E402


def _differing(a, b) -> int:
    """Spikes in one train and not the other, by (neuron, step): the multiset difference both ways."""
    from collections import Counter

    ka = Counter(zip(a.senders.tolist(), np.round(a.times / a.resolution).astype(np.int64).tolist()))
    kb = Counter(zip(b.senders.tolist(), np.round(b.times / b.resolution).astype(np.int64).tolist()))
    return sum(((ka - kb) + (kb - ka)).values())


def _peak_bytes():
    try:
        return jax.devices()[0].memory_stats().get("peak_bytes_in_use")
    except Exception:  # the CPU reports none
        return None


def trainer_case(settings: str, B: int, epochs: int, tiny: bool) -> dict:
    cfg, tc = drawn()
    if settings == "plain":
        cfg, tc = CPGConfig(), TrainConfig(rule=ReSuMe(), train_cycles=8)
    if tiny:
        cfg = cfg.replace(phase_durations=(300.0, 300.0), pfn_size=100, pfn_indegree=50)
        tc = tc.replace(skip_cycles=0, train_cycles=2)
    tc = tc.replace(epochs=10**6)
    t0 = time.perf_counter()
    p = prepare(cfg, tc, None, n_random=B, pool_sizes=(5, 20) if tiny else (5, 250), target_seed=0)
    upstream_s = time.perf_counter() - t0
    tr = Trainer(p)
    t0 = time.perf_counter()
    tr.step()
    compile_s = time.perf_counter() - t0
    ts = []
    for _ in range(epochs):
        t0 = time.perf_counter()
        tr.step()
        ts.append(time.perf_counter() - t0)
    ep = statistics.median(ts)
    return {"settings": settings, "B": B, "motor_neurons": int(p.targets.n_motor.sum()), "upstream_s": upstream_s,
            "compile_s": compile_s - ep, "epoch_s": ep, "epoch_runs_s": ts, "s_per_target_epoch": ep / B,
            "peak_device_bytes": _peak_bytes()}


def engine_case(name: str, net, inp, t_sim: float) -> dict:
    out = {"case": name, "neurons": net.n, "synapses": net.n_synapses, "t_sim_ms": t_sim}
    for x64 in (False, True):
        sim = Simulator(net, inp, x64=x64, one_kernel=False)
        t0 = time.perf_counter()
        res = sim.run(t_sim)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = Simulator(net, inp, x64=x64, one_kernel=False).run(t_sim)
        out[f"{'f64' if x64 else 'f32'}_s"] = time.perf_counter() - t0
        out[f"{'f64' if x64 else 'f32'}_first_s"] = first
        out[f"{'f64' if x64 else 'f32'}_spikes"] = int(res.senders.size)
        if x64:
            with jax.default_device(jax.devices("cpu")[0]):
                ref = Simulator(net, inp, x64=True, one_kernel=False).run(t_sim)
            out["f64_spikes_differing_from_cpu"] = _differing(res, ref)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "gpu.json"))
    a = ap.parse_args(argv)
    from scaling import random_case

    B = 4 if a.tiny else a.batch
    out = {"device": str(jax.devices()[0].device_kind), "platform": jax.devices()[0].platform,
           "n_devices": jax.device_count(), "trainer": [], "engine": []}
    for settings in ("recommended", "plain"):
        out["trainer"].append(trainer_case(settings, B, 1 if a.tiny else a.epochs, a.tiny))
        print(out["trainer"][-1], flush=True)
    t_sim = 200.0 if a.tiny else 2000.0
    cases = [("1k/100k", (1000, 100, 1.0, 340.0, 20.0)), ("10k/10M", (10000, 1000, 1.0, 340.0, 1.0))]
    for name, c in cases[:1] if a.tiny else cases:
        n = 200 if a.tiny else c[0]
        net, inp = random_case(n, min(c[1], n // 2), c[2], c[3], c[4], t_sim)
        out["engine"].append(engine_case(name if not a.tiny else "200/100", net, inp, t_sim))
        print(out["engine"][-1], flush=True)
    if not a.tiny:  # the tiny run keeps one random case (the same code path), for the test suite's time
        cpg = build_cpg(CPGConfig())
        out["engine"].append(engine_case("CPG", cpg.net, cpg.inputs(t_sim), t_sim))
    return report(out, a.out, write=not a.tiny)


if __name__ == "__main__":
    main()
