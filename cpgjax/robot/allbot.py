"""ALLBOT VR408 constants in one place (docs/design.md, section "The robot"). Each has its source or is marked ESTIMATE.

Servo order is the ALLBOT library's: hips front-left, front-right, rear-left, rear-right, then knees in
the same leg order. Angles in degrees as the library takes them (0..180, neutral 45).
"""
from __future__ import annotations

import numpy as np

SERVO_NAMES: tuple[str, ...] = (
    "hip_front_left", "hip_front_right", "hip_rear_left", "hip_rear_right",
    "knee_front_left", "knee_front_right", "knee_rear_left", "knee_rear_right",
)
N_SERVOS: int = len(SERVO_NAMES)
#: Velleman ALLBOT library, VR408 example sketch: every joint starts at 45 degrees.
NEUTRAL_DEG: float = 45.0
#: VR408 example sketch: attach(..., flipped=true) for hip FR, hip RL, knee FL, knee RL.
FLIPPED: np.ndarray = np.array([False, True, True, False, True, False, True, False])
#: Calibration offsets added after the flip (library `attach(..., offset)`); 0 until calibrated.
OFFSETS_DEG: np.ndarray = np.zeros(8)
#: Arduino Mega pins seen in a modified copy of the library (hips 24/31/36/49, knees 23/32/35/50), taken
#: in leg order FL, FR, RL, RR (ESTIMATE of the order).
PINS: tuple[int, ...] = (24, 31, 36, 49, 23, 32, 35, 50)
#: Hobby servo range (degrees written).
SERVO_RANGE_DEG: tuple[float, float] = (0.0, 180.0)
#: 9 g class hobby servo (SG90 datasheet): about 0.1 s per 60 degrees at 4.8 V -> 600 deg/s.
SERVO_SPEED_DEG_S: float = 600.0
#: The library's walk-forward gait: hips within 20-80 degrees, knees within 30-80 degrees.
HIP_RANGE_DEG: tuple[float, float] = (20.0, 80.0)
KNEE_RANGE_DEG: tuple[float, float] = (30.0, 80.0)
#: Servo pulse widths (us) for 0 and 180 degrees (Arduino Servo library defaults 544 / 2400).
PULSE_US: tuple[float, float] = (544.0, 2400.0)

# --- Model geometry and inertia (ESTIMATES: no dimensions or masses of the VR408 are published) ------------
BODY_SIZE_M: tuple[float, float, float] = (0.12, 0.09, 0.025)  # plate with the Arduino Mega and battery pack
BODY_MASS_KG: float = 0.25
HIP_OFFSET_M: tuple[float, float] = (0.05, 0.045)  # hip axes at the plate corners (x forward, y left)
THIGH_LENGTH_M: float = 0.045  # hip servo horn to knee servo, horizontal, pointing sideways
SHIN_LENGTH_M: float = 0.065  # knee to foot, pointing down at neutral
FOOT_RADIUS_M: float = 0.008
#: Shin splay outward from vertical at the neutral knee command (ESTIMATE, from photos: the VR408's legs
#: splay like a spider's). It makes the body height depend on the knee angle, which the library's
#: walkforward relies on (knees 30 vs 45 shift the weight onto the pair that pushes).
KNEE_SPLAY_DEG: float = 30.0
SERVO_MASS_KG: float = 0.009  # 9 g class hobby servo (SG90)
LINK_MASS_KG: float = 0.006
#: Position servo: SG90 stall torque ~1.8 kg cm = 0.18 N m (datasheet); gain (ESTIMATE) such that it
#: saturates at ~2.6 deg of error, as a hobby servo's internal controller does (1.8 tracked too softly,
#: 8 made the fast walk fall: benchmarks/README.md).
SERVO_TORQUE_NM: float = 0.18
SERVO_KP_NM_RAD: float = 4.0
JOINT_DAMPING: float = 0.1  # N m s/rad (ESTIMATE): a hobby servo's response is strongly damped; 0.01 and 0.05 made the model bounce and flip (benchmarks/README.md)
JOINT_ARMATURE: float = 0.002
FOOT_FRICTION: float = 1.0  # rubber-ish feet on a table

# --- Serial relay firmware (firmware/allbot_relay; its config.h is generated from these) --------------------
#: Joint limits in command degrees (library order), enforced by the firmware's clamp. ESTIMATE: the VR408's
#: mechanical range is not published; the servo range is the default, as in the MuJoCo model. Narrow these
#: after measuring the robot (then regenerate with ``python -m cpgjax.robot.firmware``).
JOINT_LIMITS_DEG: tuple[tuple[float, float], ...] = ((0.0, 180.0),) * 8
#: Firmware slew limit (deg/s): the servo's own speed, so the firmware never asks for more than it can do
#: and a jump (a bad frame, the watchdog's move to neutral) is spread over 20 ms servo frames.
SLEW_DEG_S: int = 600
#: No valid frame for this long while streaming -> move to neutral (250 ms).
WATCHDOG_MS: int = 250
#: A partial frame older than this is dropped as truncated.
FRAME_TIMEOUT_MS: int = 50
BAUD: int = 115200
FIRMWARE_VERSION: tuple[int, int] = (1, 0)
#: Servo frame: the firmware pulses the 8 servos one after another in 2.5 ms slots (the Servo library's
#: scheme) -> every servo gets a pulse each 20 ms.
SERVO_FRAME_MS: float = 20.0
#: The control period of every stream, preview and walk (s): one command per servo frame.
CONTROL_DT_S: float = SERVO_FRAME_MS / 1000.0
#: Arduino Mega USB ids (Arduino core boards.txt: mega.vid/pid), and common clones' USB-serial chips.
MEGA_USB_IDS: tuple[tuple[int, int], ...] = ((0x2341, 0x0010), (0x2341, 0x0042), (0x2A03, 0x0010),
                                              (0x2A03, 0x0042), (0x2341, 0x0210), (0x2341, 0x0242))
CLONE_USB_IDS: tuple[tuple[int, int], ...] = ((0x1A86, 0x7523), (0x0403, 0x6001), (0x10C4, 0xEA60))
