"""ReSuMe (cpgjax.learn.resume) against a naive Python loop of the paper's equation (1), and its optax composition."""
import numpy as np
import pytest

import jax
import jax.numpy as jnp
import optax

from cpgjax.learn.resume import ReSuMe, as_gradient, delta, project


def naive(rule, ev_time, ev_rows, K, sign, des, dok, act, aok, nact, delay=1.0):
    """Equation (1) integrated over a cycle, one synapse and one spike pair at a time."""
    M, D = des.shape
    out = np.zeros((K, M))
    for i in range(M):
        nd, nl = int(dok[i].sum()), int(nact[i])
        nh = rule.a_d * nd - rule.a_l * nl
        if rule.a_norm == "inputs":
            nh /= K
        if rule.a_when == "count_wrong" and nd == nl:
            nh = 0.0
        out[:, i] += nh
        for e in range(len(ev_time)):
            k, s = ev_rows[e], ev_time[e] - (delay if rule.pre_time == "emission" else 0.0) + rule.pre_shift_ms
            if k >= K:
                continue
            for d in range(D):
                if dok[i, d] and des[i, d] - s > 0:
                    out[k, i] += rule.A_d * np.exp(-(des[i, d] - s) / rule.tau_d)
            for l in range(act.shape[1]):
                if aok[i, l] and act[i, l] - s > 0:
                    out[k, i] -= rule.A_l * np.exp(-(act[i, l] - s) / rule.tau_l)
    if rule.inhibitory == "signed":
        out *= sign[:, None]
    return out


def random_case(seed, K=30, M=7, E=60, D=3, L=4):
    rng = np.random.default_rng(seed)
    ev_time = np.sort(rng.integers(-50, 1000, E) * 0.1)
    ev_rows = rng.integers(0, K, E)
    ev_time = np.concatenate([ev_time, [1e9] * 5])
    ev_rows = np.concatenate([ev_rows, [K] * 5])
    des = np.round(rng.uniform(0, 100, (M, D)), 1)
    dok = rng.random((M, D)) < 0.7
    act = np.round(rng.uniform(0, 100, (M, L)), 1)
    aok = rng.random((M, L)) < 0.6
    act[0, 0], aok[0, 0] = ev_time[3], True  # a tie (s = 0) gives no pairing
    des[1, 0], dok[1, 0] = ev_time[5] + 0.1, True  # one step after an arrival
    nact = aok.sum(1) + rng.integers(0, 2, M)  # more spikes than slots
    sign = np.where(rng.random(K) < 0.2, -1, 1)
    return ev_time, ev_rows, K, sign, des, dok, act, aok, nact


RULES = [
    ReSuMe(),
    ReSuMe.preset("authors"),
    ReSuMe(tau_d=3.0, tau_l=5.0, a_d=1.0, a_l=2.0, A_d=4.0, A_l=7.0),
    ReSuMe(inhibitory="signed", a_when="count_wrong", a_norm="inputs"),
    ReSuMe(pre_time="emission", a_d=0.0, a_l=0.0),
    ReSuMe(pre_time="emission", pre_shift_ms=2.5, tau_d=8.0, tau_l=8.0),
]


@pytest.mark.parametrize("ri", range(len(RULES)))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_delta_equals_naive_loop_float64(ri, seed):
    rule = RULES[ri]
    case = random_case(seed)
    ref = naive(rule, *case)
    with jax.enable_x64(True):
        ev_time, ev_rows, K, sign, des, dok, act, aok, nact = case
        got = np.asarray(delta(rule, jnp.asarray(ev_time), jnp.asarray(ev_rows), K, jnp.asarray(sign), jnp.asarray(des),
                               jnp.asarray(dok), jnp.asarray(act), jnp.asarray(aok), jnp.asarray(nact)))
    assert np.abs(ref).max() > 1.0  # the case exercises the window terms
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11)


def test_delta_float32_close_to_naive():
    case = random_case(3)
    ev_time, ev_rows, K, sign, des, dok, act, aok, nact = case
    got = np.asarray(delta(ReSuMe(), jnp.asarray(ev_time, jnp.float32), jnp.asarray(ev_rows), K, jnp.asarray(sign),
                           jnp.asarray(des, jnp.float32), jnp.asarray(dok), jnp.asarray(act, jnp.float32),
                           jnp.asarray(aok), jnp.asarray(nact)))
    np.testing.assert_allclose(got, naive(ReSuMe(), *case), atol=2e-4)


def test_wrong_pairing_would_be_caught():
    """Negative control: pairing with arrivals at or after the post spike (s <= 0) differs from equation (1)."""
    case = list(random_case(4))
    ref = naive(ReSuMe(), *case)
    shifted = list(case)
    shifted[0] = case[0] + 0.1  # every arrival one step later
    with jax.enable_x64(True):
        got = np.asarray(delta(ReSuMe(), *[jnp.asarray(x) if isinstance(x, np.ndarray) else x for x in shifted]))
    assert np.abs(got - ref).max() > 1e-3


def test_symmetric_form_equals_paper_equation_4():
    """a_d = a_l, A_d = A_l, tau_d = tau_l: dw = sum over (S^d - S^l) of [a + sum_pre A e^{-s/tau}]."""
    ev_time, ev_rows, K, sign, des, dok, act, aok, nact = random_case(5)
    nact = aok.sum(1)
    rule = ReSuMe(a_d=2.0, a_l=2.0, A_d=5.0, A_l=5.0, tau_d=2.5, tau_l=2.5)
    M = des.shape[0]
    ref = np.zeros((K, M))
    for i in range(M):
        for t, sgn in [(t, 1) for t in des[i][dok[i]]] + [(t, -1) for t in act[i][aok[i]]]:
            ref[:, i] += sgn * rule.a_d
            for e in range(len(ev_time)):
                if ev_rows[e] < K and t > ev_time[e]:
                    ref[ev_rows[e], i] += sgn * rule.A_d * np.exp(-(t - ev_time[e]) / rule.tau_d)
    with jax.enable_x64(True):
        got = np.asarray(delta(rule, jnp.asarray(ev_time), jnp.asarray(ev_rows), K, jnp.asarray(sign), jnp.asarray(des),
                               jnp.asarray(dok), jnp.asarray(act), jnp.asarray(aok), jnp.asarray(nact)))
    np.testing.assert_allclose(got, ref, atol=1e-11)


def test_composes_with_optax_chain():
    """The rule's change is an optax "gradient": sgd(1) applies it as is; chains with clipping, momentum and a
    schedule run and do what they say."""
    rng = np.random.default_rng(0)
    W = jnp.asarray(rng.uniform(-1, 5, (20, 6)), jnp.float32)
    dw = jnp.asarray(rng.normal(0, 3, (20, 6)), jnp.float32)
    opt = optax.sgd(1.0)
    up, _ = opt.update(as_gradient(dw), opt.init(W), W)
    np.testing.assert_allclose(optax.apply_updates(W, up), W + dw, rtol=1e-6)
    chain = optax.chain(optax.clip(0.5), optax.trace(decay=0.9), optax.scale_by_schedule(optax.linear_schedule(1.0, 0.0, 10)),
                        optax.scale(-1.0))
    st = chain.init(W)
    up, st = chain.update(as_gradient(dw), st, W)
    assert float(jnp.abs(up).max()) <= 0.5 + 1e-6  # clipped
    np.testing.assert_allclose(np.sign(up)[np.abs(dw) > 0.6], np.sign(dw)[np.abs(dw) > 0.6])  # ascent on the rule
    for _ in range(10):
        up, st = chain.update(as_gradient(dw), st, W)
    assert float(jnp.abs(up).max()) == 0.0  # schedule reached 0


def test_sign_preserving_projection():
    W = jnp.asarray([[2.0, -1.0], [-3.0, 4.0]])
    sign = jnp.asarray([1, -1])
    out = np.asarray(project(ReSuMe(sign_preserving=True), W, sign))
    np.testing.assert_array_equal(out, [[2.0, 0.0], [-3.0, 0.0]])
    np.testing.assert_array_equal(np.asarray(project(ReSuMe(), W, sign)), np.asarray(W))


@pytest.mark.parametrize("bad, msg", [
    (dict(tau_d=0.0), "tau_d"), (dict(a_d=float("nan")), "a_d"), (dict(inhibitory="other"), "inhibitory"),
    (dict(discretise_ms=-2.0), "discretise_ms"), (dict(A_l="6"), "A_l"), (dict(pre_shift_ms=float("inf")), "pre_shift_ms"),
    (dict(pre_shift_ms=60.0), "pre_shift_ms"),
])
def test_bad_rule_settings(bad, msg):
    with pytest.raises(ValueError, match=msg):
        ReSuMe(**bad)


def test_discretised_variant_bins_times():
    ev_time, ev_rows, K, sign, des, dok, act, aok, nact = random_case(6)
    rule = ReSuMe(discretise_ms=2.0)
    binned = [np.floor(x / 2.0 + 1e-9) * 2.0 for x in (ev_time, des, act)]
    ref = naive(ReSuMe(), binned[0], ev_rows, K, sign, binned[1], dok, binned[2], aok, nact)
    with jax.enable_x64(True):
        got = np.asarray(delta(rule, jnp.asarray(ev_time), jnp.asarray(ev_rows), K, jnp.asarray(sign), jnp.asarray(des),
                               jnp.asarray(dok), jnp.asarray(act), jnp.asarray(aok), jnp.asarray(nact)))
    np.testing.assert_allclose(got, ref, atol=1e-9)


def direct_pair_sums(ev_time, ev_rows, K, post_time, post_w, tau):
    """The pair sums one arrival and one post spike at a time (NumPy float64)."""
    out = np.zeros((K, post_time.shape[0]))
    for e in range(len(ev_time)):
        if ev_rows[e] >= K:
            continue
        d = post_time - ev_time[e]
        out[ev_rows[e]] += np.where((d > 0) & (post_w != 0), post_w * np.exp(-np.maximum(d, 0) / tau), 0).sum(1)
    return out


@pytest.mark.parametrize("block", [1, 4, 7, 32, 1000])
def test_pair_sums_blocks_and_plan(block, monkeypatch):
    """The blocked pair sums (a product over the blocks' anchors and the pairs inside a block one by one) equal
    the direct sum for any block length: arrivals in bursts of nearby rows (the PFN's way, so a group of rows meets
    few blocks), ties of arrival times, post spikes on arrivals, before the first and after the last arrival, and
    padding; with and without the plan that skips the blocks a group of rows has no arrival in."""
    from cpgjax.learn import resume as R

    monkeypatch.setattr(R, "BLOCK", block)
    rng = np.random.default_rng(block)
    K, M, E, P = 2000, 9, 400, 6
    ev_time = np.sort(np.round(rng.uniform(-20, 900, E), 1))
    ev_time[50:54] = ev_time[50]  # a tie of four arrivals
    ev_rows = np.clip((np.arange(E) * K / E + rng.normal(0, 30, E)).astype(np.int64), 0, K - 1)
    ev_time = np.concatenate([ev_time, [1e9] * 7])
    ev_rows = np.concatenate([ev_rows, [K] * 7])
    post = np.round(rng.uniform(-30, 950, (M, P)), 1)
    post[0, :3] = ev_time[[0, 52, E - 1]]  # on an arrival: no pairing with it
    post[1, 0] = ev_time[52] + 0.1
    w = rng.choice([6.0, -6.0, 0.0], (M, P))
    ref = direct_pair_sums(ev_time, ev_rows, K, post, w, 3.0)
    plan = R.block_plan(ev_rows, K)
    nb = -(-ev_time.size // block)
    assert plan.shape[0] == -(-K // R.group_size(K)) and plan.max() <= nb
    if block == 7:
        assert plan.shape[1] < nb / 3  # nearby rows: each group meets a few blocks
    with jax.enable_x64(True):
        args = (jnp.asarray(ev_time), jnp.asarray(ev_rows), jnp.asarray(post), jnp.asarray(w))
        sums = jax.jit(lambda et, er, pt, pw, pl=None: R.pair_sums(et, er, K, pt, pw, 3.0, pl))  # with this BLOCK
        dense = np.asarray(sums(*args))
        sparse = np.asarray(sums(*args, jnp.asarray(plan)))
    assert np.abs(ref).max() > 1.0
    np.testing.assert_allclose(dense, ref, rtol=0, atol=1e-11)
    np.testing.assert_allclose(sparse, ref, rtol=0, atol=1e-11)


def test_block_plan_groups():
    """``group_size`` divides the rows where it can (the product is then the weights' array itself); a plan lists
    each group's blocks once, padded with the block count."""
    from cpgjax.learn.resume import BLOCK, block_plan, group_size

    assert group_size(4000) == 125 and group_size(2000) == 125 and group_size(1024) == 128
    assert group_size(131) == 131 and group_size(2 * 1009) == 128  # a prime-ish count: groups of 128, padded
    rows = np.array([0, 0, 130, 5, 260] + [400] * BLOCK)  # 400: padding of a 400-row layer
    plan = block_plan(rows[None], 400)[0]
    nb = -(-rows.size // BLOCK)
    g = group_size(400)
    want = [sorted({i // BLOCK for i, r in enumerate(rows) if r < 400 and r // g == k}) for k in range(-(-400 // g))]
    for k, blocks in enumerate(want):
        assert [b for b in plan[k] if b < nb] == blocks


@pytest.mark.parametrize("ri", range(len(RULES)))
def test_mean_over_runs_in_one_pass(ri):
    """The threshold margin's two runs enter the rule in one pass (``change_mean``): the mean of the two runs'
    changes, also where the non-Hebbian term acts only on wrong counts (it is taken per run); PSD, which has no
    one-pass form, goes through the vmapped mean (``rule.mean_change``)."""
    from cpgjax.learn.psd import PSD
    from cpgjax.learn.rule import mean_change

    a, b = random_case(7), random_case(8)
    ev_time, ev_rows, K, sign = a[:4]
    stack = lambda i: jnp.asarray(np.stack([a[i], b[i]]))  # noqa: E731
    for rule in (RULES[ri], PSD()):
        st, hy = rule.split()
        with jax.enable_x64(True):
            args = (jnp.asarray(ev_time), jnp.asarray(ev_rows), jnp.asarray(sign))
            one = jax.jit(lambda et, er, sg, *sp: type(rule).change(st, hy, et, er, K, sg, *sp, delay_ms=1.0))  # noqa: B023
            mean = jax.jit(lambda et, er, sg, *sp: mean_change(type(rule), st, hy, et, er, K, sg, *sp, delay_ms=1.0))  # noqa: B023
            runs = [np.asarray(one(*args, *[jnp.asarray(c[i]) for i in range(4, 9)])) for c in (a, b)]
            got = np.asarray(mean(*args, *[stack(i) for i in range(4, 9)]))
        assert np.abs(runs[0] - runs[1]).max() > 1.0  # the runs differ
        np.testing.assert_allclose(got, (runs[0] + runs[1]) / 2, rtol=0, atol=1e-10)


def test_row_events_lists_each_rows_arrivals_in_time_order():
    from cpgjax.learn.resume import row_events

    rows = np.array([[3, 0, 3, 5, 1, 3, 5, 5], [0, 0, 0, 0, 5, 5, 5, 5]])  # 5: padding of a 5-row layer
    got = row_events(rows[:, None, :], 5)[:, 0]  # a leading axis kept
    assert got.shape == (2, 6, 4)  # the most arrivals of one row: row 0 of the second
    E = rows.shape[1]
    for n in range(2):
        for r in range(6):
            want = [e for e in range(E) if rows[n, e] == r and r < 5]
            assert list(got[n, r, : len(want)]) == want and np.all(got[n, r, len(want):] == E)


@pytest.mark.parametrize("ri", range(len(RULES)))
def test_change_on_a_support_equals_the_dense_change_there(ri):
    """``rule.support_change``: the mean change of two runs at a support's synapses (each neuron's rows, padding
    rows reading 0) equals the dense change gathered there, in float64, for every ReSuMe setting (its own
    ``change_support_mean``: only the support's arrivals) and for PSD (the dense change gathered)."""
    from cpgjax.learn.psd import PSD
    from cpgjax.learn.resume import row_events
    from cpgjax.learn.rule import gather_support, mean_change, support_change

    a, b = random_case(11), random_case(12)
    ev_time, ev_rows, K, sign = a[:4]
    M = a[4].shape[0]
    rng = np.random.default_rng(ri)
    support = np.stack([rng.permutation(K)[:5] for _ in range(M)], 1).astype(np.int32)  # (5, M) distinct rows
    support[3:, 0] = K  # neuron 0 has three synapses
    stack = lambda i: jnp.asarray(np.stack([a[i], b[i]]))  # noqa: E731
    for rule in (RULES[ri], PSD()):
        st, hy = rule.split()
        R = type(rule)
        dense = jax.jit(lambda et, er, sg, su, *sp: gather_support(  # noqa: B023
            mean_change(R, st, hy, et, er, K, sg, *sp, delay_ms=1.0), su))  # noqa: B023
        on_support = jax.jit(lambda et, er, sg, su, re, *sp: support_change(  # noqa: B023
            R, st, hy, et, er, re, su, K, sg, *sp, delay_ms=1.0))  # noqa: B023
        with jax.enable_x64(True):
            args = (jnp.asarray(ev_time), jnp.asarray(ev_rows), jnp.asarray(sign), jnp.asarray(support))
            spikes = [stack(i) for i in range(4, 9)]
            want = np.asarray(dense(*args, *spikes))
            got = np.asarray(on_support(*args, jnp.asarray(row_events(ev_rows, K)), *spikes))
        assert got.shape == support.shape and np.all(got[3:, 0] == 0)
        assert np.abs(want).max() > 1.0
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)


def test_support_sums_cancel_met_spikes_exactly():
    """On a support, as in the dense sums, a desired spike met exactly by an actual one contributes exactly 0."""
    from cpgjax.learn.resume import row_events, support_sums

    rng = np.random.default_rng(4)
    K, M, E = 50, 4, 120
    ev_time = np.sort(rng.uniform(0, 300, E))
    ev_rows = rng.integers(0, K, E)
    t = np.round(rng.uniform(5, 295, (M, 3)), 1)
    post = np.concatenate([t, t], 1)
    w = np.concatenate([np.full((M, 3), 6.0), np.full((M, 3), -6.0)], 1)
    support = np.tile(np.arange(0, K, 5, dtype=np.int32)[:, None], (1, M))
    sums = jax.jit(lambda et, re, su, pt, pw: support_sums(et, re, su, pt, pw, 4.0))
    args = (jnp.asarray(ev_time, jnp.float32), jnp.asarray(row_events(ev_rows, K)), jnp.asarray(support))
    got = np.asarray(sums(*args, jnp.asarray(post, jnp.float32), jnp.asarray(w, jnp.float32)))
    assert np.all(got == 0.0)
    half = np.asarray(sums(*args, jnp.asarray(post[:, :3], jnp.float32), jnp.asarray(w[:, :3], jnp.float32)))
    assert np.abs(half).max() > 1.0  # the desired spikes alone pair with the support's arrivals


@pytest.mark.parametrize("block", [4, 32])
def test_pair_sums_cancel_met_spikes_exactly(block, monkeypatch):
    """A desired spike met exactly by an actual one contributes exactly nothing (the coding window's rule relies on
    it), however the blocks order the sums, with other post spikes of the same neuron around them."""
    from cpgjax.learn import resume as R

    monkeypatch.setattr(R, "BLOCK", block)
    rng = np.random.default_rng(3)
    K, M, E = 50, 4, 120
    ev_time = np.sort(rng.uniform(0, 300, E))
    ev_rows = rng.integers(0, K, E)
    t = np.round(rng.uniform(5, 295, (M, 3)), 1)
    post = np.concatenate([t, t, np.round(rng.uniform(5, 295, (M, 2)), 1)], 1)  # desired, the same actual, others
    w = np.concatenate([np.full((M, 3), 6.0), np.full((M, 3), -6.0), np.full((M, 2), 6.0)], 1)
    sums = jax.jit(lambda et, er, pt, pw: R.pair_sums(et, er, K, pt, pw, 4.0))  # traced with this test's BLOCK
    with jax.enable_x64(True):
        for dtype in (jnp.float64, jnp.float32):
            args = (jnp.asarray(ev_time, dtype), jnp.asarray(ev_rows))
            met = np.asarray(sums(*args, jnp.asarray(post[:, :6], dtype), jnp.asarray(w[:, :6], dtype)))
            assert np.all(met == 0.0), dtype
            full = np.asarray(sums(*args, jnp.asarray(post, dtype), jnp.asarray(w, dtype)))
            rest = np.asarray(sums(*args, jnp.asarray(post[:, 6:], dtype), jnp.asarray(w[:, 6:], dtype)))
            assert np.array_equal(full, rest), dtype
