"""Pictures of the learned walking CPG: the paper's Fig. 6 (motor raster, decoded angle of each joint beside
the gait's) at 250 and 500 Hz, and a 2 x 2 video: the replayed gait (left) and the CPG-driven walk (right), at
the CPG's 250 Hz period (top) and 500 Hz period (bottom).

    python benchmarks/walk_preview.py                 # docs/walk_cpg/: fig6.png, walk_side_by_side.mp4/.gif
    python benchmarks/walk_preview.py --tiny          # 2 s, small frames, into a temporary folder (the tests)
"""
from __future__ import annotations

import argparse
import os
import tempfile

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import numpy as np  # noqa: E402

from cpgjax.sim.inputs import RateSchedule  # noqa: E402
from cpgjax.robot.figures import walk_figure  # noqa: E402
from cpgjax.robot import gaits, preview  # noqa: E402
from cpgjax.tasks import walking
from cpgjax.robot.allbot import CONTROL_DT_S as DT

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs", "walk_cpg"))
    a = ap.parse_args(argv)
    T = 2.0 if a.tiny else a.seconds
    out = tempfile.mkdtemp(prefix="walk-preview-") if a.tiny else a.out
    os.makedirs(out, exist_ok=True)
    size = (96, 72) if a.tiny else (240, 180)
    w = walking.load_walk_cpg()
    walks = {f"learned CPG, tonic {r:g} Hz": walking.network_walk(w.cpg_config, w.W, w.period_curve,
                                                                   RateSchedule.constant(r), T)
             for r in (walking.SLOW_HZ, walking.FAST_HZ)}
    fig = os.path.join(out, "fig6.png")
    walk_figure(fig, walks, seconds=min(T, 3.0))
    tmp = tempfile.mkdtemp(prefix="walk-frames-")
    grid, metrics = [], {}
    for title, net in walks.items():
        P = float(np.median(np.diff(net.onsets_ms))) / 1000.0
        t = np.arange(len(net.commands)) * DT
        row = []
        for name, cmd in ((f"replay_{P:.3f}s", gaits.commands(t, P, "walk")), (f"cpg_{title.split()[-2]}hz", net.commands)):
            r = preview.render(cmd, DT, tmp, name=name, fps=25, width=size[0], height=size[1],
                               gif_width=size[0], progress=False)
            row.append(r["frames"])
            metrics[name] = {k: r["metrics"][k] for k in ("forward_cm", "fell", "heading_drift_deg")}
        grid.append(row)
    import imageio.v2 as imageio

    n = min(len(f) for row in grid for f in row)
    frames = [np.vstack([np.hstack([f[k] for f in row]) for row in grid]) for k in range(n)]
    mp4 = os.path.join(out, "walk_side_by_side.mp4")
    with imageio.get_writer(mp4, fps=25, codec="libx264", quality=4, macro_block_size=8) as wr:
        for f in frames:
            wr.append_data(f)
    gif = os.path.join(out, "walk_side_by_side.gif")
    imageio.mimsave(gif, [f[::3, ::3] for f in frames[::5]], duration=200, loop=0)
    res = {"files": [fig, mp4, gif], "metrics": metrics}
    print(res)
    return res


if __name__ == "__main__":
    main()
