"""Gait previews: replay servo commands (a gait, or decoded motor spikes) on the MuJoCo model, render
headless to MP4 and GIF, and plot commanded vs actual joint angles and the forward position.

Headless rendering uses EGL (``MUJOCO_GL=egl``, set here when no display is present, before MuJoCo loads).
"""
from __future__ import annotations

import os
import sys

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import numpy as np  # noqa: E402

from ..cpg.coding import SMOOTHING_WINDOWS  # noqa: E402
from . import allbot, gaits  # noqa: E402
from .sim import Rollout, metrics, replay  # noqa: E402


def commands_from_spikes(neurons, times, t_end_ms: float, code=None,
                         smoothing: float | None = SMOOTHING_WINDOWS) -> np.ndarray:
    """Servo commands (degrees, one per coding window) decoded from motor spikes with the population code,
    smoothed as the live deployment smooths them (None: raw per-window angles)."""
    from ..cpg.coding import PopulationCode

    code = code or PopulationCode()
    n_w = int(np.ceil(t_end_ms / code.window_ms))
    return np.degrees(code.decode(neurons, times, n_w, smoothing=smoothing))


def render(commands_deg, control_dt: float, out_dir: str, *, name: str = "preview", fps: int = 25,
           width: int = 480, height: int = 360, gif_width: int = 240, progress: bool = True,
           rate_limit: bool = True) -> dict:
    """Replay and render to ``{name}.mp4``, ``{name}.gif``, ``{name}.png`` (figure) and ``{name}_frame.png``
    (mid-run still) in ``out_dir``. Returns the file paths and the walking metrics. ``rate_limit=False`` for
    commands that are servo frames already (the firmware stand-in's, slew-limited there)."""
    import imageio.v2 as imageio
    import mujoco

    from .model import load_model

    os.makedirs(out_dir, exist_ok=True)
    m = load_model()
    every = max(1, int(round(1.0 / (fps * control_dt))))
    n = len(commands_deg)
    frames, gif_frames = [], []
    renderer = mujoco.Renderer(m, height, width)
    from tqdm.auto import tqdm

    bar = tqdm(total=n, desc=f"rendering {name}", unit="tick", disable=not progress, mininterval=0.5)
    stride = max(1, int(round(width / gif_width)))

    def on_frame(model, data, k):
        bar.update(1)
        if k % every == 0:
            renderer.update_scene(data, camera="track")
            img = renderer.render().copy()
            frames.append(img)
            if (k // every) % 2 == 0:
                gif_frames.append(img[::stride, ::stride])

    try:
        roll = replay(commands_deg, control_dt, model=m, on_frame=on_frame, rate_limit=rate_limit)
    finally:
        renderer.close()
        bar.close()
    paths = {k: os.path.join(out_dir, f"{name}{suf}") for k, suf in
             (("mp4", ".mp4"), ("gif", ".gif"), ("figure", ".png"), ("frame", "_frame.png"))}
    with imageio.get_writer(paths["mp4"], fps=fps, codec="libx264", quality=6, macro_block_size=8) as w:
        for f in frames:
            w.append_data(f)
    imageio.mimsave(paths["gif"], gif_frames, duration=1000 * 2 * every * control_dt, loop=0)
    imageio.imwrite(paths["frame"], frames[len(frames) // 2])
    figure(roll, paths["figure"])
    return {"files": paths, "frames": frames, "rollout": roll, "metrics": metrics(roll)}


def figure(r: Rollout, path: str) -> None:
    """Commanded vs actual servo angles (hips, knees) and forward position over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for i in range(8):
        a = ax[0] if i < 4 else ax[1]
        line, = a.plot(r.t, r.cmd[:, i], lw=1, label=allbot.SERVO_NAMES[i])
        a.plot(r.t, r.q[:, i], lw=1, ls="--", color=line.get_color())
    ax[0].set_ylabel("hips (deg)\n- cmd, -- actual")
    ax[1].set_ylabel("knees (deg)\n- cmd, -- actual")
    ax[0].legend(fontsize=7, ncol=4)
    ax[1].legend(fontsize=7, ncol=4)
    ax[2].plot(r.t, 100 * (r.pos[:, 0] - r.pos[0, 0]), color="k")
    ax[2].set_ylabel("forward (cm)")
    ax[2].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def interactive(commands_deg, control_dt: float) -> None:
    """Watch the replay in ``mujoco.viewer`` (needs a display)."""
    import time

    import mujoco
    import mujoco.viewer

    from .model import load_model

    if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        raise RuntimeError("no display: the interactive viewer needs one (render to files instead)")
    m = load_model()
    d = mujoco.MjData(m)
    with mujoco.viewer.launch_passive(m, d) as v:
        def on_frame(model, data, k):
            v.sync()
            time.sleep(control_dt)
        replay(commands_deg, control_dt, model=m, data=d, on_frame=on_frame)


def gait_commands(kind: str, period_s: float, seconds: float, control_dt: float = allbot.CONTROL_DT_S,
                  switch_at: float | None = None, period2_s: float | None = None) -> np.ndarray:
    p2 = period_s / 2 if period2_s is None else period2_s  # None: half; 0 is refused, not replaced
    for name, v in (("period_s", period_s), ("period2_s", p2), ("seconds", seconds)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"gait_commands: {name} = {v} must be a finite time > 0 s")
    sched = [(0.0, period_s)] if switch_at is None else [(0.0, period_s), (switch_at, p2)]
    t = np.arange(int(round(seconds / control_dt))) * control_dt
    return gaits.commands(t, sched, kind)
