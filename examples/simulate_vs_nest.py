"""Simulate the CPG in cpgjax, speeding it up mid-run, and check it against NEST spike for spike.

    python examples/simulate_vs_nest.py            # the default CPG, 3 s (NEST: pip install nest-simulator)
    python examples/simulate_vs_nest.py --tiny     # a small CPG, 1 s
"""
import argparse

import numpy as np

from cpgjax import CPGConfig, RateSchedule, Simulator, analysis, build_cpg, interop


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    a = ap.parse_args(argv)
    t_sim = 1000.0 if a.tiny else 3000.0
    cpg = build_cpg(CPGConfig(pfn_size=40) if a.tiny else CPGConfig())
    inp = cpg.inputs(t_sim, tonic=RateSchedule((0.0, t_sim / 2), (250.0, 500.0)))  # 500 Hz from half-way
    res = Simulator(cpg.net, inp, x64=True).run(t_sim)  # float64: NEST's arithmetic
    print(analysis.summary(res, cpg))
    ref = interop.run_in_nest(cpg.net, inp, t_sim)  # the same network built in NEST
    same = np.array_equal(res.senders + 1, ref["senders"]) and np.array_equal(res.times, ref["times"])
    print(f"{res.senders.size} spikes; identical to NEST's: {same}")
    return {"spikes": int(res.senders.size), "identical_to_nest": bool(same)}


if __name__ == "__main__":
    main()
