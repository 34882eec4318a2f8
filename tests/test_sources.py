"""Angle sources for deployment: the live CPG equals a batch simulation decoded afterwards, a live tonic
change equals the same change scheduled in advance, gaits and trajectory files."""
import numpy as np
import pytest

from cpgjax import CPGConfig, Inputs, NetworkBuilder, PopulationCode, RateSchedule, Simulator, build_cpg, make_params
from cpgjax.sim.inputs import RegularDrive, regular_spike_times
from cpgjax.robot import gaits
from cpgjax.live.sources import (READOUT_WEIGHT_PA, CPGSource, GaitSource, TrajectorySource,
                                  gait_readout_weights, load_trajectory, save_trajectory)

SMALL = CPGConfig(pfn_size=100)  # 8 x 25 motor neurons as on the robot, a smaller PFN for speed


@pytest.fixture(scope="module")
def readout():
    cpg = build_cpg(SMALL)
    W, info = gait_readout_weights(cpg, "walk")
    return build_cpg(SMALL, motor_weights=W), info


def test_regular_drive_matches_the_batch_train():
    d = RegularDrive(250.0, 0.1)
    a = np.concatenate([d.advance(137) for _ in range(50)])
    d.rate = 400.0
    b = np.concatenate([d.advance(137) for _ in range(50)])
    ref = regular_spike_times(RateSchedule((0.0, 685.0), (250.0, 400.0)), 1370.0, 0.1)
    assert np.array_equal(np.concatenate([a, b]), ref)
    with pytest.raises(ValueError, match="one spike per step"):
        d.rate = 20000.0


@pytest.mark.parametrize("rate", [200.0, 250.0, 350.0, 500.0, 600.0])
def test_a_regular_train_spikes_at_every_period_rounded_up_to_the_grid_for_a_minute(rate):
    """The k-th spike of a regular train at f Hz is stamped at k / f rounded up to the 0.1 ms grid, for 60 s
    (closed form, exact integer arithmetic): a float running sum of the phase drifted a step late after a few
    seconds at rates whose period is a whole number of steps (200 Hz from 7.1 s, 500 Hz from 3.4 s)."""
    t = regular_spike_times(RateSchedule.constant(rate), 60000.0, 0.1)
    k = np.arange(1, int(rate * 60) + 1, dtype=np.int64)
    want = -(-(k * 10000) // int(rate)) * 0.1  # ceil(k * 1e4 / f) steps of 0.1 ms
    assert t.size == k.size and np.allclose(t, want, rtol=0, atol=1e-9)


def test_a_live_drive_equals_the_batch_train_through_a_rate_change_for_a_minute():
    """Chunk by chunk as the live source draws it (100 ms chunks, the new rate from the next chunk) and in one
    piece from the schedule, a regular train switched from 250 to 500 Hz at 2.001 s is the same spike for spike
    over 60 s (the float running sum put them a step apart from 3.8 s on)."""
    d, out = RegularDrive(250.0, 0.1), []
    for c in range(600):
        if c == 20:
            d.rate = 500.0
        out.append(d.advance(1000 + (10 if c == 0 else 0)))
    live = np.concatenate(out)
    ref = regular_spike_times(RateSchedule((0.0, 2001.0), (250.0, 500.0)), 60001.0, 0.1)
    assert live.size > 29000 and np.array_equal(live, ref)


def test_a_jittered_regular_drive_is_the_same_train_live_and_in_batch():
    """jitter j: each interval is the period times 1 + U(-j, j) (in periods, before the grid), the mean rate the
    rate's; advanced in chunks of any size (and across a rate change) it is the batch train spike for spike;
    another seed draws another train; the count over 20 s keeps the rate; j = 0 is the clock-regular train; a jitter out of range is refused."""
    for j in (0.0, 0.05, 0.25):
        d = RegularDrive(250.0, 0.1, jitter=j, seed=[3, 1])
        a = np.concatenate([d.advance(n) for n in (1, 136, 999, 2, 3712)])  # 4850 steps
        d.rate = 400.0
        b = np.concatenate([d.advance(n) for n in (17, 4833)])
        ref = regular_spike_times(RateSchedule((0.0, 485.0), (250.0, 400.0)), 970.0, 0.1, jitter=j, seed=[3, 1])
        assert np.array_equal(np.concatenate([a, b]), ref)
        long = regular_spike_times(RateSchedule.constant(250.0), 20000.0, 0.1, jitter=j, seed=[3, 1])
        iv = np.diff(long)
        # the spike count: the intervals' running sum is a random walk, 3 of its standard deviations allowed
        assert abs(long.size - 5000) <= 1 + 3 * j * np.sqrt(5000 / 3) and iv.min() >= 4.0 * (1 - j) - 0.1 - 1e-9 and iv.max() <= 4.0 * (1 + j) + 0.1 + 1e-9
        if j:
            assert np.ptp(iv) > 1.5 * 4.0 * j  # the jitter spans most of its range
            other = regular_spike_times(RateSchedule.constant(250.0), 20000.0, 0.1, jitter=j, seed=[4, 1])
            assert not np.array_equal(other, long)
        else:
            assert np.array_equal(long, regular_spike_times(RateSchedule.constant(250.0), 20000.0, 0.1))
    with pytest.raises(ValueError, match=r"jitter 0.6: expected a share of the period in \[0, 0.45\]"):
        RegularDrive(250.0, 0.1, jitter=0.6)
    with pytest.raises(ValueError, match="tonic_jitter = -0.1: expected a share"):
        CPGConfig(tonic_jitter=-0.1)
    with pytest.raises(ValueError, match="tonic_jitter = 0.1: expected 0 with a Poisson"):
        CPGConfig(tonic_jitter=0.1, tonic_kind="poisson")


def test_live_tonic_change_equals_the_scheduled_change():
    """NPG driven live (tonic spikes appended tick by tick, rate switched at the 1.2 s tick) vs the same
    schedule given in advance: identical spike trains (float64). The engine has already been handed the
    spikes of its next window (1 ms), so the live change acts from 1201 ms."""
    cfg = CPGConfig.npg_only()
    cpg = build_cpg(cfg)
    T, t_sw = 2400.0, 1200.0
    sched = RateSchedule((0.0, t_sw + 1.0), (250.0, 400.0))
    batch = Simulator(cpg.net, cpg.inputs(T, tonic=sched), x64=True).run(T)
    sim = Simulator(cpg.net, cpg.inputs(0.0), x64=True)
    drive = RegularDrive(250.0, 0.1)
    m = sim.static.block
    ids, ts = [], []
    for k in range(int(T // 20)):
        if k * 20.0 == t_sw:
            drive.rate = 400.0
        need = int(round(sim.t_ms / 0.1)) + 200 + m
        sim.set_generator_spikes(0, drive.advance(need - drive.step), replace=False)
        r = sim.run(20.0)
        ids.append(r.senders)
        ts.append(r.times)
    assert np.array_equal(np.concatenate(ids), batch.senders) and np.array_equal(np.concatenate(ts), batch.times)
    assert batch.senders.size > 100


def test_set_generator_spikes_refuses_the_past():
    b = NetworkBuilder(0.1)
    n = b.add("n", make_params(1))
    inp = Inputs()
    inp.add_spike_generator([5.0], n, 2000.0, 1.0, 0.1)
    sim = Simulator(b.build(), inp)
    sim.run(10.0)
    with pytest.raises(ValueError, match="already delivered"):
        sim.set_generator_spikes(0, [10.0])
    with pytest.raises(ValueError, match="out of range"):
        sim.set_generator_spikes(3, [50.0])
    sim.set_generator_spikes(0, [30.0, 40.0])
    r = sim.run(50.0)
    assert r.times.size == 2 and (r.times > 30).all()


def test_readout_weight_gives_one_spike():
    counts = {}
    for w in (1000.0, READOUT_WEIGHT_PA, 3000.0):
        b = NetworkBuilder(0.1)
        m = b.add("m", make_params(1))
        inp = Inputs()
        inp.add_spike_generator([10.0], m, w, 1.0, 0.1)
        counts[w] = Simulator(b.build(), inp, x64=True).run(50.0).times.size
    assert counts == {1000.0: 0, READOUT_WEIGHT_PA: 1, 3000.0: 2}


def test_live_cpg_equals_batch_decoding(readout):
    cpg, info = readout
    n = 60
    src = CPGSource(cpg)  # background thread, 100 ms chunks
    live = np.array([src.next(0.02) for _ in range(n)])
    src.close()
    inline = CPGSource(cpg, background=False, lookahead_ms=20.0)  # one engine call per tick
    assert np.array_equal(np.array([inline.next(0.02) for _ in range(n)]), live)
    T = n * 20.0
    r = Simulator(cpg.net, cpg.inputs(T), record_spikes="motor").run(T)
    code = PopulationCode()
    batch = np.degrees(code.decode(r.senders - cpg.indices("motor")[0], r.times, n))
    assert np.array_equal(live, batch)
    assert live.max() > 60 and info["n_windows"] == int(info["period_ms"] // 20)


def test_live_cpg_follows_the_gait_and_speeds_up(readout):
    cpg, info = readout
    src = CPGSource(cpg, smoothing=None)
    src.warm_up(1000.0)
    slow = np.array([src.next(0.02) for _ in range(150)])  # 3 s at 250 Hz
    src.set_tonic(400.0)
    src.next(0.02)
    fast = np.array([src.next(0.02) for _ in range(150)])

    def period_windows(x):  # knee front-left autocorrelation peak
        x = x - x.mean()
        ac = np.correlate(x, x, "full")[x.size - 1:]
        return 20 + int(np.argmax(ac[20:70]))

    p_slow, p_fast = period_windows(slow[:, 4]) * 20, period_windows(fast[:, 4]) * 20
    print(f"\nlive CPG gait period: {p_slow} ms at 250 Hz, {p_fast} ms at 400 Hz (reference run "
          f"{info['period_ms']:.1f} ms)")
    assert abs(p_slow - info["period_ms"]) <= 40 and p_fast < p_slow - 100
    target = gaits.commands_at_phase(np.arange(50) / 50.0, "walk")
    assert slow[:, 4].max() >= target[:, 4].max() - 8  # knees reach the gait's lift (7.2 deg steps)
    assert src.rtf > 0 and src.describe().startswith("live CPG, tonic 400.0")


def test_cpg_source_checks(readout):
    with pytest.raises(ValueError, match="8 joints"):
        CPGSource(build_cpg(CPGConfig.npg_only(n_joints=2)))
    with pytest.raises(ValueError, match="multiple of the engine window"):
        CPGSource(readout[0], background=False).next(0.0155)
    src = CPGSource(readout[0], background=False, lookahead_ms=60.0)
    src.next(0.02)
    with pytest.raises(ValueError, match="control tick changed"):
        src.next(0.04)


def test_gait_source_matches_gaits_and_changes_period_continuously():
    g = GaitSource("walk", 1.6)
    a = np.array([g.next(0.02) for _ in range(160)])
    assert np.allclose(a, gaits.commands(np.arange(160) * 0.02, 1.6, "walk"))
    g.set_period(0.8)
    b = np.array([g.next(0.02) for _ in range(10)])
    assert np.abs(b[0] - a[-1]).max() < 15  # no jump at the change
    with pytest.raises(ValueError, match="period"):
        g.set_period(0.0)
    with pytest.raises(ValueError, match="is not a gait"):
        GaitSource("moonwalk")


def test_trajectory_files(tmp_path):
    cmd = gaits.commands(np.arange(50) * 0.02, 1.0, "trot")
    save_trajectory(tmp_path / "t.npz", cmd, 0.02)
    c, dt = load_trajectory(tmp_path / "t.npz")
    assert np.allclose(c, cmd) and dt == 0.02
    src = TrajectorySource(tmp_path / "t.npz", loop=False)
    out = []
    with pytest.raises(StopIteration):
        while True:
            out.append(src.next(0.02))
    assert len(out) == 50 and np.allclose(out, cmd)
    src = TrajectorySource(tmp_path / "t.npz", loop=True, speed=2.0)
    assert np.allclose([src.next(0.02) for _ in range(30)][25], cmd[0])  # looped after 25 ticks
    csv = tmp_path / "t.csv"
    np.savetxt(csv, np.column_stack([np.arange(50) * 0.02, cmd]), delimiter=",",
               header="t_s," + ",".join(f"s{i}" for i in range(8)), comments="")
    c2, dt2 = load_trajectory(csv)
    assert np.allclose(c2, cmd) and dt2 == pytest.approx(0.02)
    np.savez(tmp_path / "bad.npz", angles=cmd)
    with pytest.raises(ValueError, match="no 'commands' array"):
        load_trajectory(tmp_path / "bad.npz")
    np.savez(tmp_path / "bad2.npz", commands=cmd[:, :7])
    with pytest.raises(ValueError, match=r"shape \(T >= 1, 8\)"):
        load_trajectory(tmp_path / "bad2.npz")
    with pytest.raises(ValueError, match="does not exist"):
        load_trajectory(tmp_path / "nope.npz")
