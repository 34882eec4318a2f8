"""cpgjax train / eval / plot on a tiny config, Ctrl-C and --resume, bad input; the trainer benchmarks at a
tiny size (they are run in full by hand, see benchmarks/README.md)."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cpgjax.learn import targets as T
from cpgjax.cli.main import main
from conftest import require_nest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = """
[cpg]
phase_durations = [300.0, 300.0]
pfn_size = 200
pfn_indegree = 100
[train]
epochs = {epochs}
train_cycles = 3
start = "{start}"
[rule]
tau_d = 8.0
tau_l = 8.0
"""


def write(tmp_path, epochs=4, start="drawn"):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY.format(epochs=epochs, start=start))
    tg = T.random_targets(2, 590.0, seed=0, pool_sizes=[3, 5])
    tp = str(tmp_path / "targets.csv")
    T.save(tp, tg)
    return str(cfg), tp


def test_train_eval_plot(tmp_path, capsys):
    cfg, tp = write(tmp_path)
    out = str(tmp_path / "run")
    assert main(["train", "--targets", tp, "--out", out, "--config", cfg]) == 0
    z = np.load(os.path.join(out, "weights.npz"))
    assert z["W"].dtype == np.float32 and z["W"].shape == (2, 400, 5) and z["n_motor"].tolist() == [3, 5]
    info = json.load(open(os.path.join(out, "train.json")))
    assert info["epochs_run"] == 4 and len(info["history"]["mean_shift_ms"]) == 4
    assert main(["eval", out, "--cycles", "1-2"]) == 0
    ev = json.load(open(os.path.join(out, "eval.json")))
    assert ev["n_targets"] == 2 and ev["judged_cycles"] == [1, 2] and 0 <= ev["share_neurons_right"] <= 1
    assert "mean shift ms" in capsys.readouterr().out
    assert main(["plot", out]) == 0
    for f in ("training.png", "fig4_speed.png"):
        assert os.path.getsize(os.path.join(out, f)) > 5000
    assert any(f.startswith("fig3_target") for f in os.listdir(out))


def test_per_target_instances_are_exported_and_judged_on_their_own_network(tmp_path):
    """--instances per-target: target b trains on the CPG of seed b; the export says so, and eval judges each
    pool on its own instance (as evaluating it alone on that network does)."""
    from cpgjax.learn.checkpoint import load_export
    from cpgjax.learn.evaluate import evaluate

    cfg, tp = write(tmp_path, epochs=2)
    out = str(tmp_path / "inst")
    assert main(["train", "--targets", tp, "--out", out, "--config", cfg, "--instances", "per-target"]) == 0
    ex = load_export(out)
    assert ex.instance_seed.tolist() == [0, 1]
    assert main(["eval", out, "--cycles", "1-2"]) == 0
    ev = json.load(open(os.path.join(out, "eval.json")))
    assert [r["instance_seed"] for r in ev["per_target"]] == [0, 1]
    tg = T.load(os.path.join(out, "targets.npz"))
    for b in range(2):
        alone = evaluate(ex.cpg_config.replace(seed=b), tg.select([b]), ex.W[b:b + 1], cycles=[1, 2])
        spikes = np.load(os.path.join(out, "eval_spikes.npz"))
        np.testing.assert_array_equal(spikes[f"times_{b}"], alone.spikes[0][1])
        np.testing.assert_array_equal(spikes[f"onsets_{b}"], alone.target_onsets[0])
    # the instances differ (their PFNs; the rhythm generator is the same): with weights strong enough to fire
    # (two epochs leave the pools silent), pool 1 judged on instance 1 spikes otherwise than on instance 0
    W = np.abs(ex.W) * 4
    both = evaluate(ex.cpg_config, tg, W, cycles=[1, 2], instance_seeds=[0, 1])
    on0 = evaluate(ex.cpg_config.replace(seed=0), tg.select([1]), W[1:2], cycles=[1, 2])
    on1 = evaluate(ex.cpg_config.replace(seed=1), tg.select([1]), W[1:2], cycles=[1, 2])
    t1 = both.spikes[1][1]
    assert t1.size > 10 and np.array_equal(t1, on1.spikes[0][1])
    assert not (t1.size == on0.spikes[0][1].size and np.array_equal(t1, on0.spikes[0][1]))
    with pytest.raises(SystemExit):  # argparse names the allowed choices
        main(["train", "--targets", tp, "--out", out, "--config", cfg, "--instances", "each"])


@pytest.mark.parametrize("toml, msg", [
    ("[cpg]\npfn_sise = 3\n", r"\[cpg\] has no field 'pfn_sise'"),
    ("[train]\nepochs = -1\n", r"TrainConfig.epochs = -1: expected an integer >= 1"),
    ("[rule]\ntau_d = 0\n", r"ReSuMe.tau_d = 0 ms must be > 0"),
    ("[other]\n", r"unknown table\(s\) \['other'\]"),
    ("not toml = = 1", "not valid TOML"),
])
def test_bad_config_is_a_usage_error(tmp_path, capsys, toml, msg):
    p = tmp_path / "bad.toml"
    p.write_text(toml)
    assert main(["train", "--random", "1", "--out", str(tmp_path / "o"), "--config", str(p)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err or "TrainConfig" in err or "ReSuMe" in err
    import re

    assert re.search(msg, err), err


def test_bad_targets_are_a_usage_error(tmp_path, capsys):
    p = tmp_path / "t.json"
    p.write_text(json.dumps({"n_motor": [2], "target": [0], "neuron": [5], "time_ms": [10.0]}))
    assert main(["train", "--targets", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "neuron 5 is outside target 0's pool [0, 2)" in capsys.readouterr().err


def test_flags_that_would_have_no_effect_are_refused(tmp_path, capsys):
    """--seed with --targets (it seeds only --random targets) and --resume with no checkpoint to continue from
    (it used to train from scratch silently) exit 2 naming the flag; nothing is written."""
    cfg, tp = write(tmp_path)
    out = str(tmp_path / "run")
    assert main(["train", "--targets", tp, "--out", out, "--config", cfg, "--seed", "3"]) == 2
    assert "--seed 3" in capsys.readouterr().err
    assert main(["train", "--targets", tp, "--out", out, "--config", cfg, "--resume"]) == 2
    assert "holds no checkpoint" in capsys.readouterr().err
    assert not os.path.exists(os.path.join(out, "weights.npz"))


def test_ctrl_c_writes_a_checkpoint_and_resume_continues(tmp_path):
    cfg, tp = write(tmp_path, epochs=100000)
    out = str(tmp_path / "run")
    cmd = [sys.executable, "-m", "cpgjax.cli.main", "train", "--targets", tp, "--out", out, "--config", cfg,
           "--checkpoint-every", "1000"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ck = os.path.join(out, "checkpoints")
    deadline = time.time() + 300
    while time.time() < deadline and not os.path.exists(os.path.join(out, "targets.npz")):
        time.sleep(0.5)
    time.sleep(8)  # well into training
    proc.send_signal(signal.SIGINT)
    so, se = proc.communicate(timeout=300)
    assert proc.returncode == 130, se[-2000:]
    assert "interrupted: checkpoint written" in so
    steps = [int(d) for d in os.listdir(ck) if d.isdigit()]
    assert steps and max(steps) > 0  # the interrupt saved an epoch that is not a multiple of 1000
    done = max(steps)
    cfg2 = tmp_path / "more.toml"
    cfg2.write_text(TINY.format(epochs=100000, start="drawn"))
    r = subprocess.run(cmd + ["--resume"], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, CPGJAX_TEST_STOP_AFTER="2"))
    assert r.returncode == 0, r.stderr[-2000:]
    info = json.load(open(os.path.join(out, "train.json")))
    assert info["resumed_from"] == done and info["epochs_run"] == done + 2


@pytest.mark.parametrize("script, args", [
    ("random_targets.py", ["--tiny", "--preset", "drawn"]),
    ("random_targets.py", ["--tiny", "--train", "{'rule': {'tau_d': 4.0, 'tau_l': 4.0}}"]),
    ("speed_modulation.py", ["--tiny", "--preset", "drawn"]),
    ("speed_modulation.py", ["--tiny"]),
    ("levers.py", ["tiny", "{'hold_ms': 0.5}", "--tiny", "--full"]),
    ("vs_nest.py", ["--quick", "--rounds", "1", "--batches", "1,4", "--pool", "5", "--epochs-per-round", "1"]),
    ("vs_nest.py", ["--quick", "--rounds", "1", "--batches", "1,4", "--pool", "5", "--epochs-per-round", "1",
                    "--settings", "recommended"]),
])
def test_benchmarks_run_at_tiny_size(script, args):
    """Each benchmark at a tiny size, and what its figures must satisfy (not only that the keys exist)."""
    if script == "vs_nest.py":
        require_nest()
    r = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", script)] + args, cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout[r.stdout.index("{"):])
    if script == "random_targets.py" and "drawn" not in args:
        # the recommended start: a constructed readout, every neuron's count right from the first judged cycle
        assert out["n_targets"] == 3 and out["judged_cycles"] == [6] and out["train_config"]["start"] == "constructed"
        assert out["share_neurons_right"] == 1.0 and out["share_learned"] == 1.0 and out["missed_rate"] == 0.0
        assert out["epochs_run"] <= 3 and out["extra_rate"] == 0.0
        assert out["train_config"]["rule"]["tau_d"] == 4.0 == out["train_config"]["rule"]["tau_l"]  # --train's rule
        assert 0.0 <= out["construction"]["aim_error"]["share_within_1ms"] <= 1.0  # the construction's own record
        mem = out["memory"]  # the epoch programs' bytes per target, over every bucket
        assert mem["targets"] >= 3 and mem["argument_bytes_per_target"] >= mem["weights_bytes_per_target"] > 0
    elif script == "random_targets.py":
        assert out["n_targets"] == 3 and out["epochs_run"] == 3 and out["judged_cycles"] == [6]
        # 3 epochs on a tiny PFN: no motor spike yet; the accounting must say so consistently
        assert out["missed_rate"] == 1.0 and out["share_neurons_right"] == 0.0 and out["share_learned"] == 0.0
        assert out["mean_shift_ms"] is None and 0.0 < out["pfn_coverage_1ms"] < out["pfn_coverage_5ms"] <= 1.0
        assert out["construction"] is None  # drawn weights: nothing constructed
        assert 0.0 <= out["share_learned_cycles_1_3"] <= 1.0
    elif script == "speed_modulation.py":
        rates = sorted(out["rates"], key=float)
        periods = [out["rates"][r]["period_ms"] for r in rates]
        assert all(b < a for a, b in zip(periods, periods[1:])), periods  # a faster drive, a shorter cycle
        assert out["rates"][min(rates, key=lambda r: abs(float(r) - 250))]["share_survives"] == 1.0  # itself
        tr = out["training"]  # the training folder's history, summarised (3 epochs: one block each)
        assert tr["epochs_run"] == 3 and len(tr["stopped_epoch"]) == 2 and len(tr["share_neurons_right_by_tenth"]) == 3
        if "drawn" in args:
            assert out["construction"] is None and out["cpg_changes"]["train.start"] == "drawn"
        else:  # constructed at the tiny run's one calibration rate; every neuron keeps its count at 500 Hz there
            assert out["construction"]["calibration_rates_hz"] == [500.0] and "train.start" not in out["cpg_changes"]
            assert out["rates"]["500"]["neurons_same_count_worst_cycle"] == 1.0
    elif script == "levers.py":
        assert 0.0 <= out["full_learned"] <= 1.0
    else:
        assert out["settings"] == args[-1] if "--settings" in args else out["settings"] == "plain"
        assert out["simulations_per_epoch"] == (2 if "--settings" in args else 1)
        for B in (1, 4):
            e = out[f"end_to_end_b{B}"]
            assert out[f"ratio_b{B}"] > 0 and e["nest_s"] > 0 and e["cpgjax_s"] > 0
            assert e["ratio_range"][0] <= e["ratio"] <= e["ratio_range"][1]
            assert abs(e["ratio"] - e["nest_s"] / e["cpgjax_s"]) < 1e-6 * e["ratio"]  # one round: the same run
        # the fixed costs are in: the job costs more than its epochs alone
        assert out["end_to_end_b1"]["cpgjax_s"] > out["job_epochs"] * out["cpgjax_s_per_target_epoch_b1"]


def test_construct_builds_a_readout_that_eval_judges(tmp_path, capsys):
    """``cpgjax train --construct RATES``: a tuned constructed readout calibrated at those rates, no epoch run
    (one synapse per desired spike, weights in the tuning range, every other weight 0), recorded in train.json
    and judged by ``cpgjax eval``; with ``--epochs`` the rule then tunes those synapses only; bad rates and
    per-target instances are usage errors naming the flag."""
    from cpgjax.learn.readout import TUNE_PA, WEIGHT_PA

    cfg, tp = write(tmp_path)
    out = str(tmp_path / "built")
    assert main(["train", "--targets", tp, "--out", out, "--config", cfg, "--construct", "400"]) == 0
    z = np.load(os.path.join(out, "weights.npz"))
    W, n_spikes = z["W"], np.bincount(T.load(tp).target, minlength=2)
    nz = W[W != 0]
    assert [int((W[b] != 0).sum()) for b in range(2)] == n_spikes.tolist()
    assert np.all((nz >= TUNE_PA[0]) & (nz <= TUNE_PA[1]) | (nz == WEIGHT_PA))
    info = json.load(open(os.path.join(out, "train.json")))
    assert info["epochs_run"] == 0 and info["construction"]["calibration_rates_hz"] == [400.0]
    assert info["construction"]["tune_latency"] and info["train_config"]["support_only"]
    assert main(["eval", out, "--cycles", "1-2"]) == 0
    assert json.load(open(os.path.join(out, "eval.json")))["share_neurons_right"] >= 0.9
    out2 = str(tmp_path / "tuned")
    assert main(["train", "--targets", tp, "--out", out2, "--config", cfg, "--construct", "400", "--epochs", "2"]) == 0
    W2 = np.load(os.path.join(out2, "weights.npz"))["W"]
    assert np.all(W2[W == 0] == 0) and json.load(open(os.path.join(out2, "train.json")))["epochs_run"] >= 1
    capsys.readouterr()
    assert main(["train", "--targets", tp, "--out", str(tmp_path / "x"), "--config", cfg, "--construct", "fast"]) == 2
    assert "--construct 'fast'" in capsys.readouterr().err
    assert main(["train", "--targets", tp, "--out", str(tmp_path / "y"), "--config", cfg, "--construct", "-3"]) == 2
    assert "construct_hz" in capsys.readouterr().err
    assert main(["train", "--targets", tp, "--out", str(tmp_path / "z"), "--config", cfg, "--construct", "400",
                 "--instances", "per-target"]) == 2
    assert "--instances per-target" in capsys.readouterr().err
    assert main(["train", "--targets", tp, "--out", str(tmp_path / "w"), "--config", cfg, "--construct", "400",
                 "--start", "drawn"]) == 2
    assert "--start drawn" in capsys.readouterr().err
    # the recommended settings start constructed: on per-target instances that is a usage error naming the way out
    cfg_c, _ = write(tmp_path, start="constructed")
    assert main(["train", "--targets", tp, "--out", str(tmp_path / "v"), "--config", cfg_c,
                 "--instances", "per-target"]) == 2
    assert "--start drawn" in capsys.readouterr().err
