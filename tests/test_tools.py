"""The benchmark script at a tiny size, and the ``cpgjax`` command."""
import json
import os
import sys

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_simulate_benchmark_tiny():
    pytest.importorskip("nest")
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import simulate

    out = simulate.main(["--tiny"])
    for k in ("nest_1thread_s", "nest_2threads_s", "cpgjax_f32_s", "cpgjax_f64_s", "ratio_vs_nest_2threads"):
        assert out[k] > 0, k
    assert out["cpgjax_spikes_f64"] == out["nest_spikes"]  # same network, same spikes


def test_cli_run_writes_raster_and_summary(tmp_path):
    from cpgjax.cli import main

    assert main(["run", "--t-sim", "1200", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["neurons"] > 4000 and s["spikes"] > 1000
    assert (tmp_path / "raster.png").stat().st_size > 10_000
    assert main(["run", "--t-sim", "-5", "--out", str(tmp_path)]) == 2


def test_deploy_benchmark_tiny():
    import sys
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import deploy

    out = deploy.main(["--tiny"])
    s = out["stream_walk_emulator"]
    assert s["sent"] == 50 and s["lost"] == 0 and out["live_cpg"]["100"]["rtf_median"] > 0
    assert out["stream_live_cpg_100_emulator"]["lost"] == 0
