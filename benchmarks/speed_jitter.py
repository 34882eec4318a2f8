"""Training over jittered copies of the PFN: can a motor layer be made to tolerate the PFN's timing residuals?

A rate change moves PFN spikes by 0.7-7 ms against the 250 Hz map (``pfn_timing.py``), and a learned pattern is
lost under a fixed per-neuron residual of 1 ms (``motor_warp.py``). Here N random targets train at 250 Hz with
the recommended settings (plus ``--cpg`` / ``--train`` changes) over the real PFN raster and ``--copies`` copies of
it in which every PFN neuron's spikes are moved by a fixed offset of its own, drawn from N(0, ``--jitter-ms``)
(:func:`cpgjax.learn.upstream.jittered`, one seed per copy). The trainer alternates between the raster and the
copies as it alternates tonic rates (each a 250 Hz span; the targets unchanged) and stops a target only when it
is right on all of them.

The result is a training folder like ``cpgjax train --out``; judge it with
``python benchmarks/speed_modulation.py --dir DIR --rates 200,250,300,400,500,600 --out speed_lever_NAME.json``.

    python benchmarks/speed_jitter.py --out DIR [--n-targets 8] [--jitter-ms 1] [--copies 2] [--epochs 900]
                                      [--cpg "{'w_tonic_pfn': 100.0}"] [--train "{'margin_mv': 1.0}"] [--tiny]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from common import dict_arg, lever_args, lever_problem  # noqa: E402
from cpgjax.cli.train import train_run  # noqa: E402
from cpgjax.learn.upstream import jittered  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    lever_args(ap, "the training folder to write (default: a temporary one)")
    ap.add_argument("--jitter-ms", type=float, default=1.0)
    ap.add_argument("--copies", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=900)
    ap.add_argument("--train", default="{}", help="TrainConfig fields changed from the recommended settings")
    a = ap.parse_args(argv)
    if not a.jitter_ms >= 0:
        ap.error(f"--jitter-ms {a.jitter_ms}: expected a standard deviation >= 0 ms")
    if a.copies < 1 or a.epochs < 1:
        ap.error("--copies and --epochs must each be >= 1")
    cfg, tc, base = lever_problem(ap, a, {**dict_arg(ap, "--train", a.train), "epochs": a.epochs})
    up = base.upstreams[0][0]
    ups = (up,) + tuple(jittered(up, a.jitter_ms, seed=k + 1) for k in range(a.copies))
    tc = tc.replace(tonic_hz=tuple(tc.tonic_hz) * len(ups))
    out = a.out or tempfile.mkdtemp(prefix="speedjitter-")
    res, _ = train_run(cfg, tc, base.targets, out, upstreams=(ups,), progress=not a.tiny)
    info_path = os.path.join(out, "train.json")
    with open(info_path) as f:
        info = json.load(f)
    info["upstream_jitter"] = {"sd_ms": a.jitter_ms, "copies": a.copies, "seeds": list(range(1, a.copies + 1))}
    with open(info_path, "w") as f:
        json.dump(info, f)
    summary = {"out": out, "epochs_run": info["epochs_run"], "stopped_epoch": info["stopped_epoch"],
               "upstream_jitter": info["upstream_jitter"]}
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
