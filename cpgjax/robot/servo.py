"""Servo semantics of the ALLBOT library, one implementation for the simulation and the serial link.

Commands are servo angles in degrees as the robot takes them (``(..., 8)`` arrays in library order,
neutral 45). ``written_angles`` is what the library writes to the servo (flip, then offset, clamped to the
servo range). ``joint_angles`` is the model's joint angle (radians): the flips mirror the mounting, so a
command moves a left and a right joint symmetrically and the joint angle is ``radians(cmd - 45)`` for every
servo; offsets are calibration of the real horns and do not move the ideal model.
"""
from __future__ import annotations

import numpy as np

from . import allbot, protocol
from ..util.values import is_finite


def _check(cmd) -> np.ndarray:
    c = np.asarray(cmd, np.float64)
    if c.shape[-1:] != (allbot.N_SERVOS,):
        raise ValueError(f"servo commands must have a last axis of {allbot.N_SERVOS} (library order), got shape {c.shape}")
    if (~np.isfinite(c)).any():
        raise ValueError("servo commands must be finite")
    return c


def written_angles(cmd, *, flipped=allbot.FLIPPED, offsets=allbot.OFFSETS_DEG) -> np.ndarray:
    """Library semantics: a flipped servo is written ``180 - angle``, then the offset is added; clamped."""
    c = _check(cmd)
    w = np.where(flipped, 180.0 - c, c) + offsets
    return np.clip(w, *allbot.SERVO_RANGE_DEG)


def joint_angles(cmd) -> np.ndarray:
    """Model joint angles (radians) of servo commands (degrees)."""
    return np.radians(_check(cmd) - allbot.NEUTRAL_DEG)


def pulse_us(written) -> np.ndarray:
    """Servo pulse width (us) of a written angle (linear between the library's 0 and 180 degree widths)."""
    lo, hi = allbot.PULSE_US
    return lo + (hi - lo) * np.asarray(written, np.float64) / 180.0


class RateLimiter:
    """A hobby servo's speed limit: each servo moves toward its target by at most ``max_deg_s * dt``.

    ``state``: current angles ``(8,)`` (degrees); starts at neutral.
    """

    def __init__(self, max_deg_s: float = allbot.SERVO_SPEED_DEG_S, start=None):
        if not (is_finite(max_deg_s) and max_deg_s > 0):
            raise ValueError(f"RateLimiter: max_deg_s = {max_deg_s!r} must be a finite speed > 0 (deg/s)")
        self.max_deg_s = float(max_deg_s)
        self.state = _check(np.full(allbot.N_SERVOS, allbot.NEUTRAL_DEG) if start is None else start).copy()

    def step(self, target, dt_s: float) -> np.ndarray:
        t = _check(target)
        lim = self.max_deg_s * dt_s
        self.state = self.state + np.clip(t - self.state, -lim, lim)
        return self.state.copy()


def slew_step_tenths(slew_deg_s: float = allbot.SLEW_DEG_S, frame_s: float = allbot.SERVO_FRAME_MS / 1000.0) -> int:
    """The firmware's slew limit per servo frame, in integer tenths of a degree (600 deg/s x 20 ms: 120)."""
    return int(slew_deg_s * protocol.TENTHS_PER_DEG * frame_s)


def slew_tenths(current, target, step: int):
    """One servo frame of the firmware's slew rule, in integer tenths of a degree: every servo moves toward its
    target by at most ``step`` (:func:`slew_step_tenths`). The firmware (``firmware/``, C) applies the same rule;
    the stand-in (:class:`cpgjax.robot.emulator.RelayCore`) and the pulse check of ``benchmarks/deploy.py`` call
    this."""
    return current + np.clip(target - current, -step, step)


def animate(start, target, duration_ms: float, dt_ms: float) -> np.ndarray:
    """The library's ``animate(speed)``: every servo moves linearly so that the move lasts ``duration_ms``.

    Returns the angles at each control tick ``(n_ticks, 8)``, ending exactly at ``target``.
    """
    s, t = _check(start), _check(target)
    if not (duration_ms >= 0 and dt_ms > 0):
        raise ValueError(f"duration_ms = {duration_ms} must be >= 0 and dt_ms = {dt_ms} > 0")
    n = max(1, int(np.ceil(duration_ms / dt_ms)))
    frac = np.minimum(np.arange(1, n + 1) * dt_ms / max(duration_ms, dt_ms), 1.0)[:, None]
    return s + (t - s) * frac
