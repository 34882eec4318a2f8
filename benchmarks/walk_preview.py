"""Pictures of the shipped walking CPG at several speeds: the paper's Fig. 6 (motor raster, decoded angle of each
joint beside the gait's) at 250, 375 and 500 Hz, and a video with one labelled row per tonic rate: the replayed
gait at the CPG's period there (left) and the CPG-driven walk (right).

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

from cpgjax.robot import gaits, preview  # noqa: E402
from cpgjax.robot.allbot import CONTROL_DT_S as DT  # noqa: E402
from cpgjax.robot.figures import walk_figure  # noqa: E402
from cpgjax.sim.inputs import RateSchedule  # noqa: E402
from cpgjax.tasks import walking  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
#: the tonic rates shown: the paper's Fig. 4 pair and one between them
RATES_HZ = (walking.SLOW_HZ, 0.5 * (walking.SLOW_HZ + walking.FAST_HZ), walking.FAST_HZ)


def label(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with ``text`` in a dark band along its top."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(frame)
    d = ImageDraw.Draw(im)
    d.rectangle([0, 0, im.width, 13], fill=(20, 20, 20))
    d.text((3, 1), text, fill=(255, 255, 255))
    return np.asarray(im)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs", "walk_cpg"))
    a = ap.parse_args(argv)
    T = 2.0 if a.tiny else a.seconds
    out = tempfile.mkdtemp(prefix="walk-preview-") if a.tiny else a.out
    os.makedirs(out, exist_ok=True)
    size = (120, 90) if a.tiny else (240, 180)
    w = walking.load_walk_cpg()
    walks = {f"walking CPG, tonic {r:g} Hz": walking.network_walk(w.cpg_config, w.W, w.period_curve,
                                                                   RateSchedule.constant(r), T,
                                                                   **walking.decoding_of(w))
             for r in RATES_HZ}
    fig = os.path.join(out, "fig6.png")
    walk_figure(fig, walks, seconds=min(T, 3.0), dpi=50)
    tmp = tempfile.mkdtemp(prefix="walk-frames-")
    grid, metrics = [], {}
    for r, net in zip(RATES_HZ, walks.values()):
        P = float(np.median(np.diff(net.onsets_ms))) / 1000.0
        t = np.arange(len(net.commands)) * DT
        row = []
        for name, text, cmd in ((f"replay_{r:g}hz", f"{r:g} Hz: gait replayed, period {P:.2f} s",
                                 gaits.commands(t, P, "walk")),
                                (f"cpg_{r:g}hz", f"{r:g} Hz: the CPG", net.commands)):
            rr = preview.render(cmd, DT, tmp, name=name, fps=25, width=size[0], height=size[1],
                                gif_width=size[0], progress=False)
            row.append([label(f, text) for f in rr["frames"]])
            metrics[name] = {k: rr["metrics"][k] for k in ("forward_cm", "fell", "heading_drift_deg")}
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
    res = {"files": [fig, mp4, gif], "metrics": metrics, "rates_hz": list(RATES_HZ), "frames": n,
           "frame_shape": list(frames[0].shape)}
    print(res)
    return res


if __name__ == "__main__":
    main()
