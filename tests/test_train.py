"""The batch trainer: vmap equals a loop, one compilation, resume equals an uninterrupted run, a small
target learned in the full network, sharding over devices."""
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jax

from cpgjax import CPGConfig
from cpgjax.learn import targets as T
from cpgjax.learn.evaluate import evaluate
from cpgjax.learn.resume import ReSuMe
from cpgjax.learn.train import TrainConfig, Trainer, fit, prepare

TEST_CPG = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=400, pfn_indegree=200, w_drive=(200.0, 1100.0),
                     n_joints=1, neurons_per_joint=10)
# the recommended rule and optimiser (cpgjax.learn.presets.recommended) on a small 2-phase CPG, whose regular
# drive settles into a two-cycle orbit from cycle 3 on (periods 618.0 / 614.0 ms): trained on cycles 3-6
TEST_TRAIN = TrainConfig(rule=ReSuMe(a_when="count_wrong", tau_d=8.0, tau_l=8.0), optimizer="sgd",
                         learning_rate=1.0, motor_state="carry", skip_cycles=3, train_cycles=4, neuron_freeze=8,
                         epochs=12)


@pytest.fixture(scope="module")
def upstream64():
    return prepare(TEST_CPG, TEST_TRAIN.replace(x64=True), n_random=1).upstreams


@pytest.fixture(scope="module")
def targets3():
    return T.random_targets(3, 590.0, seed=2, pool_sizes=[4, 7, 10], spikes_per_neuron=(1, 3))


def weights_after(tc, targets, ups, epochs):
    p = prepare(TEST_CPG, tc, targets, upstreams=ups)
    tr = Trainer(p)
    for _ in range(epochs):
        tr.step()
    return tr


def test_vmapped_training_equals_loop_over_targets(upstream64, targets3):
    tc = TEST_TRAIN.replace(x64=True)
    batched = weights_after(tc, targets3, upstream64, 6).weights()
    assert batched.shape[0] == 3
    moved = 0
    for b in range(3):
        alone = weights_after(tc, targets3.select([b]), upstream64, 6).weights()[0]
        n = int(targets3.n_motor[b])
        np.testing.assert_allclose(batched[b, :, :n], alone[:, :n], rtol=0, atol=1e-4)  # float32 export
        moved += int(np.sum(batched[b, :, :n] != prepare(TEST_CPG, tc, targets3, upstreams=upstream64).init_weights[0](n)))
    assert moved > 1000  # training changed the weights


def test_training_step_compiles_once(upstream64, targets3):
    from cpgjax.learn.train import epoch_fn

    tr = weights_after(TEST_TRAIN.replace(x64=True), targets3, upstream64, 1)
    n = epoch_fn()._cache_size()
    assert n >= 1
    for _ in range(5):
        tr.step()
    assert epoch_fn()._cache_size() == n


def test_resume_equals_uninterrupted_run(tmp_path, upstream64, targets3):
    tc = TEST_TRAIN.replace(x64=True, epochs=8)
    p = prepare(TEST_CPG, tc, targets3, upstreams=upstream64)
    full = fit(p, progress=False).trainer
    out = str(tmp_path / "run")
    first = fit(p, out_dir=out, checkpoint_every=2, progress=False, stop_after=5)
    assert first.trainer.state.epoch == 5
    second = fit(p, out_dir=out, checkpoint_every=2, resume=True, progress=False)
    assert second.resumed_from == 5  # the final save of the first call
    np.testing.assert_array_equal(second.trainer.weights(), full.weights())
    assert second.trainer.state.history["mean_shift_ms"] == full.state.history["mean_shift_ms"]


def test_small_target_is_learned_in_the_full_network():
    """10 motor neurons, 2 phases, 1-2 desired spikes per neuron: learned in the full network (every neuron right
    in each of four consecutive cycles of a continuous float64 run) to a mean shift <= 1 ms, the floor.

    The network: 2000 PFN neurons per phase (the paper tried 300-3000) and phases of 450 ms, whose cycle locks
    to the 4 ms drive period from cycle 3 on (912.0 ms every cycle; the 300 ms phases of TEST_CPG alternate
    618 / 614 ms, and a pattern cannot be exact in both). With 1000 per phase three of this target's 16
    desired spikes lie 3-7 ms after the last PFN arrival, and no weights can bring those spikes closer (mean
    shift 1.61 ms). Trained with the recommended levers (margin, hold, emission pairing, aim) and a 1 ms
    tolerance. Measured: learned at epoch 124, mean shift 0.67 ms."""
    cfg = TEST_CPG.replace(pfn_size=2000, pfn_indegree=400, phase_durations=(450.0, 450.0))
    tc = TEST_TRAIN.replace(epochs=200, x64=True, margin_mv=0.2, hold_ms=0.5, tol_ms=1.0, skip_cycles=4,
                            train_cycles=3, aim_gap_ms=3.0, end_guard_ms=1.0,
                            rule=TEST_TRAIN.rule.replace(pre_time="emission"))
    p = prepare(cfg, tc, None, n_random=1, pool_sizes=[10], target_seed=0, spikes_per_neuron=(1, 2))
    assert set(p.upstreams[0][0].cycle_steps()[4:8].tolist()) == {9120}  # the locked orbit
    res = fit(p, progress=False)
    # float64 weights: a neuron trained to its threshold can flip on the rounding to the float32 export
    ev = evaluate(cfg, p.targets, res.trainer.weights(np.float64), cycles=range(5, 9), x64=True)
    s = ev.summary()
    print(f"\nsmall target: {res.trainer.state.epoch} epochs, learned {bool(ev.learned[0])}, mean shift "
          f"{s['mean_shift_ms']:.3f} ms, neurons right {s['share_neurons_right']:.3f}")
    assert ev.learned[0]
    assert s["share_neurons_right"] == 1.0
    assert s["mean_shift_ms"] <= 1.0


CHILD = textwrap.dedent("""
    import sys, numpy as np, jax
    sys.path.insert(0, {root!r})
    from tests.test_train import TEST_CPG, TEST_TRAIN
    from cpgjax.learn import targets as T
    from cpgjax.learn.train import prepare, Trainer
    t = T.random_targets(5, 590.0, seed=2, pool_sizes=[4, 7, 10, 3, 9])
    p = prepare(TEST_CPG, TEST_TRAIN, t)
    tr = Trainer(p)
    for _ in range(4):
        tr.step()
    print(jax.device_count(), [str(s.sharding.spec) for s in (tr.state.buckets[0].W,)], flush=True)
    np.save({out!r}, tr.weights())
""")


def test_batch_axis_shards_over_devices(tmp_path):
    """With 4 XLA host devices the batch axis is split over all 4, and the result is the single-device one."""
    out = str(tmp_path / "w4.npy")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    r = subprocess.run([sys.executable, "-c", CHILD.format(root=root, out=out)], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("4 ") and "batch" in r.stdout
    t = T.random_targets(5, 590.0, seed=2, pool_sizes=[4, 7, 10, 3, 9])
    p = prepare(TEST_CPG, TEST_TRAIN, t)
    tr = Trainer(p)
    for _ in range(4):
        tr.step()
    np.testing.assert_allclose(np.load(out), tr.weights(), atol=1e-4)
    assert jax.device_count() >= 1


def _train(tc, targets, ups, epochs):
    tr = Trainer(prepare(TEST_CPG, tc, targets, upstreams=ups))
    for _ in range(epochs):
        tr.step()
    return tr


def _frozen_counts_at(tr, theta_shift, variant):
    """Spike counts of the next epoch's cycle for bucket 0 with the threshold shifted (mV), from the carried
    motor state of ``variant`` (None: no variant axis); also the desired counts and the frozen mask."""
    import jax.numpy as jnp

    from cpgjax.learn import motor as mm
    from cpgjax.learn.train import _bucket_arrays

    p, s = tr.p, tr.state.buckets[0]
    c = tr.cycle_of(tr.state.epoch)
    h = TEST_CPG.resolution
    sub = mm.sub_steps(h)
    with jax.enable_x64(True):
        prop = mm.motor_propagators(h, jnp.float64)
        prop = prop._replace(theta=prop.theta + theta_shift)
        st = s.motor if variant is None else jax.tree_util.tree_map(lambda x: x[:, variant], s.motor)
        f = jax.vmap(lambda W, st: mm.run_span(prop, W, st, tr.inputs.chunk_rows[0, c], tr.inputs.chunk_offs[0, c],
                                               tr.inputs.n_steps[0, c], chunk=sub * p.train_config.chunk_subs,
                                               sub=sub, max_spikes=8))
        _, rec = f(s.W, st)
    _, ok, mask, _, _ = _bucket_arrays(p, 0)
    return np.asarray(rec.count), ok.sum(-1), np.asarray(s.n_frozen) & mask


def test_threshold_margin_makes_frozen_neurons_survive_a_threshold_shift(upstream64, targets3):
    """margin_mv = m: a neuron is right only when it is right with the threshold raised and lowered by m, so
    every frozen neuron keeps its desired count in the next epoch at both shifted thresholds. Trained without
    the margin, frozen neurons do not all survive the same shifts (the test can tell the two apart)."""
    m = 0.2
    tc = TEST_TRAIN.replace(x64=True, neuron_freeze=3, hold_ms=1.5)
    with_m = _train(tc.replace(margin_mv=m), targets3, upstream64, 60)
    assert with_m.state.buckets[0].motor.y3.shape[1] == 2  # one carried state per threshold
    n_frozen = 0
    for v, shift in ((0, m), (1, -m)):
        count, want, frozen = _frozen_counts_at(with_m, shift, v)
        assert np.array_equal(count[frozen], want[frozen])
        n_frozen = int(frozen.sum())
    assert n_frozen >= 5
    without = _train(tc, targets3, upstream64, 60)
    bad = 0
    for shift in (m, -m):
        count, want, frozen = _frozen_counts_at(without, shift, None)
        bad += int(np.sum(count[frozen] != want[frozen]))
    assert bad > 0


def test_hold_leaves_right_neurons_within_the_hold_window_unchanged(upstream64, targets3):
    """hold_ms: a neuron whose count was right with every spike within hold_ms of its desired one gets no
    change that epoch; the others keep learning."""
    tc = TEST_TRAIN.replace(x64=True, neuron_freeze=None, hold_ms=50.0)  # generous: every right neuron holds
    tr = _train(tc, targets3, upstream64, 30)
    held = moved = 0
    for _ in range(10):
        W0 = np.asarray(tr.state.buckets[0].W).copy()
        streak0 = np.asarray(tr.state.buckets[0].n_streak).copy()
        tr.step()
        s = tr.state.buckets[0]
        right = np.asarray(s.n_streak) > streak0  # right this epoch (neuron_ok: shift within tol)
        same = np.all(np.asarray(s.W) == W0, axis=1)
        assert np.all(same[right])
        held += int(right.sum())
        moved += int((~same).sum())
    assert held > 5 and moved > 5


def test_new_training_options_are_validated():
    for kw in ({"margin_mv": -0.1}, {"margin_mv": float("nan")}, {"margin_mv": 7.0}, {"hold_ms": -1.0},
               {"hold_ms": float("inf")}):
        with pytest.raises(ValueError, match=list(kw)[0]):
            TEST_TRAIN.replace(**kw)
    for kw in ({"aim_gap_ms": -1.0}, {"aim_gap_ms": float("nan")}, {"end_guard_ms": 200.0}, {"aim_lag_ms": -0.5}):
        with pytest.raises(ValueError, match=list(kw)[0]):
            TEST_TRAIN.replace(**kw)


def test_aim_times_move_gap_spikes_to_the_next_arrival_and_guard_the_cycle_end():
    import jax.numpy as jnp

    from cpgjax.learn.step import aim_times

    ev = jnp.asarray([-3.0, 1.0, 1.2, 10.0, 10.4, 1e9])
    ok = jnp.asarray([True, True, True, True, False, False])  # 10.4 is padding here: not an arrival
    desired = jnp.asarray([[1.5, 4.9], [5.5, 99.5]])
    t = np.asarray(aim_times(desired, ev, ok, 100.0, 4.0, 0.5, 1.0))
    # 1.5 and 4.9 have an arrival within 4 ms before them; 5.5 (last arrival 1.2, 4.3 ms before) moves to 10.5;
    # 99.5 (last arrival 10.0; no arrival after it) stays, then the guard keeps it 1 ms before the end
    np.testing.assert_allclose(t, [[1.5, 4.9], [10.5, 99.0]])
    np.testing.assert_allclose(np.asarray(aim_times(desired, ev, ok, 100.0, None, 0.5, None)), desired)


def test_aim_changes_training_only_through_the_aimed_times(upstream64, targets3):
    """With an aim the rule trains toward the moved times: the weights differ from plain training, and the
    epoch's reported errors are still measured against the desired times."""
    tc = TEST_TRAIN.replace(x64=True)
    plain = weights_after(tc, targets3, upstream64, 3)
    aimed = weights_after(tc.replace(aim_gap_ms=0.5, end_guard_ms=2.0), targets3, upstream64, 3)
    assert not np.array_equal(plain.weights(), aimed.weights())
    # the first epoch simulates the same initial weights: same spikes, so the same errors
    assert plain.state.history["mean_shift_ms"][0] == aimed.state.history["mean_shift_ms"][0]
    assert plain.state.history["share_neurons_right"][0] == aimed.state.history["share_neurons_right"][0]


def test_per_target_instances_train_as_each_alone_with_one_upstream_per_instance(monkeypatch, targets3):
    """instance_seeds: each target trains on the CPG of its own seed (its upstream simulated once per seed),
    exactly as when it is trained alone on that network; the instances really differ."""
    import cpgjax.learn.layout as layout_mod

    calls = []
    real = layout_mod.simulate_upstream

    def counting(cfg, *a, **k):
        calls.append(cfg.seed)
        return real(cfg, *a, **k)

    monkeypatch.setattr(layout_mod, "simulate_upstream", counting)
    tc = TEST_TRAIN.replace(x64=True)
    seeds = [11, 5, 11]
    p = prepare(TEST_CPG, tc, targets3, instance_seeds=seeds)
    assert sorted(calls) == [5, 11] and p.seeds.tolist() == [5, 11] and not p.shared
    assert p.instance_of.tolist() == [1, 0, 1] and p.instance_seeds.tolist() == seeds
    # the two instances' PFNs differ (spikes and signs)
    u5, u11 = p.upstreams[0][0], p.upstreams[1][0]
    assert not (u5.steps.size == u11.steps.size and np.array_equal(u5.steps, u11.steps))
    assert not np.array_equal(p.pfn_sign[0], p.pfn_sign[1])
    tr = Trainer(p)
    for _ in range(4):
        tr.step()
    batched = tr.weights()
    calls.clear()
    def alone(cfg, targets):
        t = Trainer(prepare(cfg, tc, targets))
        for _ in range(4):
            t.step()
        return t.weights()

    for b, s in enumerate(seeds):
        w = alone(TEST_CPG.replace(seed=s), targets3.select([b]))[0]
        n = int(targets3.n_motor[b])
        np.testing.assert_allclose(batched[b, :, :n], w[:, :n], rtol=0, atol=1e-4)
    n1 = int(targets3.n_motor[1])
    w11 = alone(TEST_CPG.replace(seed=11), targets3.select([1]))[0]
    assert not np.allclose(batched[1, :, :n1], w11[:, :n1], atol=1e-3)  # target 1 (seed 5) is not seed 11's
    with pytest.raises(ValueError, match="instance_seeds"):
        prepare(TEST_CPG, tc, targets3, instance_seeds=[1, 2])
    with pytest.raises(ValueError, match="instance_seeds"):
        prepare(TEST_CPG, tc, targets3, instance_seeds=[1, -2, 3])
    with pytest.raises(ValueError, match="upstreams"):
        prepare(TEST_CPG, tc, targets3, instance_seeds=seeds, upstreams=p.upstreams[:1])


def test_several_tonic_rates_train_the_time_normalised_pattern(targets3):
    """tonic_hz=(250, 500): epochs alternate between the rates, and at 500 Hz the targets are scaled to that
    rate's (shorter) cycle. The 500 Hz epoch reports what training at 500 Hz alone on the scaled targets reports
    (reset state; a vanishing learning rate keeps the first epoch's change from moving the spikes)."""
    tc = TEST_TRAIN.replace(x64=True, motor_state="reset", learning_rate=1e-12, tonic_hz=(250.0, 500.0),
                            skip_cycles=4, train_cycles=2)
    p = prepare(TEST_CPG, tc, targets3)
    s500 = p.time_scale[2]
    assert p.time_scale.tolist()[:2] == [1.0, 1.0] and 0.5 < s500 < 0.95 and p.time_scale[3] == s500
    tr = Trainer(p)
    tr.step()
    r500 = tr.step()
    assert r500["cycle"] == 2
    scaled = targets3._replace(time_ms=targets3.time_ms * s500)
    alone = Trainer(prepare(TEST_CPG, tc.replace(tonic_hz=(500.0,)), scaled,
                            upstreams=tuple((u[1],) for u in p.upstreams)))
    a = alone.step()
    for k in ("share_neurons_right", "mean_shift_ms", "missed", "extra"):
        assert a[k] == pytest.approx(r500[k], abs=1e-9), k
    # unscaled, the targets would not even fit in the 500 Hz cycle
    with pytest.raises(ValueError, match="outside"):
        prepare(TEST_CPG, tc.replace(tonic_hz=(500.0,)), targets3, upstreams=tuple((u[1],) for u in p.upstreams))


def test_support_of_lists_each_columns_nonzero_rows():
    from cpgjax.learn.train import SUPPORT_MAX, support_of

    W = np.zeros((2, 6, 3))
    W[0, [1, 4], 0] = [5.0, -2.0]
    W[0, 5, 2] = 1.0
    W[1, [0, 2, 3], 1] = 1.0
    sup = support_of(W)
    assert sup.shape == (2, 3, 3) and sup.dtype == np.int32
    assert list(sup[0, :, 0]) == [1, 4, 6] and list(sup[0, :, 1]) == [6, 6, 6] and list(sup[0, :, 2]) == [5, 6, 6]
    assert list(sup[1, :, 1]) == [0, 2, 3]
    assert support_of(np.ones((1, SUPPORT_MAX + 1, 2))) is None  # too many: the dense path
    assert support_of(np.zeros((1, 4, 2))).shape == (1, 1, 2)


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_training_on_the_support_alone_equals_the_dense_path(monkeypatch, optimizer):
    """With ``support_only`` and few nonzero weights per neuron the trainer gathers those synapses and runs the
    rule, the optimiser and the sign clip on them alone: in float64 the weights and every epoch's figures equal
    the dense path's (``SUPPORT_MAX`` 0 forces it), with a threshold margin, hold, freeze, inhibitory synapses
    that the clip stops at 0, and adam's per-weight state gathered and put back."""
    from cpgjax.learn import train as train_mod
    from cpgjax.learn.readout import constructed_start

    cfg = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=200, pfn_indegree=100, w_drive=(200.0, 1100.0),
                    n_joints=1, neurons_per_joint=6)
    rule = ReSuMe.preset("authors", a_when="count_wrong", tau_d=8.0, tau_l=8.0)
    tc = TrainConfig(rule=rule, optimizer=optimizer, learning_rate=40.0 if optimizer == "sgd" else 30.0,
                     skip_cycles=2, train_cycles=2, epochs=8, margin_mv=0.2, hold_ms=0.3, neuron_freeze=4, x64=True)
    p = prepare(cfg, tc, None, n_random=3, pool_sizes=(4, 6), target_seed=1)
    q, _ = constructed_start(p, calibrate_hz=(400.0,), tune_latency=False, residual_weight=0.0)
    W0 = q.start_weights.copy()
    inh = np.flatnonzero(p.pfn_sign[0] < 0)
    rng = np.random.default_rng(0)
    for b in range(W0.shape[0]):  # one inhibitory synapse per neuron beside the constructed ones
        for m in range(int(p.targets.n_motor[b])):
            W0[b, rng.choice(inh), m] = -rng.uniform(20.0, 300.0)
    q = q._replace(start_weights=W0)

    def run(dense):
        monkeypatch.setattr(train_mod, "SUPPORT_MAX", 0 if dense else 32)
        tr = Trainer(q)
        assert (tr.support[0] is None) == dense
        for _ in range(tc.epochs):
            tr.step()
        return tr.weights(np.float64), tr.state.history

    (Wd, hd), (Ws, hs) = run(True), run(False)
    assert np.all(Ws[W0 == 0] == 0)
    moved = np.abs(Ws - W0)[W0 != 0]
    assert np.sum(moved > 1e-3) > 10  # the rule changed the support's weights
    print(f"\n{optimizer}: {np.sum(moved > 1e-3)} of {moved.size} support weights moved, "
          f"{np.sum((W0 < 0) & (Ws == 0))} inhibitory ones clipped at 0")
    assert np.all(Ws[W0 < 0] <= 0) and np.sum((W0 < 0) & (Ws == 0)) >= 1  # the clip acted; none turned excitatory
    np.testing.assert_allclose(Ws, Wd, rtol=0, atol=1e-9)
    for k in hd:
        np.testing.assert_allclose(hs[k], hd[k], rtol=0, atol=1e-9, err_msg=k)
