"""Walking metrics of open-loop gaits on the ALLBOT VR408 model (MuJoCo), 20 s each.

    python benchmarks/gait.py           # writes benchmarks/results/gait.json and prints the table
    python benchmarks/gait.py --tiny    # 2 s each, no file (keeps the script working in the tests)
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from common import report

from cpgjax.robot.sim import gait_rollout, metrics

NOMINAL_S = 1.6  # walk-forward period at nominal speed: the library's walkforward with speedms = 160


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "gait.json"))
    a = ap.parse_args(argv)
    T = 2.0 if a.tiny else 20.0
    switch_t = 5.5 * NOMINAL_S  # the middle of the sixth cycle
    runs = {
        "nominal": ("walk", NOMINAL_S, NOMINAL_S),
        "fast": ("walk", NOMINAL_S / 2, NOMINAL_S / 2),
        "switch": ("walk", [(0.0, NOMINAL_S), (switch_t, NOMINAL_S / 2)], None),
        "second_gait": ("creep", 2.0, 2.0),
    }
    out = {}
    for name, (kind, sched, period) in runs.items():
        r = gait_rollout(kind, sched, T)
        out[name] = {"gait": kind, "period_schedule_s": sched, **metrics(r, period_s=period)}
        if name == "switch" and not a.tiny:
            x, t = r.pos[:, 0], r.t
            before = (x[(t >= switch_t - NOMINAL_S) & (t < switch_t)][-1] - x[t >= switch_t - NOMINAL_S][0]) / NOMINAL_S
            after = (x[t >= switch_t + NOMINAL_S / 2][0] - x[t >= switch_t][0]) / (NOMINAL_S / 2)
            out[name]["speed_before_cm_s"] = 100 * before
            out[name]["speed_first_fast_cycle_cm_s"] = 100 * after
    out["speed_ratio_fast_over_nominal"] = out["fast"]["speed_cm_s"] / out["nominal"]["speed_cm_s"]
    if not a.tiny:  # how speed depends on the period: it saturates where the servos stop tracking
        out["walk_period_sweep"] = {str(p): {k: v for k, v in metrics(gait_rollout("walk", p, T)).items()
                                             if k in ("forward_cm_20s", "fell", "heading_drift_deg", "joint_rmse_deg")}
                                    for p in (0.8, 1.0, 1.2, 1.6, 2.0, 2.4, 3.0)}
        out["trot_1s"] = metrics(gait_rollout("trot", 1.0, T))
    return report(out, a.out, write=not a.tiny)


if __name__ == "__main__":
    main()
