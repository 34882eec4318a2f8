"""Behaviour of the CPG (the authors' network as docs/design.md describes it, and the default's changes)."""
import numpy as np
import pytest

from cpgjax import CPGConfig, RateSchedule, Simulator, build_cpg
from cpgjax.cpg import analysis as A

CONFIGS = {"2-phase": (300.0, 300.0), "4-phase": (200.0, 300.0, 200.0, 300.0)}


def run(cfg, t_sim, tonic=None, x64=False):
    cpg = build_cpg(cfg)
    res = Simulator(cpg.net, cpg.inputs(t_sim, tonic=tonic), x64=x64).run(t_sim)
    return cpg, res


@pytest.mark.parametrize("name", list(CONFIGS))
def test_phases_in_order_one_at_a_time_for_20_cycles(name):
    durations = CONFIGS[name]
    cfg = CPGConfig.npg_only(phase_durations=durations)
    t_sim = 23 * sum(durations) + 500
    cpg, res = run(cfg, t_sim)
    iv = A.phase_intervals(res, cpg)
    p = A.periods(res, cpg)
    print(f"\n{name}: {len(p)} cycles, period {p.mean():.1f} +- {p.std():.1f} ms, "
          f"phase lengths {[round(float(np.mean(i[:, 1] - i[:, 0])), 1) for i in iv]}, "
          f"max overlap {A.max_overlap(iv):.1f} ms")
    assert len(p) >= 20
    assert A.in_order(iv)
    assert A.max_overlap(iv) <= 5.0
    assert abs(p[-5:].mean() - p[:5].mean()) / p.mean() < 0.02  # drift
    assert p.std() / p.mean() < 0.02
    assert abs(p.mean() - sum(durations)) / sum(durations) < 0.10  # at 250 Hz


def test_period_falls_monotonically_with_tonic_rate():
    cfg = CPGConfig.npg_only()
    curve = {}
    for rate in (200, 250, 300, 333, 400, 500, 600):
        cpg, res = run(cfg, 6000.0, RateSchedule.constant(rate))
        curve[rate] = float(np.median(A.periods(res, cpg)))
    lowest = None
    for rate in (100, 125, 150, 175, 185, 200):
        cpg, res = run(cfg, 4000.0, RateSchedule.constant(rate))
        if len(A.periods(res, cpg)) >= 2:
            lowest = rate
            break
    print("\nperiod (ms) vs tonic rate (Hz):", {k: round(v, 1) for k, v in curve.items()},
          "| lowest oscillating rate tried:", lowest)
    vals = [curve[r] for r in sorted(curve)]
    assert all(a > b for a, b in zip(vals, vals[1:]))
    assert 1100 < curve[200] < 1230 and 680 < curve[500] < 760  # NEST 3.10: 1163 and 719 ms
    assert lowest is not None and lowest >= 150  # NEST: no oscillation at 150-175 Hz


def test_rate_change_mid_phase_changes_that_phase():
    cfg = CPGConfig.npg_only()
    cpg, base = run(cfg, 3000.0)
    iv = A.phase_intervals(base, cpg)[1]  # phase 1 (300 ms)
    lo, hi = iv[1]  # its second occurrence
    t_switch = float(np.round((lo + 0.5 * (hi - lo)) / 0.1) * 0.1)
    _, fast = run(cfg, 3000.0, RateSchedule.constant(500.0))
    fast_len = float(np.mean(np.diff(A.phase_intervals(fast, cpg)[1], axis=1)))
    _, sw = run(cfg, 3000.0, RateSchedule((0.0, t_switch), (250.0, 500.0)))
    iv_sw = A.phase_intervals(sw, cpg)[1]
    k = int(np.argmin(np.abs(iv_sw[:, 0] - lo)))
    new_len = float(iv_sw[k, 1] - iv_sw[k, 0])
    base_len = float(hi - lo)
    print(f"\nphase 1: {base_len:.1f} ms at 250 Hz, {fast_len:.1f} ms at 500 Hz, "
          f"{new_len:.1f} ms with a switch at {t_switch:.1f} ms (mid-phase)")
    assert iv_sw[k, 0] == pytest.approx(lo, abs=0.05)  # same onset: the switch came after it
    assert fast_len + 5 < new_len < base_len - 5


@pytest.fixture(scope="module")
def default_run():
    return run(CPGConfig(), 4500.0)


def test_pfn_fires_once_per_cycle_and_spreads(default_run):
    cpg, res = default_run
    c = A.pfn_counts_per_cycle(res, cpg)
    spread = A.pfn_spread(res, cpg)
    once, at_most = float(np.mean(c == 1)), float(np.mean(c <= 1))
    print(f"\ndefault CPG: {c.shape[0]} cycles, PFN exactly once {once:.4f}, at most once {at_most:.4f}, "
          f"silent {np.mean(c == 0):.4f}, largest tenth {spread:.3f}")
    assert c.shape[0] >= 3
    # the README's figures (measured: 0.9880, 0.9996, 0.197), each with a margin of a few neurons
    assert at_most >= 0.999 and once >= 0.985
    assert spread <= 0.20


def test_authors_preset_behaviour():
    """The authors' values, as their NEST code ran: a clean 1000 ms cycle but only ~2/3 of the PFN fires."""
    cpg, res = run(CPGConfig.authors(), 3500.0)
    s = A.summary(res, cpg)
    print("\nauthors' preset:", {k: round(v, 4) if isinstance(v, float) else v for k, v in s.items()})
    assert abs(s["period_mean_ms"] - 1000.3) < 10
    # the README's 66.3% / 99.9% (measured 0.6627, 0.9993)
    assert 0.655 < s["pfn_exactly_once"] < 0.670
    assert s["pfn_at_most_once"] >= 0.999


def test_tonic_cut_and_stop_input():
    """Measured (the paper claims the NPG keeps oscillating without tonic input; with the authors'
    weights it does not): after the cut the NPG falls silent within ~40 ms. A stop input ends it too."""
    cut = 2500.0
    cpg, res = run(CPGConfig.npg_only(tonic_stop=cut), 4000.0)
    _, t = res.of("npg")
    last = float(t.max())
    print(f"\ntonic cut at {cut} ms: last NPG spike at {last:.1f} ms ({last - cut:.1f} ms later)")
    assert (t < cut).sum() > 100
    assert 0 < last - cut < 100
    stop = 2500.0
    cpg, res = run(CPGConfig.npg_only(stop_time=stop), 4000.0)
    _, t = res.of("npg")
    assert (t < stop).sum() > 100 and (t > stop + 20).sum() == 0


def test_self_sustaining_preset_runs_on_after_the_cut_until_the_stop_input():
    """CPGConfig.self_sustaining (chain 380 pA): with the drive on the period is shorter than the default's and
    still falls with the rate (788.1 / 704.5 / 664.2 ms at 250 / 400 / 500 Hz, NEST's figures too: test_nest_equivalence); cut at 3 s, the rhythm
    runs on, every phase in order, at its own 1034 ms period for the 6 s simulated after the cut; the stop
    input at 6 s ends it within 2 ms. The default preset stops within 100 ms of the same cut (above)."""
    from cpgjax.cpg import analysis

    periods = {}
    for rate in (250.0, 400.0, 500.0):
        cpg, res = run(CPGConfig.self_sustaining(n_joints=0, pfn_size=0), 4000.0, tonic=RateSchedule.constant(rate))
        periods[rate] = float(np.median(analysis.periods(res, cpg)[1:]))
    assert periods[250.0] == pytest.approx(788.1, abs=3) and periods[400.0] == pytest.approx(704.5, abs=3)
    assert periods[500.0] == pytest.approx(664.2, abs=3)
    cut = 3000.0
    cpg, res = run(CPGConfig.self_sustaining(n_joints=0, pfn_size=0, tonic_stop=cut), 9000.0)
    on = analysis.cycle_onsets(res, cpg)
    after = np.diff(on)[on[1:] > cut + 1100]  # the cycles wholly after the cut's transition
    assert after.size >= 4 and np.allclose(after, 1034.0, atol=2.0)
    assert analysis.in_order(analysis.phase_intervals(res, cpg)) and res.of("npg")[1].max() > 8900
    cpg, res = run(CPGConfig.self_sustaining(n_joints=0, pfn_size=0, tonic_stop=cut, stop_time=6000.0), 9000.0)
    _, t = res.of("npg")
    assert (t > 3100).sum() > 100 and 6000.0 < t.max() < 6002.0


def test_populations_are_named_and_cover_the_network():
    cpg = build_cpg(CPGConfig(pfn_size=40))
    pops = cpg.net.populations
    cfg = cpg.config
    assert cpg.net.n == sum(pops[f"npg{k}"][1] - pops[f"npg{k}"][0] for k in range(4)) + 2 * 4 * 40 + 200
    for k in range(4):
        assert pops[f"I{k}"][1] - pops[f"I{k}"][0] == cfg.n_interneurons(k)
        subs = [pops[f"pfn{k}.{j}"] for j in range(cfg.n_interneurons(k) + 1)]
        assert subs[0][0] == pops[f"pfn{k}"][0] and subs[-1][1] == pops[f"pfn{k}"][1]
    assert [pops[f"joint{j}"][1] - pops[f"joint{j}"][0] for j in range(8)] == [25] * 8
    inh = cpg.pfn_inhibitory
    assert abs(inh.mean() - 0.2) < 0.01
    assert (cpg.motor_weights[inh] < 0).all() and (cpg.motor_weights[~inh] > 0).all()


def test_drive_delays():
    """drive_delay=(lo, hi): each chain -> PFN drive synapse gets a grid delay in [lo, hi] (spread over it);
    by default every drive synapse has the common delay, and the rest of the network is the same."""
    def drive_delays(cpg):
        net, pops = cpg.net, cpg.net.populations
        a, b = pops["pfn"]
        chain = np.zeros(net.n, bool)
        for k in range(4):
            chain[pops[f"chain{k}"][0]: pops[f"chain{k}"][1]] = True
        m = chain[net.pre] & (net.post >= a) & (net.post < b)
        return net.delay[m], m
    base = build_cpg(CPGConfig(pfn_size=60))
    d0, m0 = drive_delays(base)
    assert m0.sum() == 4 * 60 and set(d0.tolist()) == {10}
    spread = build_cpg(CPGConfig(pfn_size=60, drive_delay=(1.0, 5.0)))
    d1, m1 = drive_delays(spread)
    assert np.array_equal(m0, m1) and d1.min() >= 10 and d1.max() <= 50 and len(set(d1.tolist())) > 20
    assert np.array_equal(base.net.delay[~m0], spread.net.delay[~m1])


@pytest.mark.parametrize("kw, match", [
    ({"phase_durations": (300.0,)}, "at least 2 phases"),
    ({"phase_durations": (300.0, 50.0)}, "must be >= 70.0 ms"),
    ({"pfn_params": "random"}, "pfn_params"),
    ({"drive_delay": (0.0, 5.0)}, "drive_delay"),
    ({"drive_delay": (5.0, 1.0)}, "drive_delay"),
    ({"drive_delay": (1.0, float("nan"))}, "drive_delay"),
    ({"drive_delay": 3.0}, "drive_delay"),
    # bad-input probes: each was once a traceback or a silently wrong network
    ({"chain_link_ms": 0}, r"chain_link_ms = 0: expected a finite time > 0"),
    ({"chain_link_ms": -1.0}, r"chain_link_ms = -1.0: expected a finite time > 0"),
    ({"pfn_size": 2.5}, r"pfn_size = 2.5: expected an integer >= 0"),
    ({"resolution": 0.0}, r"resolution = 0.0: expected a step"),
    ({"tonic": 250.0}, r"tonic = 250.0: expected a cpgjax.RateSchedule"),
    ({"t_start": -1.0}, r"t_start = -1.0: expected a finite time >= one step"),
    ({"seed": -1}, r"seed = -1: expected an integer >= 0"),
    ({"w_chain": float("nan")}, r"w_chain = nan: expected a finite weight"),
    ({"delay": 0.05}, r"CPGConfig.delay\[0\] = 0.05 ms is not a multiple of the resolution 0.1 ms$"),
    ({"d_chain": 0.0}, r"CPGConfig.d_chain\[0\] = 0.0 ms is below one step"),
    ({"w_drive": (1100.0, 50.0)}, r"w_drive = \(1100.0, 50.0\): expected \(lo, hi\)"),
    ({"w_motor_inh": (-5.0, 3.0)}, r"w_motor_inh = \(-5.0, 3.0\): expected inhibitory weights"),
    ({"tonic_stop": float("nan")}, r"tonic_stop = nan: expected a time >= 0 ms"),
    ({"neurons_per_joint": True}, r"neurons_per_joint = True: expected an integer"),
    ({"phase_durations": ("a", 300.0)}, r"phase_durations = \('a', 300.0\): expected a tuple"),
])
def test_bad_config(kw, match):
    with pytest.raises(ValueError, match=match):
        CPGConfig(**kw)


def test_mirror_halves_plays_each_phase_s_pfn_again_half_a_cycle_on():
    """CPGConfig(mirror_halves=True): phase k + 2's PFN is phase k's draw neuron for neuron (Table-1 parameters,
    drive weights, lateral inhibition, motor signs); run at 250 Hz on the walking layout (its cycle, 1448 ms, and
    each half a whole number of tonic periods), each PFN neuron's mirror fires half a cycle after it (the median
    neuron exactly, 90% within 0.2 ms), where drawn apart (the default) they do not. Halves that differ are
    refused."""
    from cpgjax.cpg.builder import mirror_pfn
    from cpgjax.learn import readout as R

    for mirrored in (False, True):
        cfg = CPGConfig(phase_durations=(320.0, 350.0, 320.0, 350.0), pfn_size=40, mirror_halves=mirrored)
        cpg, mp = build_cpg(cfg), mirror_pfn(cfg)
        net, (a, b) = cpg.net, cpg.net.populations["pfn"]
        assert sorted(mp.tolist()) == list(range(b - a)) and np.array_equal(mp[mp], np.arange(b - a))
        same = [np.array_equal(getattr(net.params, f)[a:b][mp], getattr(net.params, f)[a:b])
                for f in ("V_th", "C_m", "tau_m", "E_L", "I_e")]
        assert all(same) if mirrored else not any(same)
        assert np.array_equal(cpg.pfn_inhibitory[mp], cpg.pfn_inhibitory) == mirrored
        into = (net.post >= a) & (net.post < b)
        drive = into & ~((net.pre >= a) & (net.pre < b)) & (net.weight > 0)  # the chain's drive: one per neuron
        w = np.zeros(b - a)
        w[net.post[drive] - a] = net.weight[drive]
        assert np.count_nonzero(drive) == b - a and np.array_equal(w[mp], w) == mirrored
        lat = into & (net.pre >= a) & (net.pre < b)
        key = lambda pre, post, wt: sorted(zip(pre.tolist(), post.tolist(), wt.tolist()))  # noqa: E731
        p, q = net.pre[lat] - a, net.post[lat] - a
        assert (key(mp[p], mp[q], net.weight[lat]) == key(p, q, net.weight[lat])) == mirrored
        up, = R.calibration_upstreams(cfg, [250.0], range(2, 5))
        m = R.cycle_map(up, range(2, 5))
        ok = m.reliable & m.reliable[mp]
        off = np.abs(np.mod(m.time_ms[mp] - m.time_ms, m.period_ms) - m.period_ms / 2)[ok]
        assert ok.mean() > 0.8
        if mirrored:
            assert np.median(off) < 1e-9 and np.percentile(off, 90) <= 0.2 + 1e-9, np.percentile(off, [50, 90])
        else:
            assert np.median(off) > 1.0
    with pytest.raises(ValueError, match=r"mirror_halves = True: expected False for phases \(300.0, 200.0, 250.0"):
        CPGConfig(phase_durations=(300.0, 200.0, 250.0, 300.0), mirror_halves=True)
    with pytest.raises(ValueError, match="mirror_halves"):
        CPGConfig(phase_durations=(300.0, 300.0, 300.0), mirror_halves=True)
    with pytest.raises(ValueError, match="mirror_halves = 1: expected True or False"):
        CPGConfig(mirror_halves=1)
