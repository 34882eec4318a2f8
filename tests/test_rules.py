"""The learning-rule protocol: ReSuMe and a second rule (PSD) behind it. PSD against a naive Python loop of its
equation, trained by the same trainer, and stored and read back by name."""
import numpy as np
import pytest

import jax.numpy as jnp

from cpgjax.learn.config_io import config_to_dict
from cpgjax.learn.psd import PSD
from cpgjax.learn.resume import ReSuMe
from cpgjax.learn.rule import Rule
from cpgjax.learn.train import TrainConfig, Trainer, prepare, train_config_from_dict
from tests.test_resume import random_case
from tests.test_train import TEST_CPG, TEST_TRAIN


def naive_psd(rule, ev_time, ev_rows, K, sign, des, dok, act, aok, nact, delay=1.0):
    """PSD over a cycle, one synapse and one spike pair at a time, with the kernel's peak found numerically."""
    x = np.linspace(1e-4, 10 * rule.tau_s, 200001)
    v0 = 1.0 / np.max(np.exp(-x / rule.tau_s) - np.exp(-x / rule.tau_f))
    kern = lambda d: rule.A * v0 * (np.exp(-d / rule.tau_s) - np.exp(-d / rule.tau_f))  # noqa: E731
    M, D = des.shape
    out = np.zeros((K, M))
    for i in range(M):
        for e in range(len(ev_time)):
            k, s = ev_rows[e], ev_time[e] - (delay if rule.pre_time == "emission" else 0.0)
            if k >= K:
                continue
            for d in range(D):
                if dok[i, d] and des[i, d] > s:
                    out[k, i] += kern(des[i, d] - s)
            for l in range(act.shape[1]):
                if aok[i, l] and act[i, l] > s:
                    out[k, i] -= kern(act[i, l] - s)
    return out


@pytest.mark.parametrize("rule", [PSD(), PSD(A=2.0, tau_s=7.0, tau_f=1.5, pre_time="emission")])
@pytest.mark.parametrize("seed", [0, 1])
def test_psd_equals_a_naive_loop(rule, seed):
    case = random_case(seed)
    ev_time, ev_rows, K, sign, des, dok, act, aok, nact = case
    static, hyper = rule.split()
    got = np.asarray(PSD.change(static, hyper, jnp.asarray(ev_time), jnp.asarray(ev_rows), K, jnp.asarray(sign),
                                jnp.asarray(des), jnp.asarray(dok), jnp.asarray(act), jnp.asarray(aok),
                                jnp.asarray(nact), delay_ms=1.0))
    ref = naive_psd(rule, *case)
    assert np.abs(ref).max() > 1.0  # pairs in reach of the kernel
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4)


def test_both_rules_implement_the_protocol():
    for r in (ReSuMe(), PSD()):
        assert isinstance(r, Rule)
        static, hyper = r.split()
        hash(static)  # a static argument of jax.jit
    with pytest.raises(ValueError, match="expected a learning rule"):
        TrainConfig(rule="resume")
    with pytest.raises(ValueError, match="tau_s"):
        PSD(tau_s=2.0, tau_f=3.0)


def test_rule_is_stored_by_name_and_read_back():
    for r in (ReSuMe(tau_d=8.0, tau_l=8.0), PSD(A=3.0)):
        d = config_to_dict(TrainConfig(rule=r))
        assert d["rule"]["kind"] == r.KIND
        assert train_config_from_dict(d).rule == r
    old = config_to_dict(TrainConfig())
    del old["rule"]["kind"]  # written before rules had names: ReSuMe
    assert train_config_from_dict(old).rule == ReSuMe()
    bad = config_to_dict(TrainConfig())
    bad["rule"]["kind"] = "hebb"
    with pytest.raises(ValueError, match="unknown kind 'hebb'"):
        train_config_from_dict(bad)


def test_psd_trains_the_motor_pool_toward_its_targets():
    """The trainer runs PSD with no change of its own: over 30 epochs of 3 small targets (A = 60 pA) the count
    errors fall (measured: 44 missed + extra spikes in the first epoch, 8.2 on average in the last 5)."""
    tc = TEST_TRAIN.replace(rule=PSD(A=60.0), epochs=30, x64=False, neuron_freeze=None)
    p = prepare(TEST_CPG, tc, n_random=3, pool_sizes=[4, 7, 10], target_seed=2)
    tr = Trainer(p)
    recs = [tr.step() for _ in range(30)]
    err = [r["missed"] + r["extra"] for r in recs]
    print("\nPSD count errors per epoch:", err)
    assert err[0] >= 40
    assert np.mean(err[-5:]) < 0.35 * err[0]


def test_a_rule_without_the_plan_parameter_still_runs():
    """``rule.mean_change`` passes the block plan only to a rule whose ``change`` takes it: a rule written to the
    protocol without it (here ReSuMe's change wrapped) gives the same change."""
    import jax

    from cpgjax.learn.resume import block_plan
    from cpgjax.learn.rule import mean_change

    class Plain:
        @staticmethod
        def change(static, hyper, *args, delay_ms=1.0):
            return ReSuMe.change(static, hyper, *args, delay_ms=delay_ms)

    ev_time, ev_rows, K, sign, des, dok, act, aok, nact = random_case(2)
    st, hy = ReSuMe().split()
    with jax.enable_x64(True):
        args = (jnp.asarray(ev_time), jnp.asarray(ev_rows), K, jnp.asarray(sign))
        runs = [jnp.asarray(x)[None] for x in (des, dok, act, aok, nact)]
        plan = jnp.asarray(block_plan(ev_rows, K))
        a = mean_change(Plain, st, hy, *args, *runs, delay_ms=1.0, plan=plan)
        b = mean_change(ReSuMe, st, hy, *args, *runs, delay_ms=1.0, plan=plan)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-11)
