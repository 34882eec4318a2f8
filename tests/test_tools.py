"""The benchmark script at a tiny size, and the ``cpgjax`` command."""
import json
import os
import sys

import numpy as np
import pytest
from conftest import require_nest

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_simulate_benchmark_tiny():
    require_nest()
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import simulate

    out = simulate.main(["--tiny"])
    for k in ("nest_1thread_s", "nest_2threads_s", "cpgjax_f32_s", "cpgjax_f64_s", "ratio_vs_nest_2threads"):
        assert out[k] > 0, k
    assert out["cpgjax_spikes_f64"] == out["nest_spikes"]  # same network, same spikes
    assert out["spikes_differing_f64"] == 0  # the trains themselves: every spike at the same neuron and step


def test_scaling_benchmark_tiny_compares_spike_trains():
    """scaling.py --tiny: a random generator-driven network, float64 spike trains identical to NEST's, spike by
    spike; and spike_differences itself counts a moved spike twice (once missing, once extra)."""
    require_nest()
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import scaling
    from common import spike_differences

    (case,) = scaling.main(["--tiny"])
    assert case["nest_spikes"] > 100 and case["spikes_differing_f64"] == 0

    class R:
        senders, times = np.array([0, 1, 1]), np.array([1.0, 2.0, 3.0])

    assert spike_differences(R, (np.array([0, 1, 1]), np.array([1.0, 2.0, 3.0])), 0.1) == 0
    assert spike_differences(R, (np.array([0, 1, 1]), np.array([1.0, 2.0, 3.1])), 0.1) == 2
    assert spike_differences(R, (np.array([0, 1]), np.array([1.0, 2.0])), 0.1) == 1


def test_cli_run_writes_raster_and_summary(tmp_path):
    from cpgjax.cli.main import main

    assert main(["run", "--t-sim", "1200", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["neurons"] > 4000 and s["spikes"] > 1000
    assert (tmp_path / "raster.png").stat().st_size > 10_000
    assert main(["run", "--t-sim", "-5", "--out", str(tmp_path)]) == 2


@pytest.mark.parametrize("args, msg", [
    (["--t-sim", "nan"], "--t-sim must be a finite time"), (["--t-sim", "inf"], "--t-sim must be a finite time"),
    (["--t-sim", "10.05"], "not a multiple of the 0.1 ms grid"), (["--seed", "-1"], "--seed must be >= 0"),
    (["--tonic", "nan"], "--tonic must be a rate in (0, 10000] Hz"), (["--out", "FILE"], "is a file; expected a folder"),
    (["--rate", "nan"], "--tonic must be a rate in (0, 10000] Hz"),  # the flag's older name, the same check
])
def test_cli_run_refuses_bad_input_before_it_works(tmp_path, capsys, args, msg):
    """Each of these was once a traceback (nan, 10.05, seed -1) or failed after the whole simulation
    (--out naming a file); now exit code 2 at once, with a message naming the flag."""
    from cpgjax.cli.main import main

    (tmp_path / "FILE").write_text("x")
    args = [str(tmp_path / "FILE") if x == "FILE" else x for x in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "o")]
    assert main(["run"] + args) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_cli_version_help_and_defaults(capsys):
    from cpgjax import __version__
    from cpgjax.cli.main import main

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"cpgjax {__version__}"
    assert main([]) == 0  # no subcommand: the list of subcommands, nothing run
    out = capsys.readouterr().out
    assert "usage: cpgjax" in out and "demo" in out and "train" in out
    for cmd in ("run", "preview", "deploy", "train", "demo"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        assert "(default:" in capsys.readouterr().out


def test_deploy_benchmark_tiny():
    import sys
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import deploy

    out = deploy.main(["--tiny"])
    s = out["stream_walk_emulator"]
    assert s["sent"] == 50 and s["lost"] == 0 and out["live_cpg"]["100"]["rtf_median"] > 0
    assert out["stream_live_cpg_100_emulator"]["lost"] == 0
    fw = out["walking_cpg_firmware_simavr"]  # the shipped walking CPG, live, through the firmware on simavr
    if "skipped" in fw:
        assert not os.environ.get("CPGJAX_REQUIRE_FIRMWARE"), fw["skipped"]
        pytest.skip(fw["skipped"])
    assert fw["sent"] == 100 and fw["lost"] == 0 and fw["nacked"] == 0
    assert fw["pulses_compared"] > 400 and fw["follow_error_deg_median"] < 0.2
    assert fw["pulses_over_1deg"] == 0  # the frame lock: no frame races a servo frame's update (a slew step off)
    assert fw["tonic_after_hz"] > 1.9 * fw["tonic_before_hz"] and fw["window_after_ms"] < 15.0


def test_rhythm_warnings_name_a_broken_rhythm():
    """cpgjax run --tonic 5000 broke the rhythm without a word (phases overlapping by 114 ms, measured with the
    default CPG); the warnings come from the run's summary."""
    from cpgjax import CPGConfig
    from cpgjax.cli.main import rhythm_warnings

    cfg = CPGConfig()
    ok = {"n_cycles": 3, "phases_in_order": True, "max_overlap_ms": 0.0, "tonic_hz": 250.0}
    assert rhythm_warnings(ok, cfg) == []
    broken = dict(ok, phases_in_order=False, max_overlap_ms=114.2, tonic_hz=5000.0)
    w = rhythm_warnings(broken, cfg)
    assert len(w) == 2 and "not follow each other in order" in w[0] and "overlap by 114 ms" in w[1]
    assert "no complete cycle at 150.0 Hz" in rhythm_warnings(dict(ok, n_cycles=0, tonic_hz=150.0), cfg)[0]
    from cpgjax.cli.main import rate_warning

    assert rate_warning(250.0) is None and rate_warning(600.0) is None
    assert "outside 200-600 Hz" in rate_warning(5000.0) and "outside" in rate_warning(150.0)


def test_outputs_are_not_silently_overwritten(tmp_path, capsys):
    """A second run into the same --out refuses (exit 2, naming the files) unless --force."""
    from cpgjax.cli.main import main

    (tmp_path / "summary.json").write_text("{}")
    assert main(["run", "--t-sim", "100", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "already holds the results of an earlier run (summary.json)" in err and "--force" in err
    assert (tmp_path / "summary.json").read_text() == "{}"
    (tmp_path / "preview.gif").write_text("x")
    assert main(["preview", "--seconds", "1", "--out", str(tmp_path)]) == 2
    assert "preview.gif" in capsys.readouterr().err
    (tmp_path / "frames.csv").write_text("x")
    assert main(["deploy", "walk", "--dry-run", "--seconds", "0.1", "--no-keys", "--out", str(tmp_path)]) == 2
    assert "frames.csv" in capsys.readouterr().err
    assert main(["deploy", "walk", "--dry-run", "--seconds", "0.1", "--no-keys", "--out", str(tmp_path), "--force"]) == 0
    assert (tmp_path / "frames.csv").read_text().startswith("t_s,dir")
    (tmp_path / "weights.npz").write_text("x")
    for cmd in (["train", "--random", "1"], ["demo"]):
        assert main(cmd + ["--out", str(tmp_path)]) == 2
        assert "weights.npz" in capsys.readouterr().err


def test_self_sustaining_benchmark_tiny():
    """self_sustaining.py --tiny: cut at 1.5 s, stop at 3 s. The self-sustaining preset runs on at its own
    period (the 1034 ms of results/self_sustaining.json) until the stop input; the default falls silent within
    50 ms of the cut; the stop input ends the self-sustaining rhythm within 50 ms."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import self_sustaining

    out = self_sustaining.main(["--tiny"])
    ss, df = out["self_sustaining"], out["default"]
    assert ss["after_cut"]["250.0"]["runs_on_ms"] > 2400  # to the end of the 4 s run
    assert all(abs(p - 1034.0) < 5 for p in ss["after_cut"]["250.0"]["periods_after_cut_ms"][1:])
    assert df["after_cut"]["250.0"]["runs_on_ms"] < 50
    assert -5 < ss["last_npg_spike_with_stop_ms"] - 3000.0 < 50  # ends at the stop (full run: 6001.1 for 6000)
    assert abs(ss["period_ms_drive_on"]["250.0"] - 788.1) < 5 and abs(df["period_ms_drive_on"]["250.0"] - 1000.0) < 5


def test_raster_draws_at_most_max_pfn_pfn_rows(tmp_path, monkeypatch):
    """``raster(max_pfn=)`` is honoured: the PFN and IN panels draw at most that many distinct neurons, spread
    over the whole population (every k-th); a bad value is refused."""
    import matplotlib.axes

    from cpgjax import CPGConfig, Simulator, build_cpg
    from cpgjax.cpg.plots import raster

    cpg = build_cpg(CPGConfig(pfn_size=50))  # 4 phases x 50 = 200 PFN neurons
    res = Simulator(cpg.net, cpg.inputs(1200.0)).run(1200.0)
    drawn = []
    real_plot = matplotlib.axes.Axes.plot

    def spy(self, x, y, *a, **k):
        drawn.append(np.asarray(y))
        return real_plot(self, x, y, *a, **k)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", spy)
    for max_pfn, want in ((4000, 200), (30, 29)):
        drawn.clear()
        raster(res, cpg, str(tmp_path / f"r{max_pfn}.png"), max_pfn=max_pfn)
        pfn_rows = np.unique(drawn[1])  # panels: NPG, PFN, IN
        assert len(pfn_rows) <= max(max_pfn, 1) and len(pfn_rows) >= min(want, 200) * 0.8, (max_pfn, len(pfn_rows))
        assert pfn_rows.max() >= 150  # spread over every phase, not the first neurons only
    with pytest.raises(ValueError, match="max_pfn 0"):
        raster(res, cpg, str(tmp_path / "bad.png"), max_pfn=0)


def test_removed_parameters_are_refused_not_ignored():
    """Parameters that did nothing are gone, so passing one fails loudly instead of being ignored."""
    import inspect

    from cpgjax import CPG
    from cpgjax.learn.evaluate import Evaluation
    from cpgjax.sim.interop import to_nest

    assert "key" not in inspect.signature(CPG.inputs).parameters
    assert "t_sim" not in inspect.signature(to_nest).parameters
    assert "tol_ms" not in inspect.signature(Evaluation.summary).parameters


def test_gpu_benchmark_tiny_runs_on_the_cpu():
    """benchmarks/gpu.py --tiny: the prepared GPU run works on any device; its float64 check against the CPU
    finds the same spikes (0 differing) and the trainer's figures are per target-epoch."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import gpu

    out = gpu.main(["--tiny"])
    assert [t["settings"] for t in out["trainer"]] == ["recommended", "plain"]
    for t in out["trainer"]:
        assert t["B"] == 4 and t["epoch_s"] > 0 and abs(t["s_per_target_epoch"] * 4 - t["epoch_s"]) < 1e-12
    assert len(out["engine"]) == 1
    for e in out["engine"]:
        assert e["f64_spikes"] > 0 and e["f64_spikes_differing_from_cpu"] == 0


def test_epoch_profile_benchmark_tiny():
    """epoch_profile.py --tiny: the epoch against the bare scan, round by round; the profile's kinds add up to the
    device time it traced, and the motor loop is there as one kernel (the trainer's loop is hoisted)."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import epoch_profile

    out = epoch_profile.main(["--tiny", "--settings", "plain"])
    (case,) = out["cases"]
    assert len(case["rounds"]) == 2 and all(r["ratio"] > 0 for r in case["rounds"])
    prof = case["profile"]
    kinds = prof["device_s_per_target_epoch"]
    assert sum(kinds.values()) == pytest.approx(prof["total_device_s_per_target_epoch"])
    assert kinds["motor loop (one kernel)"] > 0.2 * prof["total_device_s_per_target_epoch"]
    assert case["memory"]["argument_bytes_per_target"] >= case["memory"]["weights_bytes_per_target"]


def test_end_to_end_runs_a_commit_from_a_clean_worktree_and_takes_the_ratio_per_round():
    """end_to_end.py: a commit's own random_targets.py from a fresh worktree (removed after); the speed-up is the
    old process's wall time over the new one's, per round, median and range."""
    import subprocess

    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import end_to_end

    before = subprocess.run(["git", "worktree", "list"], cwd=ROOT, capture_output=True, text=True).stdout
    r = end_to_end.run_at("HEAD", ["--help"], None)
    assert r["process_wall_s"] > 0 and r["results"] == {}
    assert subprocess.run(["git", "worktree", "list"], cwd=ROOT, capture_output=True, text=True).stdout == before
    rows = [{"old": {"process_wall_s": o}, "new": {"process_wall_s": n}} for o, n in ((300, 100), (200, 100), (500, 100))]
    assert end_to_end.speedup(rows) == {"speedup_median": 3.0, "speedup_range": [2.0, 5.0]}
    with pytest.raises(SystemExit, match="rounds 0"):
        end_to_end.main(["--rounds", "0"])
