"""The examples run, at a tiny size, and do what they say."""
import os
import runpy

from conftest import require_nest

ROOT = os.path.join(os.path.dirname(__file__), "..")


def _main(name):
    return runpy.run_path(os.path.join(ROOT, "examples", name))["main"]


def test_simulate_vs_nest_example():
    require_nest()
    out = _main("simulate_vs_nest.py")(["--tiny"])
    assert out["spikes"] > 1000 and out["identical_to_nest"]


def test_train_random_targets_example():
    s = _main("train_random_targets.py")(["--tiny"])
    assert s["n_targets"] == 2 and s["judged_cycles"] == [6, 7]
    assert s["share_neurons_right"] > 0.5 and 0.0 < s["mean_shift_ms"] < 25.0  # trained a little, on a tiny PFN


def test_learn_gait_and_preview_example(tmp_path):
    r = _main("learn_gait_and_preview.py")(["--tiny", "--out", str(tmp_path)])
    assert all(os.path.getsize(f) > 1000 for f in r["files"].values())
    assert not r["metrics"]["fell"]


def test_stream_to_standin_example():
    s = _main("stream_to_standin.py")(["--tiny"])
    assert s["sent"] == 50 and s["lost"] == 0 and s["servo_frames"] >= 45
