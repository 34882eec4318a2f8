"""The Velleman ALLBOT VR408: constants, servo semantics (shared by the MuJoCo preview and the serial link).

Modules: ``allbot`` (constants), ``servo`` (flips, offsets, pulse widths, rate limit), ``model``/``sim``/
``preview``/``gaits`` (MuJoCo), ``protocol`` (serial frames), ``serial`` (host driver), ``sources`` (angle
sources: gait, trajectory, live CPG), ``emulator`` (the firmware in Python on a pty), ``simavr`` (the
compiled firmware on simavr), ``firmware`` (generates the firmware's headers), ``deploy`` (``cpgjax deploy``).
"""
from .allbot import NEUTRAL_DEG, SERVO_NAMES
from .servo import RateLimiter, animate, joint_angles, written_angles

__all__ = ["NEUTRAL_DEG", "SERVO_NAMES", "RateLimiter", "animate", "joint_angles", "written_angles"]
