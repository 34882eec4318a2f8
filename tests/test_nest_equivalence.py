"""cpgjax against the real NEST simulator (``pip install nest-simulator``; the ``test`` extra)."""
import functools

import numpy as np
import pytest

from cpgjax import CPGConfig, build_cpg

from cpgjax.sim import interop
from cpgjax.sim.engine import Simulator

from conftest import random_network, require_nest

require_nest()

SEEDS = list(range(20))


@functools.lru_cache(maxsize=None)
def _case(seed):
    """Random network ``seed`` (5 .. 60 neurons) and NEST's 1 s spike trains for it (computed once per session,
    shared by the float64 and the float32 tests)."""
    n = 5 + (seed * 37) % 56
    neurons, conns, gens = random_network(seed, n)
    rv = list(range(min(n, 4)))
    return n, neurons, conns, gens, rv, interop.simulate_nest(neurons, conns, gens, 1000.0, record_v=rv)


def _same(a, b):
    return np.array_equal(a["senders"], b["senders"]) and np.array_equal(a["times"], b["times"])


def _shift_stats(a, b):
    """Fraction of NEST's spikes reproduced at the same step, and the largest shift (steps) of a spike
    matched to the nearest one of the same neuron."""
    same, worst = 0, 0
    for s in np.unique(b["senders"]):
        tb = b["times"][b["senders"] == s]
        ta = a["times"][a["senders"] == s]
        same += np.isin(np.round(tb, 4), np.round(ta, 4)).sum()
        if ta.size and tb.size:
            d = np.abs(tb[:, None] - ta[None, :]).min(1)
            worst = max(worst, int(round(d.max() / 0.1)))
        elif ta.size != tb.size:
            worst = max(worst, 10**6)
    return same / max(len(b["times"]), 1), worst, len(a["times"]) - len(b["times"])


@pytest.mark.parametrize("seed", SEEDS)
def test_random_network_identical_to_nest(seed):
    n, neurons, conns, gens, rv, ref = _case(seed)
    got = interop.simulate(neurons, conns, gens, 1000.0, x64=True, record_v=rv)
    assert len(ref["times"]) > 50, "the network should be active"
    assert _same(got, ref), f"seed {seed}: float64 spike trains differ from NEST"
    # NEST's multimeter reports steps 1 .. T-1; compare on common stamps
    common, ia, ib = np.intersect1d(np.round(got["V_times"], 4), np.round(ref["V_times"], 4), return_indices=True)
    assert common.size >= 9990
    assert np.abs(got["V_m"][ia] - ref["V_m"][ib]).max() < 1e-9


def test_float32_agreement_matches_the_documented_figures():
    """Float32 against NEST on the same 20 random networks (the README's figures: 16 of 20 identical; in the
    others a spike moved by a float32 rounding cascade, worst 77.6% of spikes at the same step). Runs on its
    own (NEST's references are cached, not read from another test)."""
    rows = []
    for seed in SEEDS:
        n, neurons, conns, gens, _, ref = _case(seed)
        f32 = interop.simulate(neurons, conns, gens, 1000.0, x64=False)
        frac, worst, dcount = _shift_stats(f32, ref)
        rows.append((seed, n, len(ref["times"]), frac, worst, dcount, _same(f32, ref)))
    ident = sum(r[6] for r in rows)
    print(f"\nfloat32 vs NEST: {ident}/{len(rows)} networks identical; "
          f"spikes at the same step {min(r[3] for r in rows):.4f} (worst network); "
          f"largest shift {max(r[4] for r in rows)} steps")
    for r in rows:
        print("  seed %2d n=%2d spikes=%5d same-step=%.4f max-shift=%d count-diff=%d identical=%s" % r)
    assert ident >= 16, f"{ident}/20 float32 runs identical to NEST; the README says 16"
    assert min(r[3] for r in rows) >= 0.7755, "the worst network fell below the documented 77.6% (rounded) same-step"


def test_default_cpg_identical_to_nest():
    """The default CPG (4 phases, 4234 neurons, ~2 M synapses) exported with to_nest, 2 s."""
    cpg = build_cpg(CPGConfig())
    inp = cpg.inputs(2000.0)
    ref = interop.run_in_nest(cpg.net, inp, 2000.0)
    res = Simulator(cpg.net, inp, x64=True).run(2000.0)
    got = {"senders": res.senders + 1, "times": res.times}
    assert len(ref["times"]) > 50_000
    assert _same(got, ref)


def test_wrong_propagator_fails_comparison(monkeypatch):
    """Negative control: a slightly wrong P31 must break the agreement."""
    import cpgjax.sim.engine as engine
    from cpgjax.sim import neuron

    neurons, conns, gens = random_network(3, 40)
    ref = interop.simulate_nest(neurons, conns, gens, 1000.0)
    real = neuron.propagators

    def wrong(params, h):
        p = real(params, h)
        return p._replace(P31_ex=p.P31_ex * 1.01)

    monkeypatch.setattr(engine, "propagators", wrong)
    got = interop.simulate(neurons, conns, gens, 1000.0, x64=True)
    assert not _same(got, ref)


def test_delay_off_by_one_fails_comparison():
    """Negative control: every delay one step longer must break the agreement."""
    neurons, conns, gens = random_network(5, 40)
    ref = interop.simulate_nest(neurons, conns, gens, 1000.0)
    bad = dict(conns, delay=conns["delay"] + 0.1)
    got = interop.simulate(neurons, bad, gens, 1000.0, x64=True)
    assert not _same(got, ref)


def test_missing_v_m_follows_nests_rule_in_interop_and_make_params():
    """NEST keeps V_m at its default -70 mV when only E_L is given (Create with {"E_L": -80} has V_m = -70), and
    make_params and interop do the same: the membrane trace of a lone neuron with E_L = -80 (relaxing from -70)
    equals NEST's, read from a NEST node created with E_L only."""
    import nest

    from cpgjax import make_params

    assert make_params(1, E_L=-80.0).V_m[0] == -70.0
    nest.set_verbosity("M_ERROR")
    nest.ResetKernel()
    node = nest.Create("iaf_psc_alpha", params={"E_L": -80.0})
    assert node.get("V_m") == -70.0
    neurons = {"E_L": np.array([-80.0]), "I_e": np.array([0.0])}
    conns = {k: np.zeros(0) for k in ("pre", "post", "weight", "delay")}
    got = interop.simulate(neurons, conns, None, 50.0, x64=True, record_v=[0])
    assert got["V_m"][0, 0] > -70.1 and got["V_m"][-1, 0] < -79.0  # from -70 toward E_L
    ref = interop.simulate_nest(neurons, conns, None, 50.0, record_v=[0])
    common, ia, ib = np.intersect1d(np.round(got["V_times"], 4), np.round(ref["V_times"], 4), return_indices=True)
    assert common.size > 400 and np.abs(got["V_m"][ia, 0] - ref["V_m"][ib, 0]).max() < 1e-9


def test_first_window_generator_spikes_and_chunk_crossing_arrivals_are_exact():
    """Found by benchmarks/scaling.py: when the first window's spike-generator events overflowed a bucket's
    capacity, the step that delivered them before the first window dropped the excess silently, and float64
    runs of generator-driven networks differed from NEST from the first milliseconds. Generators now arrive
    through each chunk's table of arrivals (no capacity to overflow); this network floods the first window
    and, with 3 ms chunks and delays of 1 and 2.5 ms, sends many spikes whose arrival lies in the next chunk:
    identical to NEST, and a run in 3 ms chunks identical to one in 5000-step chunks."""
    from cpgjax import Inputs, Network, make_params

    rng = np.random.default_rng(0)
    n = 400
    pre = rng.integers(0, n, 4000).astype(np.int32)
    post = rng.integers(0, n, 4000).astype(np.int32)
    net = Network(make_params(n), pre, post, np.where(rng.random(4000) < 0.8, 40.0, -120.0),
                  rng.integers(10, 21, 4000).astype(np.int32), 0.1, {"all": (0, n)})
    inp = Inputs()
    for g in range(200):  # 200 generators of out-degree 300 firing in the first 1 ms window, then later
        inp.add_spike_generator(0.1 * np.unique(np.r_[rng.integers(1, 100, 8), rng.integers(100, 1000, 4)]),
                                rng.choice(n, 300, replace=False), 60.0, 1.0 if g % 2 else 2.5, 0.1)
    sim = Simulator(net, inp, x64=True)
    res = sim.run(100.0)
    short = Simulator(net, inp, x64=True, chunk_steps=30).run(100.0)
    ref = interop.run_in_nest(net, inp, 100.0)
    got = {"senders": res.senders + 1, "times": res.times}
    assert len(ref["times"]) > 200
    assert _same(got, ref) and _same(got, {"senders": short.senders + 1, "times": short.times})


def _nest_result(cpg, t_sim, tonic=None):
    """NEST's run of ``cpg`` as a :class:`cpgjax.SimResult` (0-based senders), for :mod:`cpgjax.cpg.analysis`."""
    from cpgjax.sim.engine import SimResult

    ref = interop.run_in_nest(cpg.net, cpg.inputs(t_sim, tonic=tonic), t_sim)
    z = np.zeros((0, 0))
    return SimResult(np.asarray(ref["senders"], np.int64) - 1, np.asarray(ref["times"], np.float64), z, np.zeros(0),
                     np.zeros(0, np.int64), t_sim, cpg.net.n, cpg.net.resolution, cpg.net.populations)


def test_npg_periods_pinned_in_the_tests_are_nests():
    """The NPG periods other tests pin (the self-sustaining preset's 788.1 / 704.5 / 664.2 ms at 250 / 400 /
    500 Hz, its 1034 ms after the tonic cut, the authors' 1000.3 ms) come from NEST itself, not only from
    cpgjax: NEST runs the same networks and its spike trains give the same periods (and are the same trains)."""
    from cpgjax.cpg import analysis
    from cpgjax.sim.inputs import RateSchedule

    cases = [(CPGConfig.self_sustaining(n_joints=0, pfn_size=0), 4000.0, r, p)
             for r, p in ((250.0, 788.1), (400.0, 704.5), (500.0, 664.2))]
    cases.append((CPGConfig.authors(n_joints=0, pfn_size=0), 4000.0, 250.0, 1000.3))
    for cfg, t_sim, rate, pinned in cases:
        cpg = build_cpg(cfg)
        tonic = RateSchedule.constant(rate)
        nres = _nest_result(cpg, t_sim, tonic)
        res = Simulator(cpg.net, cpg.inputs(t_sim, tonic=tonic), x64=True).run(t_sim)
        assert _same({"senders": res.senders, "times": res.times}, {"senders": nres.senders, "times": nres.times})
        p = float(np.median(analysis.periods(nres, cpg)[1:]))
        assert p == pytest.approx(pinned, abs=3), (cfg.w_chain if hasattr(cfg, "w_chain") else cfg, rate, p)
    cpg = build_cpg(CPGConfig.self_sustaining(n_joints=0, pfn_size=0, tonic_stop=3000.0))
    nres = _nest_result(cpg, 9000.0)
    on = analysis.cycle_onsets(nres, cpg)
    after = np.diff(on)[on[1:] > 3000.0 + 1100]
    assert after.size >= 4 and np.allclose(after, 1034.0, atol=2.0), after
