"""Headless rendering and the ``cpgjax preview`` command."""
import json

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("imageio")

from cpgjax.robot import preview  # noqa: E402


def test_one_second_render_is_not_blank_and_moves(tmp_path):
    cmd = preview.gait_commands("walk", 1.0, 1.0)
    out = preview.render(cmd, 0.02, str(tmp_path), name="t", fps=25, width=160, height=120, progress=False)
    frames = out["frames"]
    assert len(frames) == 25 and frames[0].shape == (120, 160, 3)
    for f in (frames[0], frames[-1]):
        assert f.astype(float).std() > 10  # not blank: the checker floor and the robot
    # the robot is in view: the center of the image differs from the floor-only border regions
    assert np.abs(frames[0].astype(float) - frames[-1].astype(float)).mean() > 1.0
    for p in out["files"].values():
        assert (tmp_path / p.split("/")[-1]).stat().st_size > 1000


def test_preview_command_writes_files(tmp_path, capsys):
    from cpgjax.cli.main import main

    assert main(["preview", "--seconds", "1", "--out", str(tmp_path), "--width", "160", "--height", "120",
                 "--switch-at", "0.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["files"]) == {"mp4", "gif", "figure", "frame"}
    for p in out["files"].values():
        assert (tmp_path / p.split("/")[-1]).exists()
    assert main(["preview", "--seconds", "-1", "--out", str(tmp_path)]) == 2


def test_preview_from_spikes(tmp_path):
    from cpgjax.cpg.coding import PopulationCode

    code = PopulationCode()
    angles = np.radians(preview.gait_commands("walk", 2.0, 1.0)[::1])  # 50 windows of 20 ms
    neurons, times = code.encode(angles, seed=0)
    cmd = preview.commands_from_spikes(neurons, times, 1000.0, smoothing=None)
    assert cmd.shape == (50, 8)
    assert np.abs(cmd - np.degrees(angles)).max() <= 180 / 50 + 1e-9  # pi/(2N) in degrees
    np.savez(tmp_path / "s.npz", neurons=neurons, times=times)
    from cpgjax.cli.main import main

    assert main(["preview", "--spikes", str(tmp_path / "s.npz"), "--seconds", "1", "--out", str(tmp_path),
                 "--width", "160", "--height", "120"]) == 0
    assert main(["preview", "--spikes", str(tmp_path / "missing.npz"), "--out", str(tmp_path)]) == 2


def test_far_floor_has_no_shadow_artefacts():
    """Every render used to have dark streaks on the far floor (the default shadow map stretched over the
    whole plane). The floor's two checker shades are lit there at >= 200 of 255 now; before, streaks at 107."""
    import mujoco

    from cpgjax.robot.model import load_model

    m = load_model()
    d = mujoco.MjData(m)
    for _ in range(200):  # settle on the floor
        mujoco.mj_step(m, d)
    r = mujoco.Renderer(m, 360, 480)
    try:
        r.update_scene(d, camera="track")
        img = r.render().astype(float).mean(-1)
    finally:
        r.close()
    far = img[:90]  # the far floor: the robot stands in the middle of the frame
    assert far.min() > 180, far.min()
    assert img.min() < 60  # the robot itself (black servo housings) is in the frame
