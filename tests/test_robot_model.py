"""The ALLBOT VR408 MuJoCo model and open-loop gaits."""
import os

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from cpgjax.robot import allbot, gaits  # noqa: E402
from cpgjax.robot.model import asset_dir, load_model, mjcf_xml, scene_xml  # noqa: E402
from cpgjax.robot.sim import gait_rollout, metrics, replay  # noqa: E402


def test_assets_are_generated_from_the_constants():
    with open(os.path.join(asset_dir(), "allbot_vr408.xml")) as f:
        assert f.read() == mjcf_xml(), "run: python -m cpgjax.robot.model"
    with open(os.path.join(asset_dir(), "scene.xml")) as f:
        assert f.read() == scene_xml()


def test_model_has_8_actuators_in_library_order_and_stands():
    m = load_model()
    assert [m.actuator(i).name for i in range(m.nu)] == list(allbot.SERVO_NAMES)
    assert 0.3 < m.body_subtreemass[1] < 0.5
    r = replay(np.full((250, 8), allbot.NEUTRAL_DEG), 0.02)  # 5 s at neutral
    met = metrics(r)
    assert not met["fell"] and abs(r.pos[-1, 2] - r.pos[50, 2]) < 0.005
    assert met["max_roll_deg"] < 2 and met["max_pitch_deg"] < 2


def test_walk_forward_moves_forward_without_falling():
    met = metrics(gait_rollout("walk", 1.6, 20.0))
    print("\nlibrary walkforward, 1.6 s period:", {k: round(float(v), 2) for k, v in met.items()})
    assert met["forward_cm_20s"] >= 20 and not met["fell"] and abs(met["heading_drift_deg"]) < 15


def test_gait_table_and_ranges():
    t = np.arange(0, 4, 0.01)
    for kind in gaits.GAITS:
        c = gaits.commands(t, 2.0, kind)
        assert c[:, :4].min() >= 20 - 1e-9 and c[:, :4].max() <= 80 + 1e-9
        assert c[:, 4:].min() >= 30 - 1e-9 and c[:, 4:].max() <= 80 + 1e-9
    c = gaits.commands(t, 2.0, "creep")
    assert (c[:, 4:] > 31).sum(1).max() == 1  # creep: one foot in the air at a time
    np.testing.assert_allclose(gaits.commands(t, [(0.0, 2.0)], "creep"), c)
    # the library's walkforward keyframes: at each 1/10 of the cycle the pose of one animate() call
    w = gaits.commands(np.arange(0, 2.0, 0.2), 2.0, "walk")
    np.testing.assert_allclose(w[0], 45.0)  # starts from neutral
    assert w[1][allbot.SERVO_NAMES.index("knee_rear_right")] == 80  # lift the RR + FL pair
    assert w[2][allbot.SERVO_NAMES.index("hip_front_left")] == 20  # swing: front hips forward at 20
    ph = gaits.phase_of(t, [(0.0, 2.0), (1.0, 1.0)])
    assert np.abs(np.diff(ph)[np.diff(ph) > -0.5]).max() < 0.011  # continuous through the change
    with pytest.raises(ValueError, match="unknown gait"):
        gaits.commands(t, 2.0, "gallop")


def test_gait_benchmark_tiny():
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import gait

    out = gait.main(["--tiny", "--warmup-ms", "2000"])  # 2 s: a period measured after the warm-up
    for k in ("nominal", "fast", "switch", "second_gait", "cpg_250", "cpg_500", "cpg_switch"):
        assert {"forward_cm_20s", "speed_cm_s", "fell", "heading_drift_deg", "max_roll_deg", "max_pitch_deg",
                "joint_rmse_deg"} <= set(out[k])
    for k in ("cpg_speed_over_replay", "speed_ratio_500_over_250", "replay_speed_ratio_same_periods",
              "decoded_rmse_deg"):
        assert np.isfinite(out[k]), k
    # behaviour, not only keys: the gaits walk forward, and the CPG's period falls as the tonic rate rises
    assert out["nominal"]["speed_cm_s"] > 0.5 and not out["nominal"]["fell"]
    assert out["fast"]["speed_cm_s"] > out["nominal"]["speed_cm_s"]
    sweep = out["cpg_rate_sweep"]
    assert [r["rate_hz"] for r in sweep] == [200.0, 400.0, 600.0]
    periods = [r["cpg_period_s"] for r in sweep]
    assert all(p is not None for p in periods) and periods[0] > periods[1] > periods[2], periods
    assert 1.0 < periods[0] < 1.8 and 0.7 < periods[2] < 1.1, periods  # the period curve: 1.45 s at 250 Hz
    assert out["cpg_ramp"]["steps"] == 4 and set(out["speed_floors"]) >= {"no_fall", "forward_rises_with_rate"}


def test_forward_distance_is_measured_not_extrapolated():
    """A 3 s rollout used to report forward_cm_20s extrapolated to 20 s; now it is None there, and over 20 s it
    is the distance actually covered in the first 20 s."""
    short = metrics(gait_rollout("walk", 1.6, 3.0))
    assert short["forward_cm_20s"] is None and abs(short["duration_s"] - 3.0) < 1e-9 and short["forward_cm"] > 0
    r = gait_rollout("walk", 1.6, 24.0)
    long = metrics(r)
    k = int(round(19.98 / 0.02))
    assert abs(long["forward_cm_20s"] - 100 * (r.pos[k, 0] - r.pos[0, 0])) < 1e-9
    assert long["forward_cm"] > long["forward_cm_20s"]


def test_gait_sweep_from_a_standing_start_tiny():
    """gait.py --sweep-only --warmup-ms 0: the sweep and the ramp driven from the network's own start (the walk
    counted from its first cycle), recorded in the results; a negative warm-up is refused by name."""
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import gait

    out = gait.main(["--tiny", "--sweep-only", "--warmup-ms", "0"])
    assert out["warmup_ms"] == 0.0 and [r["rate_hz"] for r in out["cpg_rate_sweep"]] == [200.0, 400.0, 600.0]
    # the tiny run (2 s) holds the start-up cycles only: a decoded error where a cycle completed, no period yet
    assert all(np.isfinite(r["decoded_rmse_deg"]) for r in out["cpg_rate_sweep"][1:])
    assert not out["cpg_ramp"]["fell"] and not any(r["fell"] for r in out["cpg_rate_sweep"])
    with pytest.raises(SystemExit, match="--warmup-ms -5"):
        gait.main(["--tiny", "--sweep-only", "--warmup-ms", "-5"])
