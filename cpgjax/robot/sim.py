"""Open-loop replay of servo commands on the MuJoCo model, and walking metrics."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import allbot, gaits
from .servo import RateLimiter, joint_angles


@dataclass
class Rollout:
    """Time-major records of a replay: ``t`` ``(T,)`` s, ``cmd`` / ``q`` ``(T, 8)`` degrees (commanded after
    the rate limit / actual, as servo angles), ``pos`` ``(T, 3)`` m, ``rpy`` ``(T, 3)`` degrees, ``up_z``."""

    t: np.ndarray
    cmd: np.ndarray
    q: np.ndarray
    pos: np.ndarray
    rpy: np.ndarray
    up_z: np.ndarray


def _rpy(quat) -> np.ndarray:
    w, x, y, z = quat
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees([roll, pitch, yaw])


def replay(commands_deg, control_dt: float, *, model=None, data=None, rate_limit: bool = True,
           on_frame=None) -> Rollout:
    """Replay servo commands ``(n_ticks, 8)`` given every ``control_dt`` s (decimated to the physics step)."""
    import mujoco

    from .model import load_model

    m = model or load_model()
    d = data if data is not None else mujoco.MjData(m)
    sub = max(1, int(round(control_dt / m.opt.timestep)))
    rl = RateLimiter()
    jid = [m.joint(n).qposadr[0] for n in (m.actuator(i).name for i in range(m.nu))]
    rec = {k: [] for k in ("t", "cmd", "q", "pos", "rpy", "up_z")}
    for k, c in enumerate(np.asarray(commands_deg, np.float64)):
        c = rl.step(c, control_dt) if rate_limit else c
        d.ctrl[:] = joint_angles(c)
        for _ in range(sub):
            mujoco.mj_step(m, d)
        rec["t"].append(d.time)
        rec["cmd"].append(c)
        rec["q"].append(np.degrees(d.qpos[jid]) + 45.0)
        rec["pos"].append(d.qpos[:3].copy())
        rec["rpy"].append(_rpy(d.qpos[3:7]))
        rec["up_z"].append(d.xmat[1][8])
        if on_frame is not None:
            on_frame(m, d, k)
    return Rollout(**{k: np.asarray(v) for k, v in rec.items()})


def gait_rollout(kind: str, schedule, t_end: float = 20.0, control_dt: float = allbot.CONTROL_DT_S, **kw) -> Rollout:
    t = np.arange(int(round(t_end / control_dt))) * control_dt
    return replay(gaits.commands(t, schedule, kind), control_dt, **kw)


def metrics(r: Rollout, body_length_m: float | None = None, period_s: float | None = None) -> dict:
    """Forward distance (``forward_cm``; ``forward_cm_20s`` over the first 20 s, None for a shorter rollout) and
    speed, drift, heading change, roll/pitch, falls, joint tracking error."""
    from . import allbot

    fwd = float(r.pos[-1, 0] - r.pos[0, 0])
    dur = float(r.t[-1] - r.t[0]) or 1.0
    yaw = np.unwrap(np.radians(r.rpy[:, 2]))
    step = float(r.t[1] - r.t[0]) if len(r.t) > 1 else 0.0
    span = dur + step  # the rollout covers this much time
    k20 = int(np.searchsorted(r.t - r.t[0], 20.0 - step - 1e-9))  # the row 20 s after the start
    out = {
        "duration_s": span,
        "forward_cm": 100 * fwd,
        # measured, never extrapolated: None for a rollout shorter than 20 s
        "forward_cm_20s": float(100 * (r.pos[k20, 0] - r.pos[0, 0])) if span >= 20.0 - 1e-9 and k20 < len(r.t) else None,
        "speed_cm_s": 100 * fwd / dur,
        "lateral_drift_cm": float(100 * (r.pos[-1, 1] - r.pos[0, 1])),
        "fell": bool((r.up_z < 0.5).any() or (r.pos[:, 2] < 0.02).any()),
        "heading_drift_deg": float(np.degrees(yaw[-1] - yaw[0])),
        "max_roll_deg": float(np.abs(r.rpy[:, 0]).max()),
        "max_pitch_deg": float(np.abs(r.rpy[:, 1]).max()),
        "joint_rmse_deg": float(np.sqrt(np.mean((r.cmd - r.q) ** 2))),
    }
    if period_s:
        out["body_lengths_per_cycle"] = fwd / dur * period_s / (body_length_m or allbot.BODY_SIZE_M[0])
    return out
