"""Checkpoints (orbax) and the weight export: round trips, corruption, mismatch, SIGKILL."""
import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from cpgjax import Simulator, build_cpg
from cpgjax.learn import targets as T
from cpgjax.learn.checkpoint import CheckpointError, Checkpointer, export_weights, load_export, load_weights
from cpgjax.learn.train import fit, init_state, prepare

from test_train import TEST_CPG, TEST_TRAIN

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))



def _restore(ck, problem):
    return ck.restore(problem, lambda: init_state(problem))

@pytest.fixture(scope="module")
def problem():
    t = T.random_targets(3, 590.0, seed=5, pool_sizes=[3, 6, 8])
    return prepare(TEST_CPG, TEST_TRAIN.replace(epochs=6), t)


@pytest.fixture(scope="module")
def trained(problem, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("ck"))
    res = fit(problem, out_dir=out, checkpoint_every=2, progress=False)
    return out, res.trainer


def test_round_trip_restores_the_state(problem, trained):
    out, tr = trained
    ck = Checkpointer(os.path.join(out, "checkpoints"))
    assert ck.latest_epoch() == 6
    st = _restore(ck, problem)
    assert st.epoch == 6 and st.history == tr.state.history
    import jax

    la, lb = jax.tree_util.tree_leaves(st.buckets), jax.tree_util.tree_leaves(tr.state.buckets)
    assert len(la) == len(lb) > 8
    for u, v in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))
    meta = ck.read_meta()
    assert meta["cpgjax_version"] and meta["cpg_config"]["pfn_size"] == TEST_CPG.pfn_size


def test_export_round_trips_bit_for_bit_in_the_row_order_the_network_uses(problem, trained, tmp_path):
    """The export holds the trained weights bit for bit (so a loaded CPG simulates exactly as the trained one:
    the engine is deterministic), in the row order ``build_cpg`` wires them: row k is PFN neuron k. The
    negative control: the same weights in another row order drive the pool differently."""
    out, tr = trained
    W = tr.weights()
    export_weights(str(tmp_path), TEST_CPG, W, problem.targets.n_motor)
    cfg, W2, n = load_weights(str(tmp_path))
    assert cfg == TEST_CPG and W2.dtype == np.float32 and W2.shape[1] == 800
    assert W2.tobytes() == np.asarray(W, np.float32).tobytes()
    b = 2
    cfg_b = cfg.replace(n_joints=1, neurons_per_joint=int(n[b]))
    cpg0 = build_cpg(cfg_b)
    assert np.array_equal(cpg0.motor_pre, np.arange(*cpg0.net.populations["pfn"]))  # row k: PFN neuron k
    spikes = []
    rng = np.random.default_rng(0)
    for weights in (W2[b, :, : n[b]], W2[b, rng.permutation(W2.shape[1]), : n[b]]):
        cpg = build_cpg(cfg_b, motor_weights=weights)
        res = Simulator(cpg.net, cpg.inputs(1300.0), record_spikes=["motor"]).run(1300.0)
        spikes.append((res.senders.tolist(), res.times.tolist()))
    assert len(spikes[0][0]) >= n[b]  # the loaded pool fires
    assert spikes[0] != spikes[1]


def _array_files(ckdir, epoch):
    d = os.path.join(ckdir, str(epoch), "arrays")
    files = [os.path.join(r, f) for r, _, fs in os.walk(d) for f in fs]
    return sorted(files, key=os.path.getsize)


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_damaged_checkpoint_is_refused(problem, trained, tmp_path, damage):
    import shutil

    out, _ = trained
    ck_dir = str(tmp_path / "checkpoints")
    shutil.copytree(os.path.join(out, "checkpoints"), ck_dir)
    victim = _array_files(ck_dir, 6)[-1]
    data = open(victim, "rb").read()
    if damage == "flip":
        i = len(data) // 2
        data = data[:i] + bytes([data[i] ^ 0xFF]) + bytes(b ^ 0x55 for b in data[i + 1: i + 64]) + data[i + 64:]
        open(victim, "wb").write(data)
    elif damage == "truncate":
        open(victim, "wb").write(data[: len(data) // 3])
    else:
        os.remove(victim)
    with pytest.raises(CheckpointError, match=r"checkpoints \(epoch 6\)|checkpoint 6"):
        _restore(Checkpointer(ck_dir), problem)


def test_mismatched_checkpoint_is_refused(problem, trained):
    out, _ = trained
    ck = Checkpointer(os.path.join(out, "checkpoints"))
    other = prepare(TEST_CPG.replace(seed=1), problem.train_config, problem.targets)
    with pytest.raises(CheckpointError, match=r"another network \(CPGConfig differs: seed: 0 saved vs 1 now"):
        _restore(ck, other)
    tgt = problem.targets._replace(time_ms=problem.targets.time_ms + 0.1)
    with pytest.raises(CheckpointError, match="other targets"):
        _restore(ck, problem._replace(targets=tgt))
    with pytest.raises(CheckpointError, match=r"other training settings .*learning_rate"):
        _restore(ck, problem._replace(train_config=problem.train_config.replace(learning_rate=3.0)))
    moved = problem._replace(seeds=np.array([0, 4]), instance_of=np.array([0, 0, 1]))  # one target elsewhere
    assert moved.instance_seeds.tolist() == [0, 0, 4]
    with pytest.raises(CheckpointError, match=r"other network instances \(instance seeds \[0, 0, 0\] saved vs "
                                              r"\[0, 0, 4\] now"):
        _restore(ck, moved)


def test_bad_exports_are_refused(tmp_path, problem, trained):
    with pytest.raises(CheckpointError, match="weights.npz: missing"):
        load_weights(str(tmp_path))
    out, tr = trained
    export_weights(str(tmp_path), TEST_CPG, tr.weights(), problem.targets.n_motor)
    z = dict(np.load(tmp_path / "weights.npz"))
    z["W"][0, 0, 0] += 1.0
    np.savez(tmp_path / "weights.npz", **z)
    with pytest.raises(CheckpointError, match="does not match the SHA-256"):
        load_weights(str(tmp_path))
    (tmp_path / "weights.npz").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="weights.npz: cannot be read"):
        load_weights(str(tmp_path))
    with pytest.raises(ValueError, match="expected"):
        export_weights(str(tmp_path), TEST_CPG, np.zeros((2, 5)), [1, 2])
    with pytest.raises(ValueError, match="instance_seeds has shape"):
        export_weights(str(tmp_path), TEST_CPG, tr.weights(), problem.targets.n_motor, instance_seeds=[1, 2])
    export_weights(str(tmp_path), TEST_CPG, tr.weights(), problem.targets.n_motor, instance_seeds=[3, 4, 5])
    assert load_export(str(tmp_path)).instance_seed.tolist() == [3, 4, 5]
    z = dict(np.load(tmp_path / "weights.npz"))
    z["instance_seed"][1] = 9  # a pool moved to another network: the digest catches it
    np.savez(tmp_path / "weights.npz", **z)
    with pytest.raises(CheckpointError, match="does not match the SHA-256"):
        load_export(str(tmp_path))
    z = dict(np.load(tmp_path / "weights.npz"))
    del z["instance_seed"]  # an export written before instance seeds existed: one shared instance
    np.savez(tmp_path / "weights.npz", **z)
    import json
    meta = json.load(open(tmp_path / "cpg_config.json"))
    del meta["weights_sha256"]
    json.dump(meta, open(tmp_path / "cpg_config.json", "w"))
    assert load_export(str(tmp_path)).instance_seed.tolist() == [TEST_CPG.seed] * 3


CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
    from test_train import TEST_CPG, TEST_TRAIN
    from cpgjax.learn import targets as T
    from cpgjax.learn.train import fit, prepare
    t = T.random_targets(3, 590.0, seed=5, pool_sizes=[3, 6, 8])
    p = prepare(TEST_CPG, TEST_TRAIN.replace(epochs=100000), t)
    fit(p, out_dir={out!r}, checkpoint_every={every}, resume=True, progress=False,
        on_epoch=lambda r: print("epoch", r["epoch"] + 1, flush=True))
""")


def test_sigkill_at_random_moments_loses_at_most_one_interval(tmp_path, problem):
    """Kill the training process with SIGKILL at random moments: every time the newest checkpoint restores,
    holds at least the last completed interval, and training resumes from it."""
    out = str(tmp_path / "run")
    every = 3
    rng = random.Random(0)
    code = CHILD.format(root=ROOT, tests=os.path.join(ROOT, "tests"), out=out, every=every)
    reached = []
    for kill in range(3):
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True)
        start = reached[-1][1] if reached else 0
        kill_at = start + rng.randint(1, 3 * every)  # a random epoch, then a random moment inside the next one
        last = 0
        deadline = time.time() + 240
        while time.time() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("epoch"):
                last = int(line.split()[1])
                if last >= kill_at:
                    time.sleep(rng.uniform(0.0, 0.2))  # land anywhere, a save included
                    break
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        ck = Checkpointer(os.path.join(out, "checkpoints"))
        latest = ck.latest_epoch() or 0
        assert last >= kill_at and latest >= (last // every) * every, (last, latest)
        st = _restore(ck, problem._replace(train_config=problem.train_config.replace(epochs=100000)))
        assert st.epoch == latest
        reached.append((last, latest))
    print("\n(last epoch printed, newest checkpoint) per kill:", reached)
    assert reached[-1][1] > reached[0][1] >= every  # each run resumed and went further
