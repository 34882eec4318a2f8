"""The Velleman ALLBOT VR408: constants, servo semantics (shared by the MuJoCo preview and the serial link)."""
from .allbot import NEUTRAL_DEG, SERVO_NAMES
from .servo import RateLimiter, animate, joint_angles, written_angles

__all__ = ["NEUTRAL_DEG", "SERVO_NAMES", "RateLimiter", "animate", "joint_angles", "written_angles"]
