"""cpgjax against NEST on the authors' 4-module CPG: 10 s of biological time at 0.1 ms.

Side by side in one run, on the same network (built once by cpgjax, exported to NEST with to_nest):
NEST 3.x with 1 and 2 threads (time of nest.Simulate only), cpgjax float32 and float64 (time of
Simulator.run after compilation; compile time reported separately). The four are interleaved, round after
round, and the medians of --repeats rounds are reported (the machine's speed drifts over minutes here).

    python benchmarks/simulate.py              # full study, writes benchmarks/results/simulate.json
    python benchmarks/simulate.py --tiny       # 0.2 s, one repeat: keeps the script working (tests)
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import jax  # noqa: E402

from common import cpgjax_runner, nest_run, report, spike_differences  # noqa: E402
from cpgjax import CPGConfig, build_cpg, one_kernel_loops  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-sim", type=float, default=10000.0, help="biological time, ms")
    ap.add_argument("--repeats", type=int, default=5)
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
           "platform": platform.platform(), "jax": jax.__version__, "cpgjax_one_kernel": one_kernel_loops()}
    # The runs are interleaved (f32, f64, NEST 1 thread, NEST 2 threads, then again), so that drift in the
    # machine's speed over minutes reaches both simulators alike; medians over the repeats.
    run32, _, c32, r32, _ = cpgjax_runner(cpg.net, inp, a.t_sim, False)
    run64, _, c64, r64, _ = cpgjax_runner(cpg.net, inp, a.t_sim, True)
    times = {"cpgjax_f32": [], "cpgjax_f64": [], "nest_1thread": [], "nest_2threads": []}
    n_spikes, events = None, None
    for _ in range(a.repeats):
        times["cpgjax_f32"].append(run32())
        times["cpgjax_f64"].append(run64())
        if not a.no_nest:
            for thr, name in ((1, "nest_1thread"), (2, "nest_2threads")):
                t, n_spikes, _, events = nest_run(cpg.net, inp, a.t_sim, thr)
                times[name].append(t)
    for name, ts in times.items():
        if ts:
            out[f"{name}_s"] = statistics.median(ts)
            out[f"{name}_runs_s"] = ts
    f32, f64 = out["cpgjax_f32_s"], out["cpgjax_f64_s"]
    out.update(cpgjax_f32_compile_s=c32 - f32, cpgjax_f64_compile_s=c64 - f64,
               cpgjax_spikes_f64=int(r64.senders.size), cpgjax_spikes_f32=int(r32.senders.size))
    if not a.no_nest:
        import nest

        n1, n2 = out["nest_1thread_s"], out["nest_2threads_s"]
        out.update(nest_version=nest.__version__, nest_spikes=n_spikes,
                   spikes_differing_f64=spike_differences(r64, events, cpg.net.resolution),
                   spikes_differing_f32=spike_differences(r32, events, cpg.net.resolution),
                   ratio_vs_nest_2threads=n2 / f32, ratio_vs_nest_1thread=n1 / f32,
                   ratio_f64_vs_nest_2threads=n2 / f64,
                   ratio_vs_nest_2threads_per_round=[b / c for b, c in zip(times["nest_2threads"], times["cpgjax_f32"])])
    return report(out, a.out, write=not a.tiny)


if __name__ == "__main__":
    main()
