"""Gaits as smooth periodic servo-command trajectories (degrees, library order), with a gait-phase table.

Each leg follows one cycle: stance (the foot on the ground, the hip moving from front to back at constant
speed) for a fraction ``duty`` of the period, then swing (knee lifted with a sine bump, hip back to front
with a cosine). Legs are shifted by their phase offset (the table, as in mujoco_playground's ``gait.py``).
The ALLBOT library's walk-forward keeps hips within 20-80 degrees and knees within 30-80 degrees.
"""
from __future__ import annotations

import numpy as np

from . import allbot

LEG_ORDER = ("front_left", "front_right", "rear_left", "rear_right")
#: Phase offset of each leg (fraction of the cycle), in LEG_ORDER.
GAIT_PHASES: dict[str, np.ndarray] = {
    "walk": np.array([0.0, 0.5, 0.75, 0.25]),  # creep: FL, RR, FR, RL - one foot in the air at a time
    "trot": np.array([0.0, 0.5, 0.5, 0.0]),  # diagonal pairs
}
DUTY: dict[str, float] = {"walk": 0.75, "trot": 0.5}


def phase_of(t_s, schedule) -> np.ndarray:
    """Gait phase in [0, 1) at times ``t_s`` ``(T,)`` for a period schedule: a number (seconds) or a list of
    ``(t_start_s, period_s)``; the phase is integrated, so a period change mid-cycle is continuous."""
    t = np.asarray(t_s, np.float64)
    sched = [(0.0, float(schedule))] if np.isscalar(schedule) else [(float(a), float(b)) for a, b in schedule]
    if sched[0][0] != 0.0 or any(p <= 0 for _, p in sched):
        raise ValueError(f"period schedule {schedule}: must start at t = 0 with periods > 0")
    freq = np.zeros_like(t)
    for a, p in sched:
        freq[t >= a] = 1.0 / p
    dt = np.diff(t, prepend=t[:1])
    return np.mod(np.cumsum(freq * dt), 1.0)


def commands(t_s, schedule, kind: str = "walk", *, hip=allbot.HIP_RANGE_DEG, knee=allbot.KNEE_RANGE_DEG) -> np.ndarray:
    """Servo commands ``(T, 8)`` (degrees) of gait ``kind`` at times ``t_s`` (a uniform grid starting at 0)."""
    if kind not in GAIT_PHASES:
        raise ValueError(f"unknown gait {kind!r}; known: {sorted(GAIT_PHASES)}")
    phi = phase_of(t_s, schedule)
    duty = DUTY[kind]
    out = np.empty((phi.size, 8))
    for leg, off in enumerate(GAIT_PHASES[kind]):
        p = np.mod(phi - off, 1.0)
        stance = p < duty
        s = np.where(stance, p / duty, (p - duty) / (1 - duty))  # progress within stance / swing
        hip_pos = np.where(stance, 1.0 - s, 0.5 - 0.5 * np.cos(np.pi * s))  # 1 = front, 0 = back
        lift = np.where(stance, 0.0, np.sin(np.pi * s))
        out[:, leg] = hip[0] + (hip[1] - hip[0]) * hip_pos
        out[:, 4 + leg] = knee[0] + (knee[1] - knee[0]) * lift
    return out
