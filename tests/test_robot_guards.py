"""Bad input to preview and deploy is refused before anything is streamed or rendered, with exit
code 2 and a message naming the problem; nothing moves a servo that the user did not ask for."""
import os
import time

import numpy as np
import pytest

from cpgjax.cli.main import main
from cpgjax.robot.checks import load_spikes, plausible_commands


def _spikes(tmp_path, name="s.npz", **arrays):
    p = tmp_path / name
    np.savez(p, **arrays)
    return str(p)


def _run(capsys, args):
    rc = main(args)
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize("args, msg", [
    (["--fps", "0"], "--fps must be in"), (["--fps", "-5"], "--fps must be in"),
    (["--width", "0"], "--width must be in"), (["--height", "-1"], "--height must be in"),
    (["--seconds", "nan"], "--seconds must be a finite time"), (["--seconds", "inf"], "--seconds must be a finite time"),
    (["--period", "nan"], "--period must be a finite time"),
    (["--switch-at", "2", "--period2", "0"], "--period2 must be a finite time"),
    (["--period2", "1"], "--period2 needs --switch-at"),
    (["--switch-at", "20"], "--switch-at must lie in"),
])
def test_preview_refuses_bad_flags_before_rendering(tmp_path, capsys, args, msg):
    out = tmp_path / "o"
    rc, err = _run(capsys, ["preview", "--out", str(out), "--seconds", "4"] + args)
    assert rc == 2 and msg in err and "Traceback" not in err
    assert not out.exists() or not os.listdir(out)  # no broken GIF or video left behind


def test_preview_refuses_bad_spike_files(tmp_path, capsys):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    text = tmp_path / "text.npz"
    text.write_text("neurons,times\n1,2\n")
    npy = tmp_path / "s.npy"
    np.save(npy, np.zeros(3))
    cases = [
        (str(empty), "is empty (0 bytes)"),
        (str(text), "not an .npz archive"),
        (str(npy), "expected an .npz"),
        (str(tmp_path / "missing.npz"), "no such file"),
        (_spikes(tmp_path, "len.npz", neurons=np.array([1, 2, 3]), times=np.array([1.0, 2.0])), "equally long"),
        (_spikes(tmp_path, "ids.npz", neurons=np.array([1, 200]), times=np.array([1.0, 2.0])),
         "neurons[1] = 200 is outside the motor pool [0, 200)"),
        (_spikes(tmp_path, "none.npz", neurons=np.zeros(0, int), times=np.zeros(0)), "holds no spikes"),
        (_spikes(tmp_path, "neg.npz", neurons=np.array([1, 2]), times=np.array([-5.0, 2.0])),
         "times[0] = -5.0 ms; expected finite times >= 0"),
        (_spikes(tmp_path, "sec.npz", neurons=np.arange(100) % 200, times=np.linspace(0, 3.9, 100)),
         "are these seconds?"),
        # every joint held at 43.2 degrees (6 of its 25 neurons fire in every 20 ms window): a pose, no rhythm
        (_spikes(tmp_path, "still.npz", neurons=np.tile((np.arange(8)[:, None] * 25 + np.arange(6)).ravel(), 200),
                 times=np.repeat(10.0 + 20.0 * np.arange(200), 48)), "no rhythm"),
    ]
    for path, msg in cases:
        out = tmp_path / "o"
        rc, err = _run(capsys, ["preview", "--spikes", path, "--seconds", "4", "--out", str(out)])
        assert rc == 2 and msg in err and "Traceback" not in err, (path, err)
        assert not out.exists() or not os.listdir(out)


@pytest.mark.parametrize("args, msg", [
    (["walk", "--simulate", "--dry-run"], "--simulate and --dry-run exclude each other"),
    (["walk", "--port", "/dev/ttyUSB9", "--dry-run"], "that mode opens no real port"),
    (["walk", "--dry-run", "--seconds", "nan"], "--seconds must be a finite time"),
    (["walk", "--dry-run", "--seconds", "inf"], "--seconds must be a finite time"),
    (["walk", "--dry-run", "--rate", "0"], "--rate must be a control rate"),
    (["cpg", "--dry-run", "--tonic", "0"], "--tonic must be a rate in (0, 10000] Hz"),
    (["cpg", "--dry-run", "--tonic", "-5"], "--tonic must be a rate"),
    (["cpg", "--dry-run", "--pfn-size", "0"], "--pfn-size must be >= 1"),
])
def test_deploy_refuses_bad_flags_at_once(tmp_path, capsys, args, msg):
    t0 = time.perf_counter()
    rc, err = _run(capsys, ["deploy"] + args + ["--out", str(tmp_path / "o"), "--no-keys", "--no-render"])
    assert rc == 2 and msg in err and "Traceback" not in err
    assert time.perf_counter() - t0 < 5.0  # before any network is built (--tonic -5 took ~14 s)
    assert not (tmp_path / "o" / "frames.csv").exists()


def test_deploy_refuses_trajectories_that_are_not_degrees(tmp_path, capsys):
    t = np.arange(100) * 0.02
    rad = np.radians(45 + 20 * np.sin(2 * np.pi * t[:, None] + np.arange(8)))
    zero = np.zeros((100, 8))
    for name, cmd, msg in (("rad.npz", rad, "look like radians"), ("zero.npz", zero, "end of its range")):
        p = tmp_path / name
        np.savez(p, commands=cmd, control_dt=0.02)
        rc, err = _run(capsys, ["deploy", str(p), "--dry-run", "--seconds", "0.1", "--out", str(tmp_path / "o"),
                                "--no-keys"])
        assert rc == 2 and msg in err, err
        assert not (tmp_path / "o" / "frames.csv").exists()
    empty = tmp_path / "e.csv"
    empty.write_text("")
    rc, err = _run(capsys, ["deploy", str(empty), "--dry-run", "--out", str(tmp_path / "o"), "--no-keys"])
    assert rc == 2 and "is empty (0 bytes)" in err


def test_plausible_commands_and_load_spikes_directly(tmp_path):
    ok = 45 + 10 * np.sin(np.linspace(0, 6, 50))[:, None] * np.ones(8)
    np.testing.assert_array_equal(plausible_commands(ok, "x", need_motion=True), ok)
    plausible_commands(np.full((5, 8), 45.0), "a pose")  # holding a pose is fine without need_motion
    with pytest.raises(ValueError, match="no rhythm"):
        plausible_commands(np.full((5, 8), 45.0), "a pose", need_motion=True)
    with pytest.raises(ValueError, match="row 1, servo 2"):
        bad = ok.copy()
        bad[1, 2] = np.nan
        plausible_commands(bad, "x")
    p = _spikes(tmp_path, neurons=np.array([0, 3, 3]), times=np.array([1.0, 2.5, 30.0]))
    n, t = load_spikes(p, 10)
    assert n.dtype == np.int64 and n.tolist() == [0, 3, 3] and t.tolist() == [1.0, 2.5, 30.0]


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_signals_stop_a_real_deploy_as_ctrl_c_does(tmp_path, sig):
    """A deploy process (walk gait to the firmware stand-in) gets the signal while streaming: it sends STOP,
    which the board acknowledges, flushes frames.csv and writes deploy.json, as on Ctrl-C."""
    import json
    import signal
    import subprocess
    import sys

    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "cpgjax.cli.main", "deploy", "walk", "--simulate", "--no-keys",
                          "--no-render", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 60
        line = ""
        while "connected to" not in line and time.monotonic() < t_end:
            line = p.stderr.readline()
            assert line or p.poll() is None, "deploy exited before streaming"
        time.sleep(1.0)  # stream ~50 frames
        p.send_signal(getattr(signal, sig))
        stdout, stderr = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr
    assert f"{sig}: sending STOP" in stderr and "STOP acknowledged" in stderr
    summ = json.loads((out / "deploy.json").read_text())
    assert summ["stream"]["stopped_by"] == sig and summ["stream"]["sent"] > 20
    rows = (out / "frames.csv").read_text().splitlines()
    assert rows[0] == "t_s,dir,type,seq,info" and sum(",tx,SET_ANGLES," in r for r in rows) > 20
    assert any(",tx,STOP," in r for r in rows)


def test_a_port_that_fails_to_open_leaves_no_log(tmp_path, capsys):
    rc, err = _run(capsys, ["deploy", "walk", "--port", str(tmp_path / "ttyNOPE"), "--seconds", "1", "--no-keys",
                            "--out", str(tmp_path / "o")])
    assert rc == 3 and "cannot open serial port" in err
    assert not (tmp_path / "o" / "frames.csv").exists()


@pytest.mark.parametrize("args, msg", [
    (["--cpg", "--gait", "trot"], "--gait set(s) the built-in gait, which --cpg does not play"),
    (["--cpg", "--period", "1.2"], "--period set(s) the built-in gait, which --cpg does not play"),
    (["--spikes", "S", "--gait", "walk"], "--gait set(s) the built-in gait, which --spikes does not play"),
    (["--spikes", "S", "--period", "2"], "--period set(s) the built-in gait, which --spikes does not play"),
    (["--spikes", "S", "--switch-at", "1"], "--switch-at with --spikes"),
    (["--weights", "W"], "--weights need(s) --cpg"),
    (["--tonic", "300"], "--tonic need(s) --cpg"),
    (["--tonic2", "300", "--switch-at", "1"], "--tonic2 need(s) --cpg"),
    (["--cpg", "--tonic2", "300"], "--tonic2 needs --switch-at"),
])
def test_preview_refuses_flags_its_mode_would_ignore(tmp_path, capsys, args, msg):
    """Every flag the chosen mode would not use is refused (exit 2, naming the flag and the mode), before
    anything is simulated or rendered."""
    spikes = _spikes(tmp_path, neurons=np.arange(100) % 200, times=np.linspace(10, 3900, 100))
    args = [spikes if x == "S" else str(tmp_path) if x == "W" else x for x in args]
    out = tmp_path / "o"
    t0 = time.perf_counter()
    rc, err = _run(capsys, ["preview", "--out", str(out), "--seconds", "4"] + args)
    assert rc == 2 and msg in err and "Traceback" not in err, err
    assert time.perf_counter() - t0 < 5.0
    assert not out.exists() or not os.listdir(out)


@pytest.mark.parametrize("args, msg", [
    (["cpg", "--period", "1.2"], "--period applies to gait sources only; SOURCE 'cpg' is a cpg source"),
    (["TRAJ", "--period", "1.2"], "--period applies to gait sources only"),
    (["walk", "--x64"], "--x64 applies to cpg sources only; SOURCE 'walk' is a gait source"),
    (["walk", "--tonic", "300"], "--tonic applies to cpg sources only"),
    (["TRAJ", "--tonic", "300"], "--tonic applies to cpg sources only"),
    (["walk", "--weights", "W"], "--weights applies to cpg sources only"),
    (["walk", "--pfn-size", "100"], "--pfn-size applies to cpg sources only"),
    (["walk", "--readout", "constructed"], "--readout applies to cpg sources only"),
    (["walk", "--once"], "--once applies to trajectory sources only"),
    (["cpg", "--once"], "--once applies to trajectory sources only"),
    (["cpg", "--readout-gait", "trot"], "--readout-gait chooses the gait of the constructed readout"),
    (["cpg", "--readout", "constructed", "--weights", "W"], "--readout constructed chooses its own"),
    (["cpg", "--readout", "learned", "--weights", "W"], "--readout learned chooses its own"),
])
def test_deploy_refuses_flags_its_source_would_ignore(tmp_path, capsys, args, msg):
    traj = tmp_path / "t.npz"
    np.savez(traj, commands=np.full((10, 8), 45.0), control_dt=0.02)
    args = [str(traj) if x == "TRAJ" else str(tmp_path) if x == "W" else x for x in args]
    t0 = time.perf_counter()
    rc, err = _run(capsys, ["deploy"] + args + ["--dry-run", "--out", str(tmp_path / "o"), "--no-keys"])
    assert rc == 2 and msg in err and "Traceback" not in err, err
    assert time.perf_counter() - t0 < 5.0
    assert not (tmp_path / "o" / "frames.csv").exists()


def test_make_source_refuses_constructed_readout_with_weights(tmp_path):
    """The library call refuses the same contradiction: it used to load the learned CPG from the folder."""
    from cpgjax.live.deploy import make_source

    with pytest.raises(ValueError, match="readout 'constructed' chooses its own"):
        make_source("cpg", readout="constructed", weights=str(tmp_path), out=None)
