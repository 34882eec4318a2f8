"""Speed control: the tonic input reaching the PFN (``CPGConfig.w_tonic_pfn``), the PFN timing-map benchmark and
the ideal-warp motor benchmark, each against a reference (the network as built before, the full network)."""
import os
import sys

import numpy as np
import pytest

from cpgjax import CPGConfig, build_cpg

from cpgjax.cpg import analysis
from cpgjax.cpg.builder import tonic_scale
from cpgjax.learn.evaluate import run_full

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

SMALL = dict(phase_durations=(300.0, 300.0), pfn_size=200, pfn_indegree=100, w_drive=(200.0, 1100.0))


def _tonic(inp):
    g = inp.spike_generators[0]  # the tonic drive is the first generator
    return g.targets, g.weights


def test_w_tonic_pfn_off_by_default_and_scaled_per_neuron_when_on():
    cpg = build_cpg(CPGConfig(**SMALL))
    tg, w = _tonic(cpg.inputs(500.0))
    chain = np.concatenate([cpg.indices(f"chain{k}") for k in range(2)])
    np.testing.assert_array_equal(np.sort(tg), np.sort(chain))  # off: only H, interneurons and T, as the authors
    assert np.all(w == 100.0)
    on = build_cpg(CPGConfig(**SMALL, w_tonic_pfn=80.0))
    tg2, w2 = _tonic(on.inputs(500.0))
    pfn = on.indices("pfn")
    np.testing.assert_array_equal(tg2, np.concatenate([chain, pfn]))
    p = on.net.params
    need = (p.V_th - p.E_L)[pfn] - p.I_e[pfn] * p.tau_m[pfn] / p.C_m[pfn]
    rheobase = np.maximum(need, 0.05 * 15.0) * p.C_m[pfn] / p.tau_m[pfn]  # pA
    np.testing.assert_allclose(w2[chain.size:], 80.0 * rheobase / 375.0, rtol=1e-12)
    assert tonic_scale(15.0, 250.0, 10.0, 0.0) == pytest.approx(1.0)  # a NEST-default neuron: the weight itself
    # the rest of the network is the same
    np.testing.assert_array_equal(cpg.net.weight, on.net.weight)
    with pytest.raises(ValueError, match="w_tonic_pfn"):
        CPGConfig(**SMALL, w_tonic_pfn=-1.0)


def test_pfn_timing_benchmark_finds_the_tonic_lever_shortens_latencies():
    """The benchmark at a tiny size: without the lever the PFN's latencies barely follow the rate (ratio ~0.96
    against links that shrink to ~0.68), so time-normalised spikes move by ~4 ms at 500 Hz; with the tonic
    reaching the PFN the latency ratio falls near the links' and the error to ~1.3 ms."""
    import pfn_timing

    out = pfn_timing.main(["--tiny", "--levers", "base,tonic_pfn_100"])
    base, lever = (out["levers"][k]["rates"]["500"] for k in ("base", "tonic_pfn_100"))
    assert base["latency_ratio"] > 0.9 and base["link_ratio"] < 0.75
    assert base["cycle_normalised"]["median_abs_ms"] > 3.0
    assert lever["cycle_normalised"]["median_abs_ms"] < 0.5 * base["cycle_normalised"]["median_abs_ms"]
    assert lever["latency_ratio"] < 0.75
    assert out["levers"]["base"]["rates"]["250"]["cycle_normalised"]["median_abs_ms"] == 0.0  # its own reference


def test_pfn_timing_calibration_bounds_a_per_neuron_tonic_weight():
    """The per-neuron tonic weight's bound at a tiny size (measured: median |e| 3.95 ms without the tonic, 1.28 ms
    at 100 pA; 47.5% of the neurons change sign between the two; the other 52.5% keep median |e| 1.86 ms at their better
    weight; over all neurons median 0.20 ms, p90 2.82 ms): the lever works on the bulk, a per-neuron choice leaves a tail of neurons it cannot reach."""
    import pfn_timing

    cal = pfn_timing.main(["--tiny", "--calibrate", "0,100"])["calibration"]
    off, on = cal["per_weight"]["0"], cal["per_weight"]["100"]
    assert off["median_abs_ms"] > 3.0 and on["median_abs_ms"] < 0.5 * off["median_abs_ms"]
    pn = cal["per_neuron"]
    assert 0.2 < pn["share_with_zero_in_range"] < 0.8
    assert pn["share_without_zero"] == pytest.approx(1.0 - pn["share_with_zero_in_range"])
    assert pn["residual_all"]["median_abs_ms"] < 0.5 < 2.0 < pn["residual_all"]["p90_abs_ms"]
    assert pn["residual_without_zero"]["median_abs_ms"] > 0.5  # the neurons no weight in range zeroes
    with pytest.raises(SystemExit):
        pfn_timing.main(["--tiny", "--calibrate", "100"])  # one weight: nothing to calibrate between


def test_warped_motor_replays_the_full_network_exactly():
    """The ideal-warp benchmark's motor replay (spike generators carrying the upstream's PFN spikes) at scale 1
    reproduces the motor spikes of the full network, spike for spike; with the mean compensation at scale 1
    (a zero bias) too."""
    import motor_warp as MW

    cfg = CPGConfig(**SMALL, n_joints=1, neurons_per_joint=6)
    cpg = build_cpg(cfg)
    W = np.where(cpg.motor_weights > 0, cpg.motor_weights * 40.0, cpg.motor_weights)[None]
    wm = MW.WarpedMotor(cfg, W, np.array([6]), max(MW.JUDGED) + 1)
    got = wm.run(1.0)
    res, full, _ = run_full(cfg, W, np.array([6]), wm.t_sim)
    on = analysis.cycle_onsets(res, full)
    a, _ = full.net.populations["motor"]
    s, t = res.of("motor")
    n = 0
    for ci, c in enumerate(MW.JUDGED):
        for i in range(6):
            ref = t[(s == a + i) & (t >= on[c]) & (t < on[c + 1])] - on[c]
            n += ref.size
            np.testing.assert_allclose(got[0][ci][i], ref, atol=1e-9)
    assert n > 100
    comp = wm.run(1.0, mean_comp=True)
    assert all(np.array_equal(x, y) for cg, cc in zip(got[0], comp[0]) for x, y in zip(cg, cc))
    # negative control: a 2% time warp moves spikes
    warped = wm.run(0.98)
    assert not all(np.array_equal(x, y) for cg, cw in zip(got[0], warped[0]) for x, y in zip(cg, cw))


def test_motor_tonic_gain_for_the_trainers_network():
    """1000 x the slope of 1/period against the rate, 250-500 Hz, on the recommended network: its periods are
    1000.0 and 718.8 ms, so the gain is 1000 (1/718.8 - 1/1000) / 250 (718.3 ms and 0.1% more gain before the
    regular train was made exact: the value benchmarks/configs/motor_gain.toml keeps)."""
    from cpgjax.cpg.analysis import motor_tonic_gain_for
    from cpgjax.learn.presets import recommended

    cfg, _ = recommended()
    g = motor_tonic_gain_for(cfg)
    assert g == pytest.approx(1000 * (1 / 718.8 - 1 / 1000.0) / 250, rel=1e-3)
    assert g == pytest.approx(1.5664e-3, rel=2e-3)  # the value in benchmarks/configs/motor_gain.toml
    with pytest.raises(ValueError, match="rates"):
        motor_tonic_gain_for(cfg, (500.0, 250.0))


def test_the_recommended_starter_enters_the_orbit_in_cycle_1():
    """orbit_start on the recommended network at 250 Hz finds its starter time: from there every cycle from 1 on is
    within 1 ms of the periodic orbit (cycle 1: 0.6 ms, then exact), where the authors' 5.0 ms spends cycles 1-4
    off it (cycle 4 by 5.2 ms: the step into the orbit). Times between them lock later or into a cycle of two
    lengths (5.5 ms: never within 1 ms)."""
    from cpgjax.learn.presets import RECOMMENDED_T_START, recommended

    cfg, _ = recommended()
    ts, table = analysis.orbit_start(cfg.replace(t_start=5.0), 250.0)
    assert ts == RECOMMENDED_T_START == cfg.t_start
    assert len(table) == 40 and [t for t, _, _ in table[:2]] == [5.0, 5.1]
    entry = {round(t, 1): e for t, e, _ in table}
    assert entry[5.0] == 5 and entry[5.5] is None and entry[7.9] == 1
    assert sorted(t for t, e in entry.items() if e == 1) == [5.1, 5.2, 7.8, 7.9, 8.0, 8.4]  # 7.8-8.0: the longest run
    dev = analysis.orbit_deviation(cfg)
    assert dev[1] == pytest.approx(0.6, abs=1e-6) and dev[2:].max() < 1e-6
    old = analysis.orbit_deviation(cfg.replace(t_start=5.0))
    assert old[4] == pytest.approx(5.2, abs=1e-6) and old[5:].max() < 1e-6
    with pytest.raises(ValueError, match="regular"):
        analysis.orbit_start(cfg.replace(tonic_kind="poisson"))


def test_per_phase_time_normalisation_maps_each_phase_onto_the_reference():
    """speed_modulation.py's per-phase map: a spike in phase k goes linearly from that cycle's phase k onto the
    reference's phase k; with a phase missing it falls back to the whole-cycle scale."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import speed_modulation as S

    ref = np.array([0.0, 200.0, 500.0, 700.0, 1000.0])
    cyc = [np.array([0.0, 150.0, 330.0, 480.0, 700.0]), np.array([0.0, np.nan, 330.0, 480.0, 700.0])]
    w = S.per_phase_warp(cyc, ref)
    t = np.array([0.0, 75.0, 150.0, 240.0, 480.0, 590.0])
    np.testing.assert_allclose(w(0, t), [0.0, 100.0, 200.0, 350.0, 700.0, 850.0])
    np.testing.assert_allclose(w(1, t), t * 1000.0 / 700.0)
    # a pattern whose spikes move with each phase survives the per-phase map, not the whole-cycle one
    ref_cycles = [[np.array([100.0]), np.array([600.0])]]
    moved = [[np.array([75.0]), np.array([405.0])]]  # the same phase positions in the 150/180/150/220 ms cycle
    assert S.fidelity(ref_cycles, moved, S.per_phase_warp(cyc[:1], ref)) == (1.0, 0.0)
    right, shift = S.fidelity(ref_cycles, moved, 1000.0 / 700.0)
    assert right == 1.0 and shift > 10.0


def test_jittered_upstream_moves_each_pfn_neuron_by_one_offset():
    """Every PFN neuron's spikes move by one whole number of steps of its own (spread ~ sd), the cycles and the
    tonic stay, the spikes stay sorted; sd 0 is the raster itself; a bad sd is refused."""
    from cpgjax.learn.upstream import jittered, simulate_upstream

    cfg = CPGConfig(**SMALL)
    up = simulate_upstream(cfg, 1500.0)
    j = jittered(up, 1.0, seed=3)
    assert np.all(np.diff(j.steps) >= 0)
    np.testing.assert_array_equal(j.onsets, up.onsets)
    np.testing.assert_array_equal(j.tonic_steps, up.tonic_steps)
    shifts = []
    for r in np.unique(up.rows):
        a, b = np.sort(up.steps[up.rows == r]), np.sort(j.steps[j.rows == r])
        assert a.size == b.size and np.unique(b - a).size == 1  # one offset per neuron
        shifts.append(int(b[0] - a[0]))
    sd_steps = np.std(shifts)
    assert 7 < sd_steps < 13  # 1 ms = 10 steps
    same = jittered(up, 0.0, seed=3)
    np.testing.assert_array_equal(same.steps, up.steps)
    np.testing.assert_array_equal(same.rows, up.rows)
    with pytest.raises(ValueError, match="sd_ms"):
        jittered(up, -1.0, seed=0)


def test_speed_jitter_trains_over_the_copies_and_records_them():
    """The benchmark at a tiny size: one training span per copy and the raster (rates all 250 Hz), the folder
    loads for the judge and says what it was trained over."""
    import json as _json
    import speed_jitter

    out = speed_jitter.main(["--tiny", "--copies", "2", "--jitter-ms", "0.5", "--epochs", "3"])
    info = _json.load(open(os.path.join(out["out"], "train.json")))
    assert info["train_config"]["tonic_hz"] == [250.0, 250.0, 250.0]
    assert info["upstream_jitter"] == {"sd_ms": 0.5, "copies": 2, "seeds": [1, 2]}
    assert info["epochs_run"] == 3 and len(info["history"]["cycle"]) == 3
    assert sorted(set(info["history"]["cycle"])) == [0, 2, 4]  # one span of each upstream (2 cycles each)
    from cpgjax.learn.checkpoint import load_weights

    cfg, W, n_motor = load_weights(out["out"])
    assert W.shape[0] == 2 and len(n_motor) == 2  # both targets exported


def test_constructed_readout_plays_each_desired_spike_with_one_strong_synapse():
    """construct_readout: one weight of WEIGHT_PA per desired spike, on excitatory PFN neurons that fire once per
    cycle in every run given, aimed within the PFN's coverage; in the full network each neuron then fires as
    often as desired (the count holds) near its desired times; bad arguments are refused."""
    from cpgjax.learn.readout import WEIGHT_PA, construct_readout, cycle_map
    from cpgjax.learn.upstream import simulate_upstream
    from cpgjax.learn.train import TrainConfig, prepare
    from cpgjax.sim.inputs import RateSchedule

    cfg = CPGConfig(**SMALL, n_joints=1, neurons_per_joint=6)
    p = prepare(cfg, TrainConfig(skip_cycles=2, train_cycles=2), None, n_random=2, pool_sizes=(4, 6), target_seed=1)
    ref = p.upstreams[0][0]
    other = simulate_upstream(cfg, cfg.run_ms(6, 400.0), tonic=RateSchedule.constant(400.0))
    sign = p.pfn_sign[0]
    W, info = construct_readout(ref, p.targets, sign, cycles=[2, 3], others=[other])
    n_spikes = np.bincount(p.targets.target, minlength=2)
    for b in range(2):
        nz = W[b] != 0
        assert np.all(W[b][nz] == WEIGHT_PA) and nz.sum() == n_spikes[b]  # one synapse per desired spike, its own
        assert np.all(sign[np.any(nz, axis=1)] > 0)  # excitatory neurons only
    m_ref, m_oth = cycle_map(ref, [2, 3]), cycle_map(other, [2, 3])
    rows = np.flatnonzero(np.any(W != 0, axis=(0, 2)))
    assert m_ref.reliable[rows].all() and m_oth.reliable[rows].all()
    assert 0.5 < info["share_of_pfn"] <= 1.0 and info["aim_error"]["median_ms"] < 3.0  # a sparse PFN (400 neurons)
    # weighing the residual trades aim for timing that holds (each choice's argmin: the implementation's check)
    _, info_r = construct_readout(ref, p.targets, sign, cycles=[2, 3], others=[other], residual_weight=0.5)
    assert info_r["residual_of_chosen"]["median_ms"] <= info["residual_of_chosen"]["median_ms"]
    assert info_r["aim_error"]["median_ms"] >= info["aim_error"]["median_ms"]
    _, info_w = construct_readout(ref, p.targets, sign, cycles=[2, 3], others=[other], aim_window_ms=1.0)
    assert info_w["residual_of_chosen"]["median_ms"] <= info["residual_of_chosen"]["median_ms"]
    # judged in the full network at the reference rate: the counts are the desired ones, the spikes near them
    from cpgjax.learn.evaluate import evaluate

    ev = evaluate(cfg, p.targets, W, cycles=[2, 3])
    assert ev.summary()["share_neurons_right"] >= 0.9
    with pytest.raises(ValueError, match="weight_pa"):
        construct_readout(ref, p.targets, sign, cycles=[2], weight_pa=-1.0)
    with pytest.raises(ValueError, match="pfn_sign"):
        construct_readout(ref, p.targets, sign[:3], cycles=[2])
    for bad in ((2600.0, 1250.0), (0.0, 2000.0), (1250.0,), "wide", (float("nan"), 2600.0)):
        with pytest.raises(ValueError, match="tune_pa"):
            construct_readout(ref, p.targets, sign, cycles=[2], tune_latency=True, tune_pa=bad)


def test_phase_normalised_cycle_map_follows_each_phase_apart():
    """cycle_map with a phase_frame: two phases of 100 and 300 ms at the reference; at another rate phase 0
    lasts 50 ms and phase 1 250 ms (unlike the cycle: 400 -> 300 ms). A neuron 20 ms into phase 1 is 20 ms
    into it at both rates when each phase is normalised apart (closed form: 100 + 20 * 300 / 250 = 124 ms at the
    other rate, against 124 at the reference only with this frame); normalised over the whole cycle it moves. An
    upstream without phase onsets is refused by name."""
    from cpgjax.learn.readout import cycle_map, phase_frame
    from cpgjax.learn.upstream import Upstream

    def up(d0, d1, t_in_phase1):  # 4 cycles of phases (d0, d1) ms at 0.1 ms; neuron 0 at t_in_phase1 into phase 1
        P = d0 + d1
        on = np.arange(5) * P * 10
        ph = np.column_stack([on[:-1], on[:-1] + d0 * 10])
        steps = ph[:, 1] - 1 + int(t_in_phase1 * 10) - 1  # stamp s: step s - 1; arrival = step + delay (1 step)
        return Upstream(rows=np.zeros(4, np.int32), steps=steps.astype(np.int64), onsets=on.astype(np.int64), n_pfn=1,
                        delay_steps=1, n_steps=int(on[-1]) + 10, resolution=0.1, phase_onsets=ph.astype(np.int64))

    ref, other = up(100.0, 300.0, 24.0), up(50.0, 250.0, 20.0)
    frame = phase_frame(ref, [0, 1, 2])
    assert np.allclose(frame[0], [0.0, 100.0]) and np.allclose(frame[1], [100.0, 300.0])
    m_ref, m_oth = cycle_map(ref, [0, 1, 2], frame), cycle_map(other, [0, 1, 2], frame)
    assert np.isclose(m_ref.time_ms[0], 124.0) and np.isclose(m_oth.time_ms[0], 100.0 + 20.0 * 300.0 / 250.0)
    assert m_ref.period_ms == m_oth.period_ms == 400.0
    c_ref, c_oth = cycle_map(ref, [0, 1, 2]), cycle_map(other, [0, 1, 2])  # the whole cycle: 124 vs 70 * 400 / 300
    assert abs(c_oth.time_ms[0] * c_ref.period_ms / c_oth.period_ms - c_ref.time_ms[0]) > 30.0
    with pytest.raises(ValueError, match="no phase onsets"):
        phase_frame(ref._replace(phase_onsets=np.zeros((0, 0), np.int64)), [0])


def test_motor_timing_judges_a_candidate_by_the_motor_spike_it_causes_across_rates():
    """cycle_map(latency_ms=L) normalises arrival + L (closed form: 20 ms into a 250 ms phase that lasts 300 ms
    at the reference, L = 3: 100 + 23 * 300 / 250 = 127.6 ms). Two PFN neurons arrive 24 ms into phase 1 at the
    reference; at the other rate neuron 0 arrives 20 ms in (its arrival scales with the phase), neuron 1 19.5 ms
    in (its motor spike 3 ms later scales: (19.5 + 3) * 1.2 = 27). construct_readout picks neuron 0 by arrival
    and neuron 1 with motor_timing (each the one with no residual by its measure; the other's is 0.6 ms)."""
    from cpgjax.learn.readout import construct_readout, cycle_map, phase_frame
    from cpgjax.learn.targets import Targets

    ref, other = _two_phase_upstream(100.0, 300.0, [24.0, 24.0]), _two_phase_upstream(50.0, 250.0, [20.0, 19.5])
    cyc = [0, 1, 2]
    frame = phase_frame(ref, cyc)
    assert np.allclose(cycle_map(other, cyc, frame, 3.0).time_ms, [100 + 23 * 1.2, 100 + 22.5 * 1.2])
    assert np.allclose(cycle_map(ref, cyc, frame, 3.0).time_ms, [127.0, 127.0])
    tg = Targets(np.array([1]), np.zeros(1, np.int64), np.zeros(1, np.int64), np.array([124.0 + 2.7]))
    kw = dict(cycles=cyc, others=[other], residual_weight=1.0, normalise="phase", latency_ms=3.0)
    W, info = construct_readout(ref, tg, np.ones(2), **kw)
    Wm, info_m = construct_readout(ref, tg, np.ones(2), motor_timing=True, **kw)
    assert np.flatnonzero(W[0, :, 0]).tolist() == [0] and np.flatnonzero(Wm[0, :, 0]).tolist() == [1]
    assert info["residual_of_chosen"]["max_ms"] == pytest.approx(0.0, abs=1e-9) and info_m["motor_timing"]
    assert info_m["residual_of_chosen"]["max_ms"] == pytest.approx(0.0, abs=1e-9)


def _two_phase_upstream(d0, d1, ts):
    """An upstream run of 4 cycles of two phases (d0, d1) ms at 0.1 ms, PFN neuron i arriving ts[i] ms into
    phase 1 in every cycle."""
    from cpgjax.learn.upstream import Upstream

    on = np.arange(5) * (d0 + d1) * 10
    ph = np.column_stack([on[:-1], on[:-1] + d0 * 10])
    st = np.stack([ph[:, 1] - 2 + int(round(t * 10)) for t in ts], axis=1).ravel()  # arrival = step + 1
    rows = np.tile(np.arange(len(ts), dtype=np.int32), 4)
    o = np.argsort(st, kind="stable")
    return Upstream(rows=rows[o], steps=st[o].astype(np.int64), onsets=on.astype(np.int64), n_pfn=len(ts),
                    delay_steps=1, n_steps=int(on[-1]) + 10, resolution=0.1, phase_onsets=ph.astype(np.int64))


def test_a_group_of_pfn_neurons_per_spike_cancels_their_moves_across_rates():
    """construct_readout(group=k): five PFN neurons arrive 24 ms into phase 1 at the reference; at the other rate
    (phase 1: 300 -> 250 ms) they arrive 20 + d ms in, d = 0.5, -0.5, 1.5, 0.3, -0.2 ms, a time-normalised move of
    1.2 d = +0.6, -0.6, +1.8, +0.36, -0.24 ms. One synapse: neuron 4 (residual 0.24 ms). A group of 2 adds the
    neuron whose move cancels best: neuron 3 (mean move 0.06 ms); of 3, then neuron 1 (mean 0.16 ms); each member
    carries WEIGHT_PA / k. In the full network a group of two per desired spike keeps the counts as one synapse
    does. A group that cannot be filled, and bad arguments, are refused by name."""
    from cpgjax.learn.readout import WEIGHT_PA, construct_readout
    from cpgjax.learn.targets import Targets

    d = np.array([0.5, -0.5, 1.5, 0.3, -0.2])
    ref, other = _two_phase_upstream(100.0, 300.0, [24.0] * 5), _two_phase_upstream(50.0, 250.0, 20.0 + d)
    tg = Targets(np.array([1]), np.zeros(1, np.int64), np.zeros(1, np.int64), np.array([124.0 + 2.7]))
    kw = dict(cycles=[0, 1, 2], others=[other], residual_weight=1.0, normalise="phase")
    for k, members, resid in ((1, [4], 0.24), (2, [3, 4], 0.06), (3, [1, 3, 4], 0.16)):
        W, info = construct_readout(ref, tg, np.ones(5), group=k, **kw)
        assert np.flatnonzero(W[0, :, 0]).tolist() == members
        assert np.allclose(W[0, members, 0], WEIGHT_PA / k) and info["group"] == k
        assert info["residual_of_chosen"]["max_ms"] == pytest.approx(resid, abs=1e-6)
        assert info["aim_error"]["max_ms"] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="no 6 PFN neurons left"):
        construct_readout(ref, tg, np.ones(5), group=6, **kw)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="group"):
            construct_readout(ref, tg, np.ones(5), group=bad, **kw)
    with pytest.raises(ValueError, match="tune_latency"):
        construct_readout(ref, tg, np.ones(5), group=2, tune_latency=True, **kw)
    with pytest.raises(ValueError, match="group_span_ms"):
        construct_readout(ref, tg, np.ones(5), group=2, group_span_ms=0.0, **kw)
    # in the full network: two half-weight synapses per desired spike fire the motor neuron once, near its time
    from cpgjax.learn.evaluate import evaluate
    from cpgjax.learn.train import TrainConfig, prepare

    cfg = CPGConfig(**{**SMALL, "pfn_size": 600}, n_joints=1, neurons_per_joint=6)  # a denser PFN: 1200 neurons
    p = prepare(cfg, TrainConfig(skip_cycles=2, train_cycles=2), None, n_random=2, pool_sizes=(4, 6), target_seed=1)
    W2, info2 = construct_readout(p.upstreams[0][0], p.targets, p.pfn_sign[0], cycles=[2, 3], group=2)
    assert np.all((W2 == 0) | (W2 == WEIGHT_PA / 2)) and (W2 != 0).sum() == 2 * p.targets.target.size
    ev = evaluate(cfg, p.targets, W2, cycles=[2, 3]).summary()
    assert ev["share_neurons_right"] >= 0.9 and info2["aim_error"]["median_ms"] < 3.0


def test_the_window_choice_plays_each_spike_deepest_inside_its_window_at_every_rate():
    """construct_readout(window_ends_ms=...): windows of 20 ms; motor spikes (arrival + 2.7 ms) at the reference
    at 124.9, 129.7, 131.5, 138.1 and 126.1 ms. At the other rate phase 1 lasts 250 of the reference's 300 ms;
    an arrival t' ms into it puts its motor spike at 100 + 1.2 (t' + 2.7) ms time-normalised: moves of +0.54,
    +5.94, -0.66, +0.54 and +15.54 ms (the 2.7 ms latency does not shrink: +0.54 for a perfectly scaling arrival).
    Depth inside the window (120, 140] at both rates (closed form): 4.9, 4.36, 8.5, 1.36 and -1.64 ms. Four
    motor neurons with a spike anywhere in that window: the first gets the deepest (neuron 2), the next the
    deepest of the safe ones (>= 4 ms) not used yet (0, then 1), the fourth the deepest again (2). A neuron's
    two spikes are played >= 10 ms apart: after 138.1 ms the next window's deepest (147.1 ms) is barred and
    154.3 is played. played_targets gives the spikes played; bad windows are refused by name."""
    from cpgjax.learn.readout import WEIGHT_PA, construct_readout, played_targets
    from cpgjax.learn.targets import Targets

    ends = np.arange(1, 21) * 20.0
    # a move of 1.2 (t' + 2.7) - (t + 2.7) (t, t' ms into phase 1 at the reference and the other rate)
    ref = _two_phase_upstream(100.0, 300.0, [22.2, 27.0, 28.8, 35.4, 23.4])
    other = _two_phase_upstream(50.0, 250.0, [18.5, 27.0, 23.0, 29.5, 32.0])
    kw = dict(cycles=[0, 1, 2], others=[other], normalise="phase", window_ends_ms=ends)
    tg = Targets(np.array([4]), np.zeros(4, np.int64), np.arange(4, dtype=np.int64), np.full(4, 121.0))
    W, info = construct_readout(ref, tg, np.ones(5), **kw)
    assert [np.flatnonzero(W[0, :, i]).tolist() for i in range(4)] == [[2], [0], [1], [2]]
    assert np.all(W[W != 0] == WEIGHT_PA) and info["pfn_neurons_used"] == 3
    assert info["window_margin"]["max_ms"] == pytest.approx(8.5, abs=1e-6)
    assert info["window_margin"]["median_ms"] == pytest.approx((4.9 + 8.5) / 2, abs=1e-6)
    assert info["window_margin"]["share_outside"] == 0.0 and info["window_margin"]["share_safe"] == 1.0
    played = played_targets(ref, W, [0, 1, 2], normalise="phase")
    assert played.neuron.tolist() == [0, 1, 2, 3] and np.allclose(played.time_ms, [131.5, 124.9, 129.7, 131.5])
    alone = Targets(np.array([1]), np.zeros(1, np.int64), np.zeros(1, np.int64), np.array([139.0]))
    Wa, _ = construct_readout(ref, alone, np.array([1, 1, -1, 1, 1]), **kw)  # neuron 2 inhibitory: not a candidate
    assert np.flatnonzero(Wa[0, :, 0]).tolist() == [0]
    # the gap: motor spikes at 138.1 (depth 1.36), 147.1 (7.1) and 154.3 ms (5.16), each moving +0.54 ms
    ref2 = _two_phase_upstream(100.0, 300.0, [35.4, 44.4, 51.6])
    other2 = _two_phase_upstream(50.0, 250.0, [29.5, 37.0, 43.0])
    tg2 = Targets(np.array([2]), np.zeros(3, np.int64), np.array([0, 0, 1]), np.array([125.0, 150.0, 150.0]))
    W2, info2 = construct_readout(ref2, tg2, np.ones(3), **{**kw, "others": [other2]})
    assert [np.flatnonzero(W2[0, :, i]).tolist() for i in range(2)] == [[0, 2], [1]]
    assert info2["window_margin"]["share_safe"] == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="window_ends_ms"):
        construct_readout(ref, tg, np.ones(5), **{**kw, "window_ends_ms": ends[::-1]})
    with pytest.raises(ValueError, match="group"):
        construct_readout(ref, tg, np.ones(5), group=2, **kw)
    with pytest.raises(ValueError, match="past the last window"):
        construct_readout(ref, tg, np.ones(5), **{**kw, "window_ends_ms": ends[:5]})


def test_the_window_weight_fires_one_spike_per_arrival_in_a_fast_run_where_the_default_weight_does_not():
    """WINDOW_WEIGHT_PA: eight arrivals at equal intervals on resting NEST-default motor neurons (the engine,
    float64): 1500 pA fires exactly eight spikes at every interval of 4.5-16 ms; 2000 pA (WEIGHT_PA) more than
    eight at 5-12 ms (its current outlasts the refractory period), exactly eight from 12.5 ms."""
    from cpgjax.learn.readout import WEIGHT_PA, WINDOW_WEIGHT_PA
    from cpgjax.sim.engine import Simulator
    from cpgjax.sim.inputs import Inputs
    from cpgjax.sim.network import NetworkBuilder
    from cpgjax.sim.neuron import make_params

    gaps = np.arange(4.5, 16.5, 0.5)
    counts = {}
    for w in (WINDOW_WEIGHT_PA, WEIGHT_PA):
        b = NetworkBuilder(0.1)
        m = b.add("m", make_params(gaps.size))
        inp = Inputs()
        for i, g in enumerate(gaps):
            inp.add_spike_generator(list(10.0 + g * np.arange(8)), m[i:i + 1], w, 1.0, 0.1)
        r = Simulator(b.build(), inp, x64=True).run(150.0)
        counts[w] = np.bincount(np.asarray(r.senders) - int(m[0]), minlength=gaps.size)
    assert (counts[WINDOW_WEIGHT_PA] == 8).all()
    assert (counts[WEIGHT_PA][(gaps >= 5.0) & (gaps <= 12.0)] > 8).all() and (counts[WEIGHT_PA][gaps >= 12.5] == 8).all()


def test_latency_curve_and_a_tuned_readout_aim_each_spike_by_its_weight():
    """latency_curve: one motor spike at every listed weight, later the weaker the synapse (4.8 ms at 1250 pA,
    2.2 ms at 2600 pA, the engine in float64; closed check: the 2000 pA default's 2.7 ms); tune_latency then aims
    each desired spike alone in its neuron (30 ms each side) that has a candidate 2.2-4.8 ms before it within the grid, with weights in that range (on
    this sparse 400-neuron PFN the median aim error falls by a third at least), and in the full network the counts hold and
    the spikes land closer than the untuned readout's."""
    from cpgjax.learn.evaluate import evaluate
    from cpgjax.learn.readout import LATENCY_MS, TUNE_PA, WEIGHT_PA, construct_readout, latency_curve
    from cpgjax.learn.train import TrainConfig, prepare

    w, lat = latency_curve()
    assert np.all(np.diff(lat) <= 0) and lat[0] == pytest.approx(4.8) and lat[-1] == pytest.approx(2.2)
    assert lat[np.argmin(np.abs(w - WEIGHT_PA))] == pytest.approx(LATENCY_MS)
    cfg = CPGConfig(**SMALL, n_joints=1, neurons_per_joint=6)
    p = prepare(cfg, TrainConfig(skip_cycles=2, train_cycles=2), None, n_random=2, pool_sizes=(4, 6), target_seed=1)
    ref, sign = p.upstreams[0][0], p.pfn_sign[0]
    W0, info0 = construct_readout(ref, p.targets, sign, cycles=[2, 3])
    W, info = construct_readout(ref, p.targets, sign, cycles=[2, 3], tune_latency=True)
    nz = W[W != 0]
    assert nz.min() >= TUNE_PA[0] and nz.max() <= TUNE_PA[1] and info["tune_latency"]
    assert info["aim_error"]["median_ms"] <= info0["aim_error"]["median_ms"] * 2 / 3  # measured: 0.88 against 1.60 ms
    s0 = evaluate(cfg, p.targets, W0, cycles=[2, 3]).summary()
    s1 = evaluate(cfg, p.targets, W, cycles=[2, 3]).summary()
    assert s1["share_neurons_right"] >= 0.9 and s1["mean_shift_ms"] < s0["mean_shift_ms"]


def test_constructed_start_trains_only_its_own_synapses():
    """constructed_start: each target starts at its constructed readout with support_only on; the trainer's rule
    then changes those weights only (every other weight stays exactly 0, none turns inhibitory), and it moves
    them: started untuned (2000 pA each), some weight changes and every count stays right; bad calibration rates
    are refused. (At this learning rate the rule moves a 2000 pA synapse by about 1 pA per epoch: the mean shift
    stays where the construction put it.)"""
    from cpgjax.learn.evaluate import evaluate
    from cpgjax.learn.readout import WEIGHT_PA, constructed_start
    from cpgjax.learn.train import TrainConfig, fit, prepare

    cfg = CPGConfig(**SMALL, n_joints=1, neurons_per_joint=6)
    p = prepare(cfg, TrainConfig(skip_cycles=2, train_cycles=2, epochs=6, tol_ms=0.5), None, n_random=2, pool_sizes=(4, 6),
                target_seed=1)
    q, info = constructed_start(p, calibrate_hz=(400.0,), tune_latency=False, residual_weight=0.0)
    assert q.train_config.support_only and info["calibration_rates_hz"] == [400.0] and info["cycles"] == [2, 3]
    W0 = q.start_weights
    assert set(np.unique(W0)) == {0.0, WEIGHT_PA}
    W = fit(q, progress=False).trainer.weights()
    assert np.all(W[W0 == 0] == 0) and np.all(W >= 0)
    assert np.any(W[W0 != 0] != WEIGHT_PA)
    s0 = evaluate(cfg, p.targets, W0, cycles=[2, 3]).summary()
    s1 = evaluate(cfg, p.targets, W, cycles=[2, 3]).summary()
    print(f"\nconstructed start, 2000 pA each: mean shift {s0['mean_shift_ms']:.2f} ms; trained on its support: "
          f"{s1['mean_shift_ms']:.2f} ms")
    assert s1["share_neurons_right"] >= s0["share_neurons_right"]
    with pytest.raises(ValueError, match="calibrate_hz"):
        constructed_start(p, calibrate_hz=(-5.0,))
    with pytest.raises(ValueError, match="support_only"):
        TrainConfig(support_only="yes")


def test_speed_construct_writes_a_folder_the_judge_reads():
    import json as _json
    import speed_construct

    judged = speed_construct.main(["--tiny", "--calibrate", "", "--cycles", "1-3", "--judge", "x.json"])
    assert judged["construction"]["cycles"] == [1, 2, 3] and len(judged["per_cycle"]) == 9
    assert 0.0 <= judged["share_learned_cycles_1_9"] <= judged["share_learned_cycles_1_3"] <= 1.0
    out = speed_construct.main(["--tiny", "--calibrate", "400", "--residual-weight", "0.5"])
    info = _json.load(open(os.path.join(out["out"], "construct.json")))
    assert info["calibration_rates_hz"] == [400.0] and info["residual_weight"] == 0.5 and info["n_targets"] == 2
    from cpgjax.learn.checkpoint import load_weights

    cfg, W, n_motor = load_weights(out["out"])
    assert W.shape[0] == 2 and (W > 0).sum() >= 2
