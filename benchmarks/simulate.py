"""cpgjax against NEST on the authors' 4-module CPG: 10 s of biological time at 0.1 ms.

Side by side in one run, on the same network (built once by cpgjax, exported to NEST with to_nest):
NEST 3.x with 1 and 2 threads (time of nest.Simulate only), cpgjax float32 and float64 (time of
Simulator.run after compilation; compile time reported separately). Median of --repeats runs.

    python benchmarks/simulate.py              # full study, writes benchmarks/results/simulate.json
    python benchmarks/simulate.py --tiny       # 0.2 s, one repeat: keeps the script working (tests)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import jax  # noqa: E402

from cpgjax import CPGConfig, Simulator, build_cpg  # noqa: E402


def time_cpgjax(cpg, inp, t_sim, x64, repeats):
    warm = Simulator(cpg.net, inp, x64=x64)
    t0 = time.perf_counter()
    res = warm.run(t_sim)
    first = time.perf_counter() - t0
    k = warm.capacities()
    times = []
    for _ in range(repeats):
        sim = Simulator(cpg.net, inp, x64=x64, k_override=k)
        t0 = time.perf_counter()
        r = sim.run(t_sim)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, first - statistics.median(times), r


def time_nest(cpg, inp, t_sim, threads, repeats):
    import nest

    from cpgjax.interop import to_nest

    times = []
    n_spikes = None
    for _ in range(repeats):
        nest.set_verbosity("M_ERROR")
        nest.ResetKernel()
        nest.SetKernelStatus({"resolution": cpg.net.resolution, "local_num_threads": threads, "print_time": False})
        h = to_nest(cpg.net, inp)
        sr = nest.Create("spike_recorder")
        nest.Connect(h["neurons"], sr)
        t0 = time.perf_counter()
        nest.Simulate(t_sim)
        times.append(time.perf_counter() - t0)
        n_spikes = sr.get("n_events")
    return statistics.median(times), times, n_spikes


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-sim", type=float, default=10000.0, help="biological time, ms")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tiny", action="store_true", help="0.2 s, 1 repeat, no results file")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "simulate.json"))
    ap.add_argument("--no-nest", action="store_true")
    a = ap.parse_args(argv)
    if a.tiny:
        a.t_sim, a.repeats = 200.0, 1
    cpg = build_cpg(CPGConfig.authors())
    inp = cpg.inputs(a.t_sim)
    out = {"network": "authors' 4-module CPG (CPGConfig.authors())", "neurons": cpg.net.n,
           "synapses": cpg.net.n_synapses, "t_sim_ms": a.t_sim, "resolution_ms": cpg.net.resolution,
           "repeats": a.repeats, "device": str(jax.devices()[0].device_kind), "cpu_count": os.cpu_count(),
           "platform": platform.platform(), "jax": jax.__version__}
    f32, f32_all, f32_compile, r32 = time_cpgjax(cpg, inp, a.t_sim, False, a.repeats)
    f64, f64_all, f64_compile, r64 = time_cpgjax(cpg, inp, a.t_sim, True, a.repeats)
    out.update(cpgjax_f32_s=f32, cpgjax_f32_runs_s=f32_all, cpgjax_f32_compile_s=f32_compile,
               cpgjax_f64_s=f64, cpgjax_f64_runs_s=f64_all, cpgjax_f64_compile_s=f64_compile,
               cpgjax_spikes_f64=int(r64.senders.size), cpgjax_spikes_f32=int(r32.senders.size))
    if not a.no_nest:
        import nest

        n1, n1_all, ns1 = time_nest(cpg, inp, a.t_sim, 1, a.repeats)
        n2, n2_all, ns2 = time_nest(cpg, inp, a.t_sim, 2, a.repeats)
        out.update(nest_version=nest.__version__, nest_1thread_s=n1, nest_1thread_runs_s=n1_all, nest_2threads_s=n2,
                   nest_2threads_runs_s=n2_all, nest_spikes=int(ns2),
                   ratio_vs_nest_2threads=n2 / f32, ratio_vs_nest_1thread=n1 / f32,
                   ratio_f64_vs_nest_2threads=n2 / f64)
    print(json.dumps(out, indent=2))
    if not a.tiny:
        os.makedirs(os.path.dirname(a.out), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()
