"""The learned walking CPG: gait -> population-coded targets, the coding window in the rule, the decoder that
follows the period, and the shipped walking CPG (it loads and walks)."""
import numpy as np
import pytest

import jax

from cpgjax import CPGConfig, PopulationCode
from cpgjax.learn import targets as T
from cpgjax.robot import gaits
from cpgjax.tasks import walking
from cpgjax.learn.train import TrainConfig, Trainer, prepare

CODE = PopulationCode()


@pytest.mark.parametrize("placement,margin", [("random", 5.0), ("random", 1.5), ("even", 0.0), ("even", 5.0)])
def test_gait_targets_decode_to_the_gait_within_half_a_spike(placement, margin):
    """One walk period over a 1679.9 ms cycle (83 windows and a 19.9 ms one): every window decodes to the gait
    at its middle within 180 / 50 degrees (rounding to a spike), the last, shorter one too (its count scaled);
    the targets pass the trainer's checks (in the cycle, past the refractory period); spikes keep the margin."""
    gt = walking.gait_targets("walk", 1679.9, seed=3, margin_ms=margin, placement=placement)
    assert gt.window_ends_ms.size == 84 and gt.window_ends_ms[-1] == pytest.approx(1679.9)
    T.validate(gt.targets, cycle_ms=1679.9)
    dec = walking.decode_cycle(gt.targets.neuron, gt.targets.time_ms, gt.window_ends_ms)
    assert np.abs(dec[:-1] - gt.angles_deg[:-1]).max() <= 180 / 50 + 1e-9
    assert np.abs(dec[-1] - gt.angles_deg[-1]).max() <= 180 / 50 * 20 / 19.9 + 1e-9
    mids = (gt.window_ends_ms - np.diff(np.append(0.0, gt.window_ends_ms)) / 2) / 1679.9
    assert np.allclose(gt.angles_deg, gaits.commands_at_phase(mids, "walk"))
    if margin:
        inner = np.mod(gt.targets.time_ms[gt.targets.time_ms <= 83 * 20], 20.0)
        assert inner.min() >= margin - 1e-9 and inner.max() <= 20 - margin + 0.1 + 1e-9


def test_random_placement_without_a_margin_is_refused_by_name():
    """The paper's placement (anywhere in the window) can put a neuron's spikes of two windows 0.1 ms apart:
    refused with the fix named, not handed to the trainer."""
    with pytest.raises(ValueError, match="margin_ms > 1 ms"):
        walking.gait_targets("walk", 1679.9, seed=3, margin_ms=0.0)


def test_even_placement_holds_the_count_in_any_window():
    """placement='even' (with or without a margin): a constant angle of n spikes per window reads n (+- 1) in a
    20 ms window at any offset, where the random placement with a margin swings further; each neuron fires
    every N spikes of its joint."""
    n = np.full((50, 8), np.radians(60.0))  # 60 degrees: 8 of 25 spikes
    worst = {}
    for place, mg in (("even", 0.0), ("even", 5.0), ("random", 5.0)):
        nn, tt = CODE.encode(n, seed=1, placement=place, margin_ms=mg)
        dec = walking.decode_sliding(nn, tt, 1.0, 960, 20.0, smoothing=None)[40:]  # ticks every 1 ms after 40 ms
        worst[place, mg] = np.abs(dec - 8 * 180 / 25).max()
        inner = np.mod(tt, 20.0)
        assert inner.min() >= mg and inner.max() <= 20 - mg + 1e-9
    assert max(worst["even", 0.0], worst["even", 5.0]) <= 180 / 25 + 1e-9 < worst["random", 5.0]
    nn, tt = CODE.encode(n, seed=1, placement="even")
    j0 = nn < 25
    assert np.all(np.bincount(nn[j0], minlength=25) == 16)  # 400 spikes of joint 0 over 25 neurons


def test_window_follows_the_period():
    curve = {250.0: 1680.0, 500.0: 1190.4, 350.0: 1450.0}
    assert walking.window_for_rate(curve, 250.0) == pytest.approx(20.0)
    assert walking.window_for_rate(curve, 500.0) == pytest.approx(20.0 * 1190.4 / 1680.0)
    w = [walking.window_for_rate(curve, r) for r in (250, 300, 350, 420, 500, 900)]
    assert np.all(np.diff(w) <= 0) and w[-1] == w[-2]  # clamped beyond the curve
    with pytest.raises(ValueError, match="two rates"):
        walking.window_for_rate({250.0: 1680.0, 500.0: None}, 300.0)


SMALL = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=400, pfn_indegree=200, w_drive=(200.0, 1100.0),
                  n_joints=1, neurons_per_joint=12)


def test_window_rule_leaves_spikes_that_stay_in_their_coding_window():
    """TrainConfig.window_ms: a pool whose spikes all lie in the coding windows of their desired ones (but not
    on them) gets no change; without the window the same epoch changes it; a spike outside its desired
    window changes only its own neuron's weights."""
    import jax.numpy as jnp

    from cpgjax.learn import motor as mm

    # tol_ms small: a 1 ms shift is not "learned" (a learned target keeps its weights, which would hide the rule)
    tc = TrainConfig(motor_state="reset", skip_cycles=1, train_cycles=1, epochs=2, x64=True, tol_ms=0.01)
    dummy = T.random_targets(1, 500.0, seed=0, pool_sizes=[12])
    p = prepare(SMALL, tc, dummy)
    rng = np.random.default_rng(0)
    n_pfn = p.pfn_sign.shape[1]
    W = np.zeros((n_pfn, 12))
    for i in range(12):  # three strong synapses per neuron: about three spikes each
        W[rng.choice(np.flatnonzero(p.pfn_sign[0] > 0), 3, replace=False), i] = 2500.0
    h = SMALL.resolution
    sub = mm.sub_steps(h)
    with jax.enable_x64(True):
        prop = mm.motor_propagators(h, jnp.float64)
        _, rec = mm.run_span(prop, jnp.asarray(W), mm.motor_init(12, jnp.float64), p.inputs.chunk_rows[0, 0],
                             p.inputs.chunk_offs[0, 0], p.inputs.n_steps[0, 0], chunk=sub * tc.chunk_subs, sub=sub,
                             max_spikes=8)
    steps = np.asarray(rec.steps)
    nn, kk = np.nonzero(steps >= 0)
    act = np.round(steps[nn, kk] * h, 1)
    assert act.size >= 24
    # desired: each actual spike moved 1 ms within its 20 ms window (stamps in (20 w, 20 (w + 1)])
    win = np.floor((act - 0.05) / 20.0)
    des = np.where(np.floor((act + 1.0 - 0.05) / 20.0) == win, act + 1.0, act - 1.0)

    def one_epoch(times, window):
        t = T.Targets(np.array([12]), np.zeros(times.size, np.int64), nn.astype(np.int64), times)
        q = prepare(SMALL, tc.replace(window_ms=window), t, upstreams=p.upstreams)
        q = q._replace(init_weights=(lambda n: W[:, :n],))
        tr = Trainer(q)
        tr.step()
        return np.asarray(tr.state.buckets[0].W)[0, :, :12]

    assert np.array_equal(one_epoch(des, 20.0), W)
    assert not np.allclose(one_epoch(des, None), W)
    far = des.copy()
    k = int(np.flatnonzero(nn == nn[0])[0])
    far[k] = des[k] + 25.0 if des[k] + 25.0 < 480 else des[k] - 25.0  # into another window
    changed = np.any(one_epoch(far, 20.0) != W, axis=0)
    assert changed[nn[0]] and changed.sum() == 1


def test_walk_cpg_benchmark_tiny_reports_the_decoded_error_per_epoch_and_exports_a_loadable_cpg():
    """benchmarks/walk_cpg.py --tiny (train_walk on a tiny walking CPG): decoded_rmse_deg for every epoch, per
    joint too; the chosen encoding is the one decoding closest; the export loads as a walking CPG."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import walk_cpg

    res = walk_cpg.main(["--tiny"])
    rm = res["per_epoch"]["decoded_rmse_deg"]
    assert len(rm) == 3 and all(0 <= x <= 180 for x in rm)
    assert len(res["per_epoch_joint_rmse_deg_every_50"][0]) == 8
    finals = res["decoded_rmse_deg_final_per_encoding"]
    assert len(finals) == 2 and res["chosen_encoding"] == int(np.argmin(finals))
    w = walking.load_walk_cpg(res["export"])
    assert w.W.shape == (4 * 60, 200) and set(w.period_curve) == {250.0, 500.0}
    assert w.meta["decoded_rmse_deg_final"] == pytest.approx(min(finals))


def test_shipped_walking_cpg_loads_and_walks_from_a_standing_start():
    """The shipped export (assets/walk_cpg, ``walk_cpg.py --shipped``): the constructed readout on the symmetric
    CPG with 500 PFN neurons per phase, decoded by the phase decoder in 72 whole windows a cycle; its weights load
    (digest checked), one synapse per desired spike. 4 s of the whole network at 250 Hz from a standing start (the
    start-up cycles included: 20 s decode within 3.6) decode to the walk within 9 deg RMS (7.7 measured) and move
    the model forward without a fall, at least 0.9x as far as the walk replayed at the CPG's period (1.06x
    measured)."""
    from cpgjax.sim.inputs import RateSchedule
    from cpgjax.robot.sim import gait_rollout, metrics, replay

    w = walking.load_walk_cpg()
    cfg = w.cpg_config
    assert w.W.shape == (cfg.n_phases * 500, 200) and cfg.pfn_size == 500 and cfg.mirror_halves
    assert cfg.phase_durations == walking.WALK_PHASES_MS and cfg.w_tonic_pfn == 100.0
    assert walking.decoding_of(w) == {"decoder": "phase", "window_scale": pytest.approx(1448.0 / 1440.0)}
    assert w.meta["readout"] == "constructed" and w.meta["made_by"] == "python benchmarks/walk_cpg.py --shipped"
    nz = w.W[w.W != 0]
    assert np.all(nz == 1500.0) and 3700 <= nz.size <= 3900  # one 1500 pA synapse per desired spike
    net = walking.network_walk(cfg, w.W, w.period_curve, RateSchedule.constant(250.0), 4.0, warmup_ms=0.0,
                               **walking.decoding_of(w))
    tot, per = walking.decoded_error(net)
    assert tot < 9.0 and per.shape == (8,)
    m = metrics(replay(net.commands, 0.02))
    P = float(np.median(np.diff(net.onsets_ms))) / 1000.0
    ref = metrics(gait_rollout("walk", P, 4.0))
    assert not m["fell"] and m["forward_cm"] > 0.9 * ref["forward_cm"] > 0


def test_the_learned_walking_cpg_is_a_preset():
    """The earlier shipped export, learned by ReSuMe at 250 and 500 Hz on 500 PFN neurons per phase, stays
    reachable by name (``load_walk_cpg("learned")``, ``--weights learned``) with the decoder it was judged with;
    an unknown preset is refused by name."""
    w = walking.load_walk_cpg("learned")
    assert w.W.shape == (w.cpg_config.n_phases * 500, 200) and walking.decoder_of(w) == "sliding"
    assert "readout" not in w.meta and w.meta["finetune_rates_hz"] == [250.0, 500.0]
    assert walking.shipped_dir("learned").endswith("walk_cpg_learned")
    with pytest.raises(ValueError, match="preset 'fast'"):
        walking.shipped_dir("fast")


def test_walk_gap_benchmark_tiny_decodes_the_ideal_code_within_a_spike_when_aligned():
    """benchmarks/walk_gap.py --tiny: the training targets themselves (a perfect ReSuMe), evenly placed and read
    in the cycle's own windows, decode to the gait within a spike's worth (180 / 25 deg: the run's cycle is
    not the training cycle, so windows shift a little); read in the sliding windows the robot uses, the
    paper's random placement decodes worse (windows straddle two coding windows); every walk is reported."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import walk_gap

    out = walk_gap.main(["--tiny"])
    even, rnd = out["ideal_code_nearest_even"], out["ideal_code_nearest_random"]
    assert out["ideal_code_diffuse_even"]["silent_ticks"] == 0
    assert even["aligned_raw_rmse_deg"] < 180 / 25
    assert rnd["sliding_raw_rmse_deg"] > even["aligned_raw_rmse_deg"]
    assert out["cpg"]["raw_rmse_deg"] > 0
    assert even["silent_ticks"] == rnd["silent_ticks"] == 0  # the stand-ins cover the whole walk, to its end
    for k in ("sliding_smoothed", "sliding_raw", "aligned_smoothed", "aligned_raw"):
        assert set(even[k]) == {"forward_cm", "heading_drift_deg", "fell", "contact_share"}
    assert all(0 <= s <= 1 for s in out["cpg"]["smoothed"]["contact_share"].values())
    assert {"foot_front_left", "foot_rear_right"} <= set(out["noise"]["replay"]["contact_share"])
    assert len(out["noise"]["3_deg"]["forward_cm"]) == 2
    for rate in ("250_hz", "500_hz"):
        row = out["start_spread"][rate]
        assert row["starts_s"] == [0.0, 2.0] and len(row["cpg"]["heading_drift_deg"]) == 2
        assert 0 <= row["replay"]["share_drift_below_15deg"] <= 1
    dr = out["decoders_across_rates"]
    assert set(dr) == {"250_hz", "500_hz"} and dr["500_hz"]["period_s"] < dr["250_hz"]["period_s"]
    assert {"sliding_smoothed", "cycle", "cycle_mirrored", "cycle_whole_windows", "cycle_whole_windows_mirrored", "replay"} <= set(dr["500_hz"]) and not dr["250_hz"]["cycle"]["fell"]
    fp = out["frame_parity"]
    assert fp["odd_49_frames"]["frames_per_period"] == pytest.approx(49.0)
    assert set(fp["odd_49_frames"]) >= {"frame_20_ms", "frame_10_ms"} and "frame_10_ms" not in fp["even_50_frames"]
    assert len(fp["cpg_500_hz"]["frame_20_ms"]["heading_drift_deg"]) == 3


def test_a_period_of_an_odd_number_of_frames_turns_the_model_and_half_frames_do_not():
    """At 0.98 s (49 control frames of 20 ms) the walk's two diagonal pairs are read half a frame apart and the
    model turns (-16.9 deg in this 20 s stretch, benchmarks/walk_gap.py's frame_parity); the same commands on
    10 ms frames (98 per period) walk straight (+1.4 deg)."""
    from cpgjax.robot.sim import metrics, replay

    drift = {}
    for dt in (0.02, 0.01):
        n = int(round(20.0 / dt))
        base = gaits.commands(np.arange(2 * n) * dt, 0.98, "walk")
        drift[dt] = metrics(replay(base[n // 3: n // 3 + n], dt))["heading_drift_deg"]
    assert abs(drift[0.02]) > 12.0 and abs(drift[0.01]) < 6.0, drift


def test_live_source_window_follows_the_period_and_equals_the_batch_decoder():
    """CPGSource with the learned walking CPG's period curve, at 500 Hz: each tick's angles are the spikes of the
    last 20 ms x P(500)/P(250) (not 20 ms), exactly what decode_sliding gives for a batch run; set_tonic moves the
    window with the rate."""
    from cpgjax import Simulator, build_cpg
    from cpgjax.sim.inputs import RateSchedule
    from cpgjax.live.sources import CPGSource

    w = walking.load_walk_cpg("learned")
    cpg = build_cpg(w.cpg_config, motor_weights=np.asarray(w.W, np.float64))
    src = CPGSource(cpg, tonic_hz=500.0, smoothing=None, background=False, period_curve=w.period_curve)
    win = walking.window_for_rate(w.period_curve, 500.0)
    assert src.window_ms == pytest.approx(win) and win < 16.0
    n = 75
    live = np.array([src.next(0.02) for _ in range(n)])
    T = n * 20.0
    r = Simulator(cpg.net, cpg.inputs(T, tonic=RateSchedule.constant(500.0)), record_spikes="motor").run(T)
    batch = walking.decode_sliding(r.senders - cpg.indices("motor")[0], r.times, 20.0, n, win, smoothing=None)
    assert np.allclose(live, batch) and live.max() > 30
    src.set_tonic(250.0)
    assert src.window_ms == pytest.approx(20.0)


def test_live_cycle_decoder_equals_the_batch_decoder_of_the_same_run():
    """CPGSource(decoder='cycle') at 500 Hz: its cycle onsets seen live (the first H0 spike after a T0 spike) and
    its windows give, tick by tick over 3 s, exactly the commands decode_aligned gives for a batch run of the same
    network (neutral before the first window; the learned walking CPG's network and weights); smoothing is refused
    with it, and an unknown decoder by name."""
    from cpgjax import Simulator, build_cpg
    from cpgjax.cpg import analysis
    from cpgjax.sim.inputs import RateSchedule
    from cpgjax.live.sources import CPGSource

    w = walking.load_walk_cpg("learned")
    cpg = build_cpg(w.cpg_config, motor_weights=np.asarray(w.W, np.float64))
    src = CPGSource(cpg, tonic_hz=500.0, smoothing=None, background=False, period_curve=w.period_curve,
                    decoder="cycle")
    n = 150
    live = np.array([src.next(0.02) for _ in range(n)])
    T = n * 20.0 + 1500.0  # longer: every onset before the last tick completes its interval in the batch run
    r = Simulator(cpg.net, cpg.inputs(T, tonic=RateSchedule.constant(500.0)),
                  record_spikes=analysis.phase_markers(4) + ["motor"]).run(T)
    nn, tt = r.of("motor")
    on = analysis.cycle_onsets(r, cpg)
    win = walking.window_for_rate(w.period_curve, 500.0)
    batch = walking.decode_aligned(nn - cpg.indices("motor")[0], tt, on, 20.0, n, win)
    assert on.size >= 3 and np.allclose(live, batch, atol=1e-9)
    assert np.all(live[: int(on[0] // 20)] == 45.0) and np.ptp(live[-50:], axis=0).max() > 20
    with pytest.raises(ValueError, match="no smoothing"):
        CPGSource(cpg, decoder="cycle", smoothing=1.0, background=False)
    with pytest.raises(ValueError, match="decoder 'fourier'"):
        CPGSource(cpg, decoder="fourier", background=False)
    with pytest.raises(ValueError, match="pass period_curve"):
        CPGSource(cpg, decoder="phase", background=False)


def test_live_phase_decoder_equals_the_batch_decoder_through_a_rate_change():
    """CPGSource(decoder='phase'): every phase's onset seen live (its first H spike after its T spike), each
    phase's windows at that phase's duration for the rate in force; 2 s at 250 Hz, then 500 Hz set live, give
    tick by tick exactly the commands network_walk's phase decoder gives for the batch run of the same schedule
    (the change where it acts live), on the shipped walking CPG (decoded as it was judged: the phase decoder, in
    72 whole windows a cycle); neutral before the first window."""
    from cpgjax.sim.inputs import RateSchedule
    from cpgjax.live.sources import CPGSource
    from cpgjax import build_cpg

    w = walking.load_walk_cpg()
    cfg = w.cpg_config
    pc = walking.phase_curve(cfg, (250.0, 500.0))
    scale = walking.window_scale(w)
    assert walking.decoder_of(w) == "phase" and scale == pytest.approx(1448.0 / (72 * 20.0))
    cpg = build_cpg(cfg, motor_weights=np.asarray(w.W, np.float64))
    src = CPGSource(cpg, tonic_hz=250.0, smoothing=None, background=False, period_curve=w.period_curve,
                    decoder="phase", window_scale=scale, phase_curve=pc)
    n1, n2 = 100, 100
    live = [src.next(0.02) for _ in range(n1)]
    src.set_tonic(500.0)
    t_act = src._rates[-1][0]
    live = np.array(live + [src.next(0.02) for _ in range(n2)])
    net = walking.network_walk(cfg, w.W, w.period_curve, RateSchedule((0.0, t_act), (250.0, 500.0)),
                               (n1 + n2) * 0.02 + 1.5, warmup_ms=0.0, decoder="phase", pcurve=pc,
                               window_scale=scale)  # longer: every onset before the last tick completes its phase
    batch = net.commands[: n1 + n2]
    on = net.onsets_ms
    assert on.size >= 3 and 2000.0 < t_act <= 2010.0
    assert np.allclose(live, batch, atol=1e-9)
    assert np.all(live[: int(on[0] // 20)] == 45.0) and np.ptp(live[-50:], axis=0).max() > 20
    # the phase windows are not the cycle's: the same spikes through the cycle decoder read other commands
    cyc = walking.decode_aligned(net.neurons, net.times_ms, on, 20.0, n1,
                                 walking.window_for_rate(w.period_curve, 250.0) * scale)
    assert np.abs(cyc - batch[:n1]).max() > 1.0


def test_deploy_cpg_streams_the_shipped_walk_by_default(tmp_path, capsys):
    """``cpgjax deploy cpg`` runs the shipped walking CPG (its own PFN size, its phase decoder; --pfn-size is
    refused with it), ``--readout learned`` the learned preset (its sliding decoder), and a readout constructed
    now for the default live CPG is there under --readout constructed, named as not learned."""
    import json

    from cpgjax.cli.main import main

    rc = main(["deploy", "cpg", "--dry-run", "--seconds", "0.4", "--no-keys", "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err
    assert rc == 0 and "constructed walking CPG from" in err and "500 PFN neurons per phase; phase decoder" in err
    assert "constructing" not in err
    frames = np.genfromtxt(tmp_path / "a" / "frames.csv", delimiter=",", names=True)
    assert frames.size >= 15
    rc = main(["deploy", "cpg", "--readout", "learned", "--dry-run", "--seconds", "0.2", "--no-keys",
               "--out", str(tmp_path / "l")])
    err = capsys.readouterr().err
    assert rc == 0 and "learned walking CPG from" in err and "500 PFN neurons per phase; sliding decoder" in err
    rc = main(["deploy", "cpg", "--dry-run", "--seconds", "0.1", "--no-keys", "--pfn-size", "150",
               "--out", str(tmp_path / "b")])
    assert rc == 2 and "an export's weights belong to their own CPG" in capsys.readouterr().err
    rc = main(["deploy", "cpg", "--readout", "constructed", "--pfn-size", "60", "--dry-run", "--seconds", "0.1",
               "--no-keys", "--out", str(tmp_path / "c")])
    assert rc == 0 and "not learned" in capsys.readouterr().err
    assert json.loads((tmp_path / "c" / "deploy.json").read_text())


def test_preview_cpg_and_the_pictures_script(tmp_path, capsys):
    """``cpgjax preview --cpg`` renders the learned CPG's walk (a switch of tonic rate mid-run too);
    benchmarks/walk_preview.py --tiny writes Fig. 6 and the side-by-side video."""
    import os
    import sys

    from cpgjax.cli.main import main

    rc = main(["preview", "--cpg", "--seconds", "1.5", "--switch-at", "0.7", "--width", "64", "--height", "48",
               "--fps", "5", "--out", str(tmp_path)])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert (tmp_path / "preview.mp4").stat().st_size > 0 and "constructed walking CPG" in out.err
    assert main(["preview", "--tonic2", "400", "--out", str(tmp_path / "x")]) == 2
    assert "--tonic2 need(s) --cpg" in capsys.readouterr().err
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import walk_preview

    res = walk_preview.main(["--tiny"])
    assert all(os.path.getsize(f) > 0 for f in res["files"])
    assert res["rates_hz"] == [250.0, 375.0, 500.0]
    assert set(res["metrics"]) == {f"{k}_{r}hz" for k in ("replay", "cpg") for r in (250, 375, 500)}
    assert res["frame_shape"] == [3 * 90, 2 * 120, 3]  # one row per rate: replay | CPG
    import imageio.v2 as imageio

    first = imageio.get_reader(res["files"][1]).get_data(0)
    band = first[2:11, 5:60].astype(int)  # each panel's label: light text on a dark band
    assert band.max() > 150 and np.median(band) < 60


@pytest.mark.parametrize("scale", [1.0, 914.0 / 1448.0, 1690.4 / 1448.0])
def test_aligned_windows_read_the_encoded_angles_at_any_period(scale):
    """The walk's targets (1448 ms cycle, random placement) played time-normalised at another period (the
    cycle scaled by ``scale``) from cycle onsets at 7.3 ms + k P: the cycle-aligned windows of the scaled length
    read every encoded window's angle exactly (the code's own quantisation, no aliasing), in every cycle, with
    the windows' ends on the scaled grid; the cycle's last 8 ms (too short for a window inside the 5 ms margins)
    is no window, as in the encoding, and a window cut by the run's end is left out."""
    gt = walking.gait_targets("walk", 1448.0, seed=2, quantizer="diffuse")
    P, w = 1448.0 * scale, 20.0 * scale
    on = 7.3 + np.arange(3) * P
    nn = np.tile(gt.targets.neuron, 3)
    tt = np.concatenate([o + np.round(gt.targets.time_ms * scale / 0.1) * 0.1 for o in on])
    end = on[-1] + 0.5 * P
    ends, ang = walking.cycle_windows(nn, tt, on, w, end)
    k = gt.window_ends_ms.size
    assert ends.size == 2 * k + int(0.5 * P // w)
    whole = ang[: 2 * k].reshape(2, k, 8)
    exact = walking.decode_cycle(gt.targets.neuron, gt.targets.time_ms, gt.window_ends_ms)
    assert np.allclose(whole[0], exact, atol=1e-9) and np.allclose(whole[1], exact, atol=1e-9)
    assert np.allclose(ends[:k], on[0] + np.arange(1, k + 1) * w) and ends[k] == pytest.approx(on[1] + w)


@pytest.mark.parametrize("scale", [1.0, 914.0 / 1448.0, 1690.4 / 1448.0])
def test_whole_windows_encode_every_stretch_of_the_cycle_and_decode_exactly(scale):
    """gait_targets(windows_per_cycle=72) on the 1448 ms cycle: 72 equal windows of 1448/72 ms, the last ending
    at the cycle's end (no stretch of the gait left out, where 20 ms windows leave the last 8 ms), the spikes on
    the grid and inside their windows; played time-normalised at another period, the cycle decoder with the
    window scaled by 1448/1440 (what network_walk's window_scale does) reads every window's encoded angle, in
    every cycle. A count far from the cycle's windows is refused by name."""
    gt = walking.gait_targets("walk", 1448.0, seed=2, quantizer="diffuse", windows_per_cycle=72)
    assert np.allclose(np.diff(np.append(0.0, gt.window_ends_ms)), 1448.0 / 72) and gt.window_ends_ms[-1] == 1448.0
    t = gt.targets.time_ms
    assert np.allclose(t, np.round(t / 0.1) * 0.1) and t.max() < 1448.0
    k_of = np.searchsorted(gt.window_ends_ms, t)  # every spike inside its window's margins, scaled (5 ms -> 5.03)
    lo = np.append(0.0, gt.window_ends_ms)[k_of]
    assert np.all(t - lo >= 4.9) and np.all(gt.window_ends_ms[k_of] - t >= 4.9)
    P, w = 1448.0 * scale, 20.0 * 1448.0 / 1440.0 * scale
    on = 7.3 + np.arange(3) * P
    nn = np.tile(gt.targets.neuron, 3)
    tt = np.concatenate([o + np.round(t * scale / 0.1) * 0.1 for o in on])
    ends, ang = walking.cycle_windows(nn, tt, on, w, on[-1])
    assert ends.size == 2 * 72
    k = 1448.0 / 1440.0  # the windows' counts, each read as a 20 ms window's (decode_cycle on the encoded cycle)
    exact = walking.decode_cycle(gt.targets.neuron, t / k, gt.window_ends_ms / k)
    assert np.allclose(ang.reshape(2, 72, 8), exact[None], atol=1e-9)
    assert np.allclose(ends[:72], on[0] + np.arange(1, 73) * w)
    with pytest.raises(ValueError, match="windows_per_cycle = 50"):
        walking.gait_targets("walk", 1448.0, windows_per_cycle=50)


@pytest.mark.parametrize("gait", ["walk", "trot", "creep"])
def test_a_mirrored_code_repeats_each_left_leg_on_its_right_partner_half_a_cycle_on(gait):
    """gait_targets(mirror=True): every gait here repeats hip and knee FL on FR and RR on RL half a cycle later
    (checked on the gait itself), and the mirrored code's counts do the same exactly (decoded per window), where
    the diffused code without mirror differs between the sides somewhere; each side's spikes are its own neurons.
    The same with the 20 ms windows of the 1448 ms cycle (72, the last 8 ms no window); an odd number of windows
    is refused by name."""
    from cpgjax.robot.gaits import MIRROR_PAIRS

    n, cyc = 72, 1448.0
    k = cyc / (n * 20.0)
    dec = {}
    for m in (False, True):
        gt = walking.gait_targets(gait, cyc, seed=3, quantizer="diffuse", windows_per_cycle=n, mirror=m)
        dec[m] = walking.decode_cycle(gt.targets.neuron, gt.targets.time_ms / k, gt.window_ends_ms / k)
    for a, b in MIRROR_PAIRS:
        assert np.allclose(dec[True][:, b], np.roll(dec[True][:, a], n // 2), atol=1e-6)
        assert np.allclose(dec[True][:, a], dec[False][:, a], atol=1e-6)  # the left legs keep their code
    if gait == "walk":
        assert any(not np.allclose(dec[False][:, b], np.roll(dec[False][:, a], n // 2), atol=1e-6)
                   for a, b in MIRROR_PAIRS)
    with pytest.raises(ValueError, match="odd"):
        walking.gait_targets(gait, 1428.0, windows_per_cycle=71, mirror=True)
    with pytest.raises(ValueError, match="71 windows of 20 ms"):
        walking.gait_targets(gait, 1428.0, mirror=True)
    g20 = walking.gait_targets(gait, cyc, seed=3, quantizer="diffuse", mirror=True)  # 72 windows of 20 ms + 8 ms
    d20 = walking.decode_cycle(g20.targets.neuron, g20.targets.time_ms, g20.window_ends_ms)
    assert all(np.allclose(d20[:, b], np.roll(d20[:, a], 36)) for a, b in MIRROR_PAIRS)


def test_an_export_names_its_windows_and_decoding():
    """window_scale / decoding_of read an export's windows_per_cycle: 1448 ms in 72 windows -> windows of 1448/1440
    of the code's; none (the learned preset) -> 1; a bad entry is a CheckpointError naming it."""
    from cpgjax.learn.checkpoint import CheckpointError

    w = walking.load_walk_cpg("learned")
    assert walking.decoding_of(w) == {"decoder": "sliding", "window_scale": 1.0}
    assert walking.decoding_of(walking.load_walk_cpg()) == {"decoder": "phase",
                                                            "window_scale": pytest.approx(1448.0 / 1440.0)}
    w2 = w._replace(meta={**w.meta, "decoder": "cycle", "windows_per_cycle": 72, "cycle_ms": 1448.0})
    assert walking.decoding_of(w2) == {"decoder": "cycle", "window_scale": pytest.approx(1448.0 / 1440.0)}
    with pytest.raises(CheckpointError, match="windows_per_cycle"):
        walking.window_scale(w._replace(meta={**w.meta, "windows_per_cycle": "many"}))


def test_aligned_decoder_is_causal_and_straight_between_windows():
    """decode_aligned: a command at tick t depends only on spikes up to t (spikes added later leave every
    earlier command alone); between two windows' ends (read one window late) it is the straight line through
    their angles; before the first window ends the robot's neutral (45 deg)."""
    rng = np.random.default_rng(0)
    nn = rng.integers(0, 200, 3000)
    tt = np.round(rng.uniform(0, 1500, 3000), 1)
    on = np.array([3.0, 703.0])
    a = walking.decode_aligned(nn, tt, on, 20.0, 75, 18.0)
    late = tt > 900.0
    b = walking.decode_aligned(np.append(nn[~late], nn[late][::-1]), np.append(tt[~late], tt[late][::2].repeat(2)[: late.sum()]),
                               on, 20.0, 75, 18.0)
    assert np.array_equal(a[: 900 // 20], b[: 900 // 20]) and not np.array_equal(a, b)
    ends, ang = walking.cycle_windows(nn, tt, on, 18.0, 1500.0)
    t = 20.0 * 30 - 18.0  # tick 30, read one window late
    i = np.searchsorted(ends, t)
    f = (t - ends[i - 1]) / (ends[i] - ends[i - 1])
    assert np.allclose(a[29], ang[i - 1] + f * (ang[i] - ang[i - 1]))
    assert np.all(a[0] == 45.0) and ends[0] == 21.0
    with pytest.raises(ValueError, match="decoding window"):
        walking.cycle_windows(nn, tt, on, 0.0, 1500.0)


def test_phase_anchors_that_scale_like_the_cycle_give_the_cycle_windows():
    """cycle_windows with every phase's onset as an anchor (the phase decoder), where each phase lasts its
    encoded duration times the cycle's scale: the same windows and angles as from the cycle onsets alone; with
    phase 2 starting 6 ms late in the run, the windows of phases 0-1 stay and phase 2's move with its anchor."""
    gt = walking.gait_targets("walk", 1448.0, seed=4, quantizer="diffuse")
    scale, offs = 0.8, np.array([0.0, 343.1, 724.0, 1067.1])
    on = 11.0 + np.arange(3) * 1448.0 * scale
    nn = np.tile(gt.targets.neuron, 2)
    tt = np.concatenate([o + np.round(gt.targets.time_ms * scale / 0.1) * 0.1 for o in on[:2]])
    anchors = np.sort(np.concatenate([o + offs * scale for o in on]))
    ref = np.tile(offs, 3)
    a = walking.cycle_windows(nn, tt, on, 20.0 * scale, on[-1])
    b = walking.cycle_windows(nn, tt, anchors, 20.0 * scale, on[-1], anchor_ref_ms=ref, ref_cycle_ms=1448.0)
    assert np.allclose(a[0], b[0]) and np.allclose(a[1], b[1])
    late = anchors.copy()
    late[2::4] += 6.0
    c = walking.cycle_windows(nn, tt, late, 20.0 * scale, on[-1], anchor_ref_ms=ref, ref_cycle_ms=1448.0)
    first = b[0] <= on[0] + 724.0 * scale + 1e-6
    assert np.allclose(c[0][: first.sum()], b[0][first]) and np.allclose(c[1][: first.sum()], b[1][first])
    with pytest.raises(ValueError, match="anchor_ref_ms"):
        walking.cycle_windows(nn, tt, anchors, 16.0, on[-1], anchor_ref_ms=ref[:-1])


def test_walk_cpg_benchmark_tiny_constructs_a_loadable_walking_cpg():
    """benchmarks/walk_cpg.py --tiny --readout constructed: no training; every weight is 0 or the one-spike
    weight, on excitatory PFN neurons only, the tonic input reaches the PFN, and the export loads as a walking
    CPG recording how it was made."""
    import os
    import sys

    from cpgjax import build_cpg
    from cpgjax.learn.readout import WEIGHT_PA

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import walk_cpg

    res = walk_cpg.main(["--tiny", "--readout", "constructed"])
    w = walking.load_walk_cpg(res["export"])
    assert w.meta["readout"] == "constructed" and w.cpg_config.w_tonic_pfn == 100.0
    assert walking.decoder_of(w) == "cycle"
    assert set(np.unique(w.W).tolist()) == {0.0, WEIGHT_PA}
    assert not (w.W[build_cpg(w.cpg_config).pfn_inhibitory] != 0).any() and (w.W > 0).any()
    assert res["construction"]["calibration_rates_hz"] == [200.0]
    with pytest.raises(SystemExit, match="--calibrate"):
        walk_cpg.main(["--tiny", "--readout", "constructed", "--calibrate", "fast"])
    # deployed, it is decoded live as it was judged: the cycle decoder, no smoothing; a phase-decoded one by the
    # phase decoder; an unknown decoder is refused by name
    import json

    from cpgjax.learn.checkpoint import CheckpointError
    from cpgjax.live.deploy import make_source

    src = make_source("cpg", weights=res["export"], out=None, warmup_ms=200.0)
    try:
        assert src.decoder == "cycle" and src._smoothing is None
    finally:
        src.close()
    meta = os.path.join(res["export"], "cpg_config.json")
    d = json.load(open(meta))
    json.dump({**d, "decoder": "phase"}, open(meta, "w"))
    src = make_source("cpg", weights=res["export"], out=None, warmup_ms=200.0)
    try:
        assert src.decoder == "phase" and src._smoothing is None and len(src.phase_curve) == 9
    finally:
        src.close()
    json.dump({**d, "decoder": "fourier"}, open(meta, "w"))
    with pytest.raises(ValueError, match="decoder 'fourier'"):
        make_source("cpg", weights=res["export"], out=None)


def test_a_rate_switch_within_a_cycle_changes_the_windows_at_the_switch():
    """rate_anchors + cycle_windows: a cycle played at scale 1 up to 700 ms after its onset and at scale 0.7 from
    there (a tonic switch mid-cycle) reads every window's encoded angle, with the windows 20 ms long before the
    switch and 14 ms after it; without the switch's anchor the windows after it straddle the encoded ones."""
    gt = walking.gait_targets("walk", 1448.0, seed=5, quantizer="diffuse")
    t = gt.targets.time_ms
    on0, sw = 4.0, 700.0
    run_t = np.where(t <= sw, t, sw + (t - sw) * 0.7)
    tt = on0 + np.round(run_t / 0.1) * 0.1
    P = sw + (1448.0 - sw) * 0.7
    on = np.array([on0, on0 + P])
    win = lambda x, k=0: 20.0 if x < on0 + sw else 14.0  # noqa: E731
    a, ref, aw = walking.rate_anchors(on, np.zeros(2), [on0 + sw], win)
    assert np.allclose(a, [on0, on0 + sw, on0 + P]) and np.allclose(ref, [0.0, sw, 0.0]) and np.allclose(aw, [20, 14, 14])
    ends, ang = walking.cycle_windows(gt.targets.neuron, tt, a, aw, on[-1], anchor_ref_ms=ref)
    exact = walking.decode_cycle(gt.targets.neuron, t, gt.window_ends_ms)
    assert ends.size == gt.window_ends_ms.size and np.allclose(ang, exact)
    assert np.allclose(np.diff(ends)[:30], 20.0) and np.allclose(np.diff(ends)[40:-1], 14.0)
    _, plain = walking.cycle_windows(gt.targets.neuron, tt, on, [20.0, 20.0], on[-1])
    assert plain.shape[0] < exact.shape[0] or not np.allclose(plain[: exact.shape[0]], exact)


def test_a_mirrored_readout_on_mirrored_halves_plays_each_left_leg_on_its_partner_half_a_cycle_on():
    """mirrored_spikes: each right leg's spikes are its left partner's, neuron for neuron, half a cycle on (the
    decoded counts too). walk_cpg.py --tiny --readout constructed --mirror --mirror-halves --whole-windows --aim
    window: each right leg's weights are its partner's from the PFN half a cycle on, and in the run at 250 Hz (a cycle of two
    whole halves of tonic periods) every right-leg motor spike is its partner's half a cycle later, to the step."""
    import os
    import sys

    from cpgjax import RateSchedule
    from cpgjax.cpg.builder import mirror_pfn
    from cpgjax.robot.gaits import MIRROR_PAIRS

    N, n, cyc = 25, 72, 1448.0
    gt = walking.gait_targets("walk", cyc, seed=3, quantizer="diffuse", windows_per_cycle=n, mirror=True)
    gm = walking.mirrored_spikes(gt)
    t = gm.targets
    for a, b in MIRROR_PAIRS:
        for j in (0, 7, 24):
            ta, tb = t.time_ms[t.neuron == a * N + j], t.time_ms[t.neuron == b * N + j]
            assert np.allclose(np.sort(np.mod(ta + cyc / 2, cyc)), np.sort(np.mod(tb, cyc)), atol=1e-6)
    d = walking.decode_cycle(t.neuron, t.time_ms, gm.window_ends_ms)
    assert all(np.allclose(d[:, b], np.roll(d[:, a], n // 2)) for a, b in MIRROR_PAIRS)

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import walk_cpg

    res = walk_cpg.main(["--tiny", "--readout", "constructed", "--mirror", "--mirror-halves", "--whole-windows",
                         "--aim", "window"])
    w = walking.load_walk_cpg(res["export"])
    cfg, W = w.cpg_config, w.W
    assert cfg.mirror_halves and res["construction"]["mirrored_readout"] and res["construction"]["aim"] == "window"
    from cpgjax.learn.readout import WINDOW_WEIGHT_PA

    assert set(np.unique(W).tolist()) == {0.0, WINDOW_WEIGHT_PA} and res["construction"]["latency_ms"] == 3.6
    m = res["construction"]["window_margin"]  # each spike aimed at its window only, at its deepest candidate
    assert m["max_ms"] <= 10.0 and 0.0 <= m["share_outside"] < 1.0 and res["construction"]["motor_timing"]
    with pytest.raises(SystemExit, match="--cycles"):
        walk_cpg.main(["--tiny", "--readout", "constructed", "--cycles", "5-2"])
    mp = mirror_pfn(cfg)
    for a, b in MIRROR_PAIRS:
        assert (W[:, a * N:(a + 1) * N] > 0).any()
        assert np.array_equal(W[:, b * N:(b + 1) * N], W[mp, a * N:(a + 1) * N])
    net = walking.network_walk(cfg, W, w.period_curve, RateSchedule.constant(250.0), 12.0, warmup_ms=0.0,
                               **walking.decoding_of(w))
    on, P = net.onsets_ms, net.period_ms
    assert P == pytest.approx(cyc, abs=0.2) and np.allclose(np.diff(on)[4:], cyc)
    lo, hi = on[4], on[-1]  # from the fifth cycle on, after the start-up's longer cycles
    for a, b in MIRROR_PAIRS:
        for j in range(N):
            ta = net.times_ms[net.neurons == a * N + j]
            tb = net.times_ms[net.neurons == b * N + j]
            ta = ta[(ta >= lo) & (ta < hi - P / 2)]
            tb = tb[(tb >= lo + P / 2) & (tb < hi)]
            assert np.allclose(np.sort(ta) + P / 2, np.sort(tb), atol=0.11), (a, b, j)


def test_walk_symmetry_benchmark_tiny_judges_each_network_s_sweep():
    """benchmarks/walk_symmetry.py --tiny: one small mirrored network built, walked at the sweep's rates and
    through the ramp from a standing start, its floors judged and summarised; a bad variant is refused by name."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import walk_symmetry

    out = walk_symmetry.main(["--tiny"])
    v = out["variants"]["mirrored"]
    run = v["runs"]["0"]
    assert [r["rate_hz"] for r in run["cpg_rate_sweep"]] == [200.0, 400.0, 600.0]
    s = v["summary"]
    drifts = [r["heading_drift_deg"] for r in run["cpg_rate_sweep"]] + [run["cpg_ramp"]["heading_drift_deg"]]
    assert s["walks"] == 4 and s["share_within_15deg"] == np.mean(np.abs(drifts) < 15)
    assert s["max_abs_drift_deg"] == pytest.approx(np.max(np.abs(drifts)))
    assert s["networks_straight_everywhere"] == int(run["speed_floors"]["heading_drift_below_15deg"])
    with pytest.raises(SystemExit, match="--variants"):
        walk_symmetry.main(["--tiny", "--variants", "round"])


def test_walk_tolerance_benchmark_tiny_moves_each_desired_spike_by_one_offset():
    """benchmarks/walk_tolerance.py --tiny: the mirrored design's perfect code walked at two rates with each
    desired spike moved by one offset per draw. Sigma 0 is one walk (the code itself: 72 whole windows, 3800
    desired spikes of 200 neurons); a draw's offsets are its own (two draws of 3 ms walk differently, as the
    floors' judgement of each says); growing offsets are none at 250 Hz; the floors are gait.speed_floors' rules
    on those numbers; bad options are refused by name."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    import walk_tolerance

    out = walk_tolerance.main(["--tiny", "--sigmas", "0,3", "--draws", "2"])
    c = out["codes"]["25"]
    assert c["windows_per_cycle"] == 72 and c["desired_spikes"] == 3800 and out["rates_hz"] == [250.0, 500.0]
    s0, s3, g3 = c["sigma_0"], c["fixed"]["sigma_3"], c["grow"]["sigma_3"]
    assert np.shape(s0["forward_cm_20s"]) == (1, 2) and np.shape(s3["forward_cm_20s"]) == (2, 2)
    assert s3["forward_cm_20s"][0] != s3["forward_cm_20s"][1] != s0["forward_cm_20s"][0]
    # growing offsets are none at 250 Hz: the code itself walks there, the fixed offsets' walk differs
    assert [r[0] for r in g3["forward_cm_20s"]] == [s0["forward_cm_20s"][0][0]] * 2 != [r[0] for r in s3["forward_cm_20s"]]
    for row in (s0, s3, g3):
        for f, up, ok in zip(row["forward_cm_20s"], row["rises"], row["ge_0.8_of_replay"]):
            assert up == (f[1] >= 0.95 * f[0])
            assert ok == all(x >= 0.8 * p for x, p in zip(f, c["replay_forward_cm_20s"]))
    for bad in (["--sigmas", "fast"], ["--sigmas", "-1"], ["--draws", "0"], ["--neurons-per-joint", "0"],
                ["--modes", "wobble"]):
        with pytest.raises(SystemExit, match="--"):
            walk_tolerance.main(["--tiny", *bad])
