"""Gaits as smooth periodic servo-command trajectories (degrees, library order), with a gait-phase table.

* ``walk``: the ALLBOT library's VR408 ``walkforward(steps, speedms)``, keyframe by keyframe: ten
  ``animate(speedms)`` moves per cycle (diagonal pair RR+FL: knees up to 80, hips forward (rear 80, front
  20), knees down to 30, hips back to 45, knees to 45; then the pair RL+FR). Period = 10 * speedms. The
  library moves linearly between keyframes; here each move is cosine-eased, so the trajectory is smooth.
* ``creep`` and ``trot``: phase-table gaits: each leg has stance (foot down, hip from front to back at
  constant speed) for a fraction ``duty`` of the period, then swing (knee lifted with a sine bump, hip back
  to front with a cosine), shifted by the leg's phase offset (as in mujoco_playground's ``gait.py``).

All keep the library's ranges: hips within 20-80 degrees, knees within 30-80 degrees. In the library's
convention a front hip is forward at 20 and a rear hip at 80.
"""
from __future__ import annotations

import numpy as np

from . import allbot

LEG_ORDER = ("front_left", "front_right", "rear_left", "rear_right")
#: Phase offset of each leg (fraction of the cycle), in LEG_ORDER.
GAIT_PHASES: dict[str, np.ndarray] = {
    "creep": np.array([0.0, 0.5, 0.75, 0.25]),  # FL, RR, FR, RL: one foot in the air at a time
    "trot": np.array([0.0, 0.5, 0.5, 0.0]),  # diagonal pairs
}
DUTY: dict[str, float] = {"creep": 0.75, "trot": 0.5}
GAITS = ("walk", "creep", "trot")
#: Servo pairs (library order: hip FL -> FR, hip RR -> RL, knee FL -> FR, knee RR -> RL) whose commands are the same
#: half a cycle apart in every gait here (each left leg's partner on the right): a code that keeps this symmetry
#: (``cpgjax.tasks.walking.gait_targets(mirror=True)``) decodes both sides alike
MIRROR_PAIRS = ((0, 1), (3, 2), (4, 5), (7, 6))
FRONT = np.array([True, True, False, False])  # in LEG_ORDER

# VR408 walkforward keyframes: (servo name, angle) moves of each animate() call, in order.
_WALK_KEYFRAMES = [
    {"knee_rear_right": 80, "knee_front_left": 80},
    {"hip_rear_right": 80, "hip_front_left": 20},
    {"knee_rear_right": 30, "knee_front_left": 30},
    {"hip_rear_right": 45, "hip_front_left": 45},
    {"knee_rear_right": 45, "knee_front_left": 45},
    {"knee_rear_left": 80, "knee_front_right": 80},
    {"hip_rear_left": 80, "hip_front_right": 20},
    {"knee_rear_left": 30, "knee_front_right": 30},
    {"hip_rear_left": 45, "hip_front_right": 45},
    {"knee_rear_left": 45, "knee_front_right": 45},
]


def _keyframe_table() -> np.ndarray:
    """Servo angles ``(11, 8)`` after each keyframe, starting (and ending) at neutral."""
    pose = np.full(8, allbot.NEUTRAL_DEG)
    out = [pose.copy()]
    for kf in _WALK_KEYFRAMES:
        for name, ang in kf.items():
            pose[allbot.SERVO_NAMES.index(name)] = ang
        out.append(pose.copy())
    return np.asarray(out)


def _hip_cmd(pos01, front: bool, hip) -> np.ndarray:
    """Hip command for a forward position in [0, 1] (1 = front): front hips are forward at low commands."""
    return hip[1] - (hip[1] - hip[0]) * pos01 if front else hip[0] + (hip[1] - hip[0]) * pos01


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
    if kind not in GAITS:
        raise ValueError(f"unknown gait {kind!r}; known: {list(GAITS)}")
    return commands_at_phase(phase_of(t_s, schedule), kind, hip=hip, knee=knee)


def commands_at_phase(phi, kind: str = "walk", *, hip=allbot.HIP_RANGE_DEG, knee=allbot.KNEE_RANGE_DEG) -> np.ndarray:
    """Servo commands ``(T, 8)`` of gait ``kind`` at gait phases ``phi`` ``(T,)`` in [0, 1)."""
    if kind not in GAITS:
        raise ValueError(f"unknown gait {kind!r}; known: {list(GAITS)}")
    phi = np.mod(np.atleast_1d(np.asarray(phi, np.float64)), 1.0)
    if kind == "walk":
        table = _keyframe_table()
        x = phi * len(_WALK_KEYFRAMES)
        k = np.minimum(x.astype(int), len(_WALK_KEYFRAMES) - 1)
        ease = (0.5 - 0.5 * np.cos(np.pi * (x - k)))[:, None]
        return table[k] + (table[k + 1] - table[k]) * ease
    duty = DUTY[kind]
    out = np.empty((phi.size, 8))
    for leg, off in enumerate(GAIT_PHASES[kind]):
        p = np.mod(phi - off, 1.0)
        stance = p < duty
        s = np.where(stance, p / duty, (p - duty) / (1 - duty))  # progress within stance / swing
        hip_pos = np.where(stance, 1.0 - s, 0.5 - 0.5 * np.cos(np.pi * s))  # 1 = front, 0 = back
        lift = np.where(stance, 0.0, np.sin(np.pi * s))
        out[:, leg] = _hip_cmd(hip_pos, FRONT[leg], hip)
        out[:, 4 + leg] = knee[0] + (knee[1] - knee[0]) * lift
    return out
