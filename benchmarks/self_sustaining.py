"""The self-sustaining NPG (``CPGConfig.self_sustaining``, chain 380 pA) against the default (250 pA): the period
with the drive on at 200-600 Hz, the period after the tonic input is cut at 3 s, how long it runs on, and
the stop input ending it (the NPG alone, float32, 9 s).

    python benchmarks/self_sustaining.py          # writes benchmarks/results/self_sustaining.json
"""
from __future__ import annotations

import os

import numpy as np

from common import report

from cpgjax import CPGConfig, Simulator, analysis, build_cpg
from cpgjax.inputs import RateSchedule

RATES = (200.0, 250.0, 300.0, 400.0, 500.0, 600.0)
CUT_MS, STOP_MS, T_MS = 3000.0, 6000.0, 9000.0


def run(cfg, t_ms, rate=250.0):
    cpg = build_cpg(cfg)
    r = Simulator(cpg.net, cpg.inputs(t_ms, tonic=RateSchedule.constant(rate)), record_spikes="npg").run(t_ms)
    return cpg, r


def main(argv=None):
    out = {}
    for name, make in (("self_sustaining", CPGConfig.self_sustaining), ("default", CPGConfig)):
        d = {"w_chain_pa": make().w_chain, "period_ms_drive_on": {}, "after_cut": {}}
        for rate in RATES:
            cpg, r = run(make(n_joints=0, pfn_size=0), 6000.0, rate)
            p = analysis.periods(r, cpg)[1:]
            d["period_ms_drive_on"][str(rate)] = float(np.median(p)) if p.size else None
        for rate in (250.0, 400.0, 500.0):
            cpg, r = run(make(n_joints=0, pfn_size=0, tonic_stop=CUT_MS), T_MS, rate)
            on = analysis.cycle_onsets(r, cpg)
            after = np.diff(on)[on[1:] > CUT_MS]
            d["after_cut"][str(rate)] = {"last_npg_spike_ms": float(r.of("npg")[1].max()),
                                        "runs_on_ms": float(r.of("npg")[1].max() - CUT_MS),
                                        "periods_after_cut_ms": after.tolist(),
                                        "phases_in_order": bool(analysis.in_order(analysis.phase_intervals(r, cpg)))}
        cpg, r = run(make(n_joints=0, pfn_size=0, tonic_stop=CUT_MS, stop_time=STOP_MS), T_MS)
        d["stop_input_at_ms"] = STOP_MS
        d["last_npg_spike_with_stop_ms"] = float(r.of("npg")[1].max())
        out[name] = d
    return report(out, os.path.join(os.path.dirname(__file__), "results", "self_sustaining.json"), write=True)


if __name__ == "__main__":
    main()
