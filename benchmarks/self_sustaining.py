"""The self-sustaining NPG (``CPGConfig.self_sustaining``, chain 380 pA) against the default (250 pA): the period
with the drive on at 200-600 Hz, the period after the tonic input is cut at 3 s, how long it runs on, and
the stop input ending it (the NPG alone, float32, 9 s).

    python benchmarks/self_sustaining.py          # writes benchmarks/results/self_sustaining.json
    python benchmarks/self_sustaining.py --tiny   # 250 Hz only, cut at 1.5 s, stop at 3 s, 4 s runs; no file
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from common import report

from cpgjax import CPGConfig, Simulator, build_cpg

from cpgjax.cpg import analysis
from cpgjax.sim.inputs import RateSchedule

RATES = (200.0, 250.0, 300.0, 400.0, 500.0, 600.0)
CUT_MS, STOP_MS, T_MS = 3000.0, 6000.0, 9000.0


def run(cfg, t_ms, rate=250.0):
    cpg = build_cpg(cfg)
    r = Simulator(cpg.net, cpg.inputs(t_ms, tonic=RateSchedule.constant(rate)), record_spikes="npg").run(t_ms)
    return cpg, r


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    a = ap.parse_args(argv)
    rates, cut_rates, cut, stop, t_ms, t_on = RATES, (250.0, 400.0, 500.0), CUT_MS, STOP_MS, T_MS, 6000.0
    if a.tiny:
        rates, cut_rates, cut, stop, t_ms, t_on = (250.0,), (250.0,), 1500.0, 3000.0, 4000.0, 3000.0
    out = {"cut_ms": cut, "stop_ms": stop, "t_ms": t_ms}
    for name, make in (("self_sustaining", CPGConfig.self_sustaining), ("default", CPGConfig)):
        d = {"w_chain_pa": make().w_chain, "period_ms_drive_on": {}, "after_cut": {}}
        for rate in rates:
            cpg, r = run(make(n_joints=0, pfn_size=0), t_on, rate)
            p = analysis.periods(r, cpg)[1:]
            d["period_ms_drive_on"][str(rate)] = float(np.median(p)) if p.size else None
        for rate in cut_rates:
            cpg, r = run(make(n_joints=0, pfn_size=0, tonic_stop=cut), t_ms, rate)
            on = analysis.cycle_onsets(r, cpg)
            after = np.diff(on)[on[1:] > cut]
            d["after_cut"][str(rate)] = {"last_npg_spike_ms": float(r.of("npg")[1].max()),
                                        "runs_on_ms": float(r.of("npg")[1].max() - cut),
                                        "periods_after_cut_ms": after.tolist(),
                                        "phases_in_order": bool(analysis.in_order(analysis.phase_intervals(r, cpg)))}
        cpg, r = run(make(n_joints=0, pfn_size=0, tonic_stop=cut, stop_time=stop), t_ms)
        d["stop_input_at_ms"] = stop
        d["last_npg_spike_with_stop_ms"] = float(r.of("npg")[1].max())
        out[name] = d
    return report(out, os.path.join(os.path.dirname(__file__), "results", "self_sustaining.json"), write=not a.tiny)


if __name__ == "__main__":
    main()
