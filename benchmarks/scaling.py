"""cpgjax against NEST on random networks in the style of NEST's scaling benchmarks, and on the authors' CPG.

Each case is a random network of NEST-default ``iaf_psc_alpha`` neurons:
- 80% excitatory and 20% inhibitory neurons, with fixed out-degree K (multapses and autapses allowed);
- delays uniform on the grid in [min_delay, min_delay + 2 ms];
- input from N / 5 spike generators, each holding a Poisson train and reaching N / 10 neurons.
  The same spikes reach cpgjax and NEST, so both runs simulate identical dynamics and their spike counts are compared.
  One case instead has a Poisson drive into every neuron (NEST's poisson_generator; each simulator draws its
  own trains, so only the rates compare).
- The mean input current sets the firing rate (the measured rate is reported).

In one process, interleaved round by round: cpgjax float32 and float64 (the time of ``Simulator.run`` after
compilation; the compile time and the network build time reported apart), float32 also with the scatter
kernels (``one_kernel=False``: what runs without XLA:CPU's one-kernel loops, see ``cpgjax.sim.xla_cpu``), and
NEST with 1 and 2 threads (the time of ``nest.Simulate`` only). Medians over the rounds and the per-round
ratios. Memory per synapse on the device: the bytes of the engine's device arrays that grow with the
synapses, over the synapse count.

    python benchmarks/scaling.py                    # the full set of cases; writes results/scaling.json ({cases, provenance})
    python benchmarks/scaling.py --cases small      # 1k and 3k neurons only
    python benchmarks/scaling.py --tiny             # one 200-neuron case, 0.2 s, no file (keeps it working)
    python benchmarks/scaling.py --table            # the README's table of results/scaling.json
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from common import cpgjax_runner, nest_run, provenance, spike_differences  # noqa: E402
from cpgjax import CPGConfig, Network, build_cpg, make_params, one_kernel_loops  # noqa: E402
from cpgjax.sim.inputs import Inputs  # noqa: E402

GEN_HZ = 80.0  # each input generator's rate; a neuron hears n / 50 of them

# (neurons, out-degree, min delay ms, mean input current pA, recurrent weight pA): the input current sets the
# rate (340 pA: ~10-18 Hz, 520 pA: higher); the measured rate is what the table reports
CASES = {
    "small": [(1000, 100, 0.1, 340.0, 20.0), (1000, 100, 1.0, 340.0, 20.0), (1000, 100, 1.0, 520.0, 20.0),
              (1000, 100, 1.0, 250.0, 20.0), (1000, 100, 1.0, 340.0, 20.0, "poisson"),
              (3000, 300, 0.1, 340.0, 5.0), (3000, 300, 1.0, 340.0, 5.0)],
    "large": [(10000, 1000, 1.0, 340.0, 1.0)],
}


def random_case(n, k, min_delay, i_in, w_rec, t_sim, seed=0, h=0.1, gen_hz=GEN_HZ, drive="generators"):
    """One random network and its input: ``drive`` "generators" (the same Poisson trains to both simulators)
    or "poisson" (one Poisson drive into every neuron, independent per target as NEST's poisson_generator:
    cpgjax and NEST then draw different trains, so only the statistics compare)."""
    rng = np.random.default_rng(seed)
    n_exc = int(0.8 * n)
    pre = np.repeat(np.arange(n, dtype=np.int32), k)
    post = rng.integers(0, n, n * k).astype(np.int32)
    w = np.where(pre < n_exc, w_rec, -5.0 * w_rec)  # inhibition 5x stronger: net inhibitory recurrence (g = 5)
    d = rng.integers(int(round(min_delay / h)), int(round((min_delay + 2.0) / h)) + 1, n * k).astype(np.int32)
    net = Network(make_params(n), pre, post, w.astype(np.float64), d, h, {"neurons": (0, n)})
    inp = Inputs()
    steps = int(round(t_sim / h))
    # input weight: a mean drive of i_in pA (alpha PSC charge w e tau_syn, tau_syn 2 ms; rheobase 375 pA)
    if drive == "poisson":  # 20 pA input synapses at the rate that gives the mean current i_in
        from cpgjax.sim.inputs import RateSchedule

        inp.add_poisson(RateSchedule.constant(i_in / (20.0 * np.e * 2e-3)), np.arange(n), 20.0, 1.0, h)
        return net, inp
    w_in = i_in / ((n / 50) * gen_hz * np.e * 2e-3)
    for g in range(n // 5):  # Poisson trains at gen_hz (on the grid), each into n / 10 neurons
        st = np.unique(rng.integers(1, steps, max(1, int(gen_hz * t_sim / 1000.0))))
        inp.add_spike_generator(st * h, rng.choice(n, n // 10, replace=False), w_in, 1.0, h)
    return net, inp


def one_case(name, net, inp, t_sim, rounds, no_nest):
    out = {"case": name, "neurons": net.n, "synapses": net.n_synapses, "t_sim_ms": t_sim}
    run32, b32, c32, r32, mem = cpgjax_runner(net, inp, t_sim, False)
    run64, b64, c64, r64, _ = cpgjax_runner(net, inp, t_sim, True)
    # the scatter kernels (what runs where XLA:CPU has no one-kernel loops, cpgjax.sim.xla_cpu), side by side
    runsc = cpgjax_runner(net, inp, t_sim, False, one_kernel=False)[0] if one_kernel_loops() else None
    times = {"cpgjax_f32": [], "cpgjax_f64": [], "cpgjax_f32_scatter": [], "nest_1thread": [], "nest_2threads": []}
    nest_spikes, nest_build, nest_events = None, None, None
    for _ in range(rounds):  # interleaved: the machine's speed drifts over minutes
        times["cpgjax_f32"].append(run32())
        times["cpgjax_f64"].append(run64())
        if runsc:
            times["cpgjax_f32_scatter"].append(runsc())
        if not no_nest:
            for thr, key in ((1, "nest_1thread"), (2, "nest_2threads")):
                t, nest_spikes, nest_build, nest_events = nest_run(net, inp, t_sim, thr)
                times[key].append(t)
    for key, ts in times.items():
        if ts:
            out[f"{key}_s"] = statistics.median(ts)
            out[f"{key}_runs_s"] = ts
    out.update(cpgjax_build_s=b32, cpgjax_f32_compile_s=c32 - out["cpgjax_f32_s"],
               cpgjax_f64_compile_s=c64 - out["cpgjax_f64_s"], cpgjax_spikes_f64=int(r64.senders.size),
               cpgjax_spikes_f32=int(r32.senders.size), rate_hz=r64.senders.size / net.n / (t_sim / 1000.0),
               device_bytes_per_synapse=(mem / max(net.n_synapses, 1)) if mem else None,
               cpgjax_one_kernel=one_kernel_loops())
    if runsc:
        out["one_kernel_speedup_f32"] = out["cpgjax_f32_scatter_s"] / out["cpgjax_f32_s"]
    if not no_nest:
        n2 = out["nest_2threads_s"]
        out.update(nest_spikes=nest_spikes, nest_build_s=nest_build,
                   spikes_differing_f64=spike_differences(r64, nest_events, net.resolution),
                   spikes_differing_f32=spike_differences(r32, nest_events, net.resolution),
                   ratio_vs_nest_2threads=n2 / out["cpgjax_f32_s"],
                   ratio_vs_nest_1thread=out["nest_1thread_s"] / out["cpgjax_f32_s"],
                   ratio_f64_vs_nest_2threads=n2 / out["cpgjax_f64_s"],
                   ratio_vs_nest_2threads_per_round=[b / c for b, c in zip(times["nest_2threads"], times["cpgjax_f32"])])
    print(json.dumps({k: v for k, v in out.items() if not k.endswith("runs_s")}), flush=True)
    return out


def table(path: str) -> str:
    """The README's table of a results file written by this script (markdown)."""
    with open(path) as f:
        cases = json.load(f)["cases"]
    head = ("| network | input | min delay | rate | cpgjax f32 / f64 | scatter kernels f32 (one kernel's gain) | "
            "NEST 1 / 2 threads | ratio vs NEST 2 threads, median [per round] | float64 spikes differing from NEST's "
            "trains (of NEST's) | device bytes per synapse | compile (f32) | build cpgjax / NEST |")
    rows = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for c in cases:
        name = c["case"]
        if name.startswith("random"):
            n, k = c["neurons"], c["synapses"]
            name = f"{n // 1000}k / {k // 1000000}M random" if k >= 10**6 and k % 10**6 == 0 else f"{n // 1000}k / {k // 1000}k random"
        inp = "Poisson" if "Poisson" in c.get("input", "") else ("tonic" if "tonic" in c.get("input", "") else "generators")
        pr = ", ".join(f"{x:.2f}" for x in c["ratio_vs_nest_2threads_per_round"])
        diff = "n/a (own draws)" if inp == "Poisson" else f"{c['spikes_differing_f64']:,}"
        rows.append(f"| {name} | {inp} | {c['min_delay_ms']:g} ms | {c['rate_hz']:.1f} Hz | {c['cpgjax_f32_s']:.2f} / "
                    f"{c['cpgjax_f64_s']:.2f} s | {c['cpgjax_f32_scatter_s']:.2f} s ({c['one_kernel_speedup_f32']:.2f}x) | "
                    f"{c['nest_1thread_s']:.2f} / {c['nest_2threads_s']:.2f} s | **{c['ratio_vs_nest_2threads']:.2f}** [{pr}] | "
                    f"{diff} ({c['nest_spikes']:,}) | {c['device_bytes_per_synapse']:.1f} | {c['cpgjax_f32_compile_s']:.1f} s | "
                    f"{c['cpgjax_build_s']:.2f} / {c['nest_build_s']:.2f} s |")
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-sim", type=float, default=2000.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cases", default="small,large,cpg", help="comma separated: small, large, cpg")
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--no-nest", action="store_true")
    ap.add_argument("--table", action="store_true", help="print the README's table of --out and stop")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "scaling.json"))
    a = ap.parse_args(argv)
    if a.table:
        print(table(a.out))
        return []
    results = []
    if a.tiny:
        net, inp = random_case(200, 20, 1.0, 340.0, 20.0, 200.0)
        results.append(one_case("tiny", net, inp, 200.0, 1, a.no_nest))
        return results
    for group in a.cases.split(","):
        if group == "cpg":
            cpg = build_cpg(CPGConfig())
            r = one_case("the CPG (CPGConfig(), 4 x 500 PFN)", cpg.net, cpg.inputs(a.t_sim), a.t_sim, a.rounds, a.no_nest)
            r.update(min_delay_ms=float(cpg.net.delay.min() * cpg.net.resolution), input="regular tonic drive")
            results.append(r)
        else:
            for n, k, dmin, i_in, w, *drive in CASES[group]:
                drive = drive[0] if drive else "generators"
                net, inp = random_case(n, k, dmin, i_in, w, a.t_sim, drive=drive)
                r = one_case(f"random {n} / {n * k}", net, inp, a.t_sim, a.rounds, a.no_nest)
                r.update(min_delay_ms=dmin, input_current_pa=i_in, out_degree=k, w_rec_pa=w,
                         input="Poisson drive (independent per target)" if drive == "poisson" else "spike generators")
                results.append(r)
        os.makedirs(os.path.dirname(a.out), exist_ok=True)
        with open(a.out, "w") as f:  # after every group: a long study keeps what it measured
            json.dump({"cases": results, "rounds": a.rounds, "provenance": provenance()}, f, indent=1)
    return results


if __name__ == "__main__":
    main()
