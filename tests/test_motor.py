"""The trainer's fast path: the upstream is independent of the motor pool, and cpgjax.learn.motor (vmapped) gives
the engine's motor spikes exactly in float64."""
import numpy as np
import pytest

import jax
import jax.numpy as jnp

from cpgjax import CPGConfig, Simulator, build_cpg
from cpgjax.learn import motor
from cpgjax.learn.upstream import coverage, cycle_inputs, simulate_upstream

SMALL = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=120, pfn_indegree=60, n_joints=1, neurons_per_joint=12)


def strong_weights(cpg, n_pools, seed=0):
    """Weights that make the motor neurons fire (the random initial ones leave them silent)."""
    rng = np.random.default_rng(seed)
    W = cpg.motor_weights
    return [np.where(W > 0, W * rng.uniform(40, 160, W.shape[1]), W * rng.uniform(0.5, 3, W.shape[1]))
            for _ in range(n_pools)]


@pytest.fixture(scope="module")
def small_runs():
    T = 2400.0
    cpg0 = build_cpg(SMALL)
    Ws = strong_weights(cpg0, 3)
    out = []
    for W in Ws:
        cpg = build_cpg(SMALL, motor_weights=W)
        res = Simulator(cpg.net, cpg.inputs(T), record_spikes="all", x64=True).run(T)
        out.append((cpg, W, res))
    up = simulate_upstream(SMALL, T, x64=True)
    return T, out, up


def test_upstream_does_not_depend_on_motor_pool(small_runs):
    T, runs, up = small_runs
    a, b = runs[0][0].net.populations["pfn"]
    ref = None
    for cpg, W, res in runs:
        s, t = res.of("pfn")
        key = (s.tolist(), t.tolist())
        assert ref is None or key == ref  # three different motor weight sets: the same PFN spikes
        ref = key
    s, t = runs[0][2].of("pfn")
    assert np.array_equal(np.sort(res.steps()[(res.senders >= a) & (res.senders < b)]), np.sort(up.steps))
    assert up.n_cycles >= 3 and up.rows.size > 100


def test_motor_layer_equals_engine_float64(small_runs):
    T, runs, up = small_runs
    sub = motor.sub_steps(0.1)
    chunk = sub * 8
    cycles = np.arange(up.n_cycles)
    ci = cycle_inputs(up, cycles, chunk=chunk)
    with jax.enable_x64(True):
        prop = motor.motor_propagators(0.1, jnp.float64)
        W = jnp.asarray(np.stack([w for _, w, _ in runs]))
        M = W.shape[2]
        st = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (3,) + x.shape), motor.motor_init(M, jnp.float64))
        f = jax.jit(jax.vmap(lambda W, st, r, o, n: motor.run_span(prop, W, st, r, o, n, chunk=chunk, sub=sub,
                                                                  max_spikes=64), in_axes=(0, 0, None, None, None)))
        total = 0
        for c in cycles:  # carried cycle to cycle, as the continuous run
            st, rec = f(W, st, ci.chunk_rows[c], ci.chunk_offs[c], ci.n_steps[c])
            steps, count = np.asarray(rec.steps), np.asarray(rec.count)
            for b, (cpg, _, res) in enumerate(runs):
                a, _ = cpg.net.populations["motor"]
                # the judge's cycle: stamps [onsets[c], onsets[c+1]), time 0 at onsets[c]; span step j is j h ms
                stamps = res.steps() + 1
                m = (res.senders >= a) & (stamps >= up.onsets[c]) & (stamps < up.onsets[c + 1])
                eng = sorted(zip((res.senders[m] - a).tolist(), (stamps[m] - up.onsets[c]).tolist()))
                mine = sorted((i, int(x)) for i in range(M) for x in steps[b, i] if x >= 0)
                assert count[b].sum() == len(mine)
                assert mine == eng, f"pool {b}, cycle {c}"
                total += len(eng)
    assert total > 300  # the comparison covers many spikes


def test_wrong_delay_does_not_match(small_runs):
    """Negative control: arrivals one step late change the motor spikes."""
    T, runs, up = small_runs
    sub = motor.sub_steps(0.1)
    late = up._replace(delay_steps=up.delay_steps + 1)
    ci, cl = cycle_inputs(up, [1], chunk=sub * 8), cycle_inputs(late, [1], chunk=sub * 8)
    with jax.enable_x64(True):
        prop = motor.motor_propagators(0.1, jnp.float64)
        W = jnp.asarray(runs[0][1])
        st = motor.motor_init(W.shape[1], jnp.float64)
        r1 = motor.run_span(prop, W, st, ci.chunk_rows[0], ci.chunk_offs[0], ci.n_steps[0], chunk=sub * 8, sub=sub, max_spikes=32)
        r2 = motor.run_span(prop, W, st, cl.chunk_rows[0], cl.chunk_offs[0], cl.n_steps[0], chunk=sub * 8, sub=sub, max_spikes=32)
    assert int(r1[1].count.sum()) > 10
    assert not np.array_equal(np.asarray(r1[1].steps), np.asarray(r2[1].steps))


def test_coverage_figures_match_a_plain_loop(small_runs):
    """upstream.coverage against a plain Python loop over the cycle's grid steps: the share of steps whose last
    PFN arrival (strictly before the step) lies more than w ms back, and the largest gap between arrivals."""
    _, _, up = small_runs
    cov = coverage(up, 1)
    arr = sorted((up.steps + up.delay_steps).tolist())
    s0, s1 = int(up.onsets[1]), int(up.onsets[2])
    for w in (1.0, 3.0, 5.0):
        n_far = 0
        for g in range(s0, s1):
            before = [a for a in arr if a < g]
            n_far += (not before) or (g - before[-1]) * up.resolution > w
        assert cov[f"no_arrival_{w:g}ms"] == pytest.approx(n_far / (s1 - s0), abs=1e-12)
    inside = [a for a in arr if s0 <= a < s1]
    assert cov["largest_gap_ms"] == pytest.approx(max(b - a for a, b in zip(inside, inside[1:])) * up.resolution)
    assert 0 < cov["no_arrival_5ms"] < cov["no_arrival_1ms"] < 1  # a small PFN leaves gaps of every size


def test_span_freeze_keeps_state():
    """After n_steps the state is frozen: a span cut short ends in the state a shorter scan reaches."""
    with jax.enable_x64(True):
        prop = motor.motor_propagators(0.1, jnp.float64)
        rng = np.random.default_rng(0)
        W = jnp.asarray(rng.uniform(0, 400, (5, 4)))
        rows = jnp.asarray([[0, 1, 2, 5], [3, 4, 5, 5]], jnp.int32)
        offs = jnp.asarray([[3, 10, 30, 0], [2, 7, 0, 0]], jnp.int32)
        st = motor.motor_init(4, jnp.float64)
        kw = dict(chunk=42, sub=21, max_spikes=4)
        a, _ = motor.run_span(prop, W, st, rows, offs, jnp.int32(50), **kw)
        b, _ = motor.run_span(prop, W, st, rows[:2], offs[:2], jnp.int32(50), **kw)
        # the same 50 steps with a third, empty chunk appended
        rows3 = jnp.concatenate([rows, jnp.full((1, 4), 5, jnp.int32)])
        c, _ = motor.run_span(prop, W, st, rows3, jnp.concatenate([offs, jnp.zeros((1, 4), jnp.int32)]), jnp.int32(50), **kw)
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        np.testing.assert_array_equal(np.asarray(x), np.asarray(z))


def test_motor_layer_equals_engine_float64_with_the_tonic_reaching_the_motor_pool():
    """CPGConfig.motor_tonic_gain > 0: in the full network the tonic generator reaches motor neuron i with the
    weight -gain * sum_k W[k, i]; the motor layer, given the tonic's arrivals (cycle_inputs(tonic=True)) and
    the same weights (run_span(tonic_w=...)), gives the engine's motor spikes exactly in float64, from cycle 1 on
    (cycle 0's span starts at rest at the first H0 spike, after the tonic's first few spikes; their trace has
    decayed below float64's resolution by cycle 1). Negative control: the motor layer without the tonic row
    misses that input and differs."""
    T = 2400.0
    cfg = SMALL.replace(motor_tonic_gain=0.004)
    W = strong_weights(build_cpg(SMALL), 1, seed=3)[0]
    cpg = build_cpg(cfg, motor_weights=W)
    res = Simulator(cpg.net, cpg.inputs(T), record_spikes="all", x64=True).run(T)
    up = simulate_upstream(cfg, T, x64=True)
    assert up.tonic_steps.size == 600  # 250 Hz for 2.4 s
    sub = motor.sub_steps(0.1)
    chunk = sub * 8
    cycles = np.arange(up.n_cycles)
    ci = cycle_inputs(up, cycles, chunk=chunk, tonic=True)
    plain = cycle_inputs(up, cycles, chunk=chunk)
    np.testing.assert_array_equal(ci.ev_rows, plain.ev_rows)  # the learning rule sees PFN arrivals only
    a, _ = cpg.net.populations["motor"]
    stamps = res.steps() + 1
    with jax.enable_x64(True):
        prop = motor.motor_propagators(0.1, jnp.float64)
        Wj = jnp.asarray(W)
        tonic_w = -0.004 * Wj.sum(0)
        assert float(jnp.abs(tonic_w).max()) > 5.0  # a tonic input that matters
        f = jax.jit(lambda st, r, o, n, tw: motor.run_span(prop, Wj, st, r, o, n, chunk=chunk, sub=sub,
                                                           max_spikes=64, tonic_w=tw))
        st = st0 = motor.motor_init(W.shape[1], jnp.float64)
        total = differ = 0
        for c in cycles:
            st, rec = f(st, ci.chunk_rows[c], ci.chunk_offs[c], ci.n_steps[c], tonic_w)
            m = (res.senders >= a) & (stamps >= up.onsets[c]) & (stamps < up.onsets[c + 1])
            eng = sorted(zip((res.senders[m] - a).tolist(), (stamps[m] - up.onsets[c]).tolist()))
            mine = sorted((i, int(x)) for i in range(W.shape[1]) for x in np.asarray(rec.steps)[i] if x >= 0)
            st0, rec0 = f(st0, plain.chunk_rows[c], plain.chunk_offs[c], plain.n_steps[c], jnp.zeros_like(tonic_w))
            if c == 0:
                continue
            assert mine == eng, f"cycle {c}"
            total += len(eng)
            differ += sorted((i, int(x)) for i in range(W.shape[1]) for x in np.asarray(rec0.steps)[i] if x >= 0) != eng
    assert total > 100 and differ >= 1


def test_spike_steps_dated_at_every_phase_of_the_window():
    """A neuron under an input far above threshold fires as soon as its refractory period ends: every ``sub`` =
    refractory + 1 steps. Those spikes fall on every step of the simulation's windows of ``sub - 1`` steps in turn,
    where the spike step is read from the refractory counter; each one is where the closed form puts it, the count
    is exact past the kept slots, and the span's end (mid-window, frozen) keeps its spikes too."""
    sub = motor.sub_steps(0.1)
    n_steps = 995  # the last window (steps 980-999) holds the span's end and a spike (991)
    with jax.enable_x64(True):
        for dtype, merged in ((jnp.float64, False), (jnp.float32, True)):
            prop = motor.motor_propagators(0.1, dtype)
            W = jnp.asarray([[1e7, 0.0], [0.0, 1e7], [0.0, 0.0]], dtype)  # neuron 0 from row 0, neuron 1 from row 1
            chunk = sub * 4
            nch = -(-1100 // chunk)
            rows = np.full((nch, chunk), 2, np.int32)
            offs = np.zeros((nch, chunk), np.int32)
            for t in range(nch * chunk):  # row 0 arrives in every step from 3 on, row 1 once at step 10
                c, o = divmod(t, chunk)
                if t >= 3:
                    rows[c, o], offs[c, o] = 0, o
            rows[0, 0], offs[0, 0] = 1, 10
            st, rec = motor.run_span(prop, W, motor.motor_init(2, dtype), jnp.asarray(rows), jnp.asarray(offs),
                                     jnp.int32(n_steps), chunk=chunk, sub=sub, max_spikes=60, merged=merged)
            steps, count = np.asarray(rec.steps), np.asarray(rec.count)
            want = np.arange(4, n_steps, sub)  # the first spike one step after the first arrival, then every sub
            assert count[0] == want.size and steps[0][: want.size].tolist() == want.tolist(), dtype
            assert set(np.asarray(want) % (sub - 1)) == set(range(sub - 1))  # every step of the windows
            s1 = steps[1][: count[1]]
            assert s1[0] == 11 and np.all(np.diff(s1) >= sub)  # one arrival: the first spike the step after it
            assert int(np.asarray(st.r)[0]) == sub - 1 - (n_steps - 1 - want[-1])  # frozen at the span's end
