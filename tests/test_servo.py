import numpy as np
import pytest

from cpgjax.robot import allbot
from cpgjax.robot.servo import RateLimiter, animate, joint_angles, pulse_us, written_angles


def test_flips_and_offsets():
    cmd = np.full(8, 45.0)
    w = written_angles(cmd)
    np.testing.assert_allclose(w, np.where(allbot.FLIPPED, 135.0, 45.0))
    off = np.arange(8.0)
    np.testing.assert_allclose(written_angles(cmd, offsets=off), np.where(allbot.FLIPPED, 135.0, 45.0) + off)
    assert written_angles(np.full(8, 200.0)).max() == 180.0  # clamped to the servo range
    np.testing.assert_allclose(joint_angles(cmd), 0.0)
    np.testing.assert_allclose(joint_angles(np.full(8, 135.0)), np.pi / 2)
    assert pulse_us(0.0) == 544.0 and pulse_us(180.0) == 2400.0
    with pytest.raises(ValueError, match="last axis of 8"):
        written_angles(np.zeros(7))


def test_rate_limiter_matches_speed_limit():
    rl = RateLimiter(600.0)
    traj = np.array([rl.step(np.full(8, 105.0), 0.02) for _ in range(10)])
    slopes = np.diff(np.concatenate([np.full((1, 8), 45.0), traj]), axis=0) / 0.02
    assert np.abs(slopes).max() <= 600.0 + 1e-9
    np.testing.assert_allclose(traj[4], 105.0)  # 60 degrees at 600 deg/s: 0.1 s = 5 ticks of 20 ms
    np.testing.assert_allclose(traj[3], 93.0)


def test_animate_is_linear_and_lasts_the_given_time():
    a = animate(np.full(8, 45.0), np.full(8, 80.0), 200.0, 20.0)
    assert a.shape == (10, 8)
    np.testing.assert_allclose(a[-1], 80.0)
    np.testing.assert_allclose(np.diff(a[:, 0]), 3.5)
