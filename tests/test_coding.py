import numpy as np
import pytest

from cpgjax.cpg.coding import PopulationCode


def test_round_trip_error_bound():
    code = PopulationCode()
    rng = np.random.default_rng(0)
    angles = rng.uniform(0, np.pi, (200, 8))
    neurons, times = code.encode(angles, seed=1)
    back = code.decode(neurons, times, 200)
    assert np.abs(back - angles).max() <= np.pi / (2 * 25) + 1e-12
    # at most one spike per neuron and window; spikes on the grid and inside their window
    w = code.window_of(times)
    assert len(set(zip(w.tolist(), neurons.tolist()))) == len(neurons)
    np.testing.assert_allclose(times / 0.1, np.rint(times / 0.1), atol=1e-9)
    assert (w >= 0).all() and (w < 200).all()


def test_encode_is_seeded_and_exact_angles_round_trip():
    code = PopulationCode(n_joints=2, neurons_per_joint=10)
    a = np.array([[0.0, np.pi], [np.pi / 2, np.pi / 10]])
    n1, t1 = code.encode(a, seed=3)
    n2, t2 = code.encode(a, seed=3)
    n3, _ = code.encode(a, seed=4)
    np.testing.assert_array_equal(n1, n2)
    np.testing.assert_array_equal(t1, t2)
    assert not np.array_equal(n1, n3)
    np.testing.assert_allclose(code.decode(n1, t1, 2), a)


def test_decode_clips_and_smooths():
    code = PopulationCode(n_joints=1, neurons_per_joint=5, window_ms=10.0)
    neurons = np.zeros(12, np.int64)  # 12 spikes of one neuron in window 0: clipped to pi
    times = np.full(12, 5.0)
    assert code.decode(neurons, times, 1)[0, 0] == pytest.approx(np.pi)
    step = code.decode(np.arange(5), np.full(5, 15.0), 6, smoothing=2.0)[:, 0]  # a step in window 1
    assert step[0] == 0 and 0 < step[1] < np.pi and np.all(np.diff(step[1:]) < 0)


@pytest.mark.parametrize("kw, match", [
    ({"window_ms": 0.05}, "shorter than the grid"),
    ({"window_ms": 20.05}, "not a multiple"),
    ({"neurons_per_joint": 0}, "must be >= 1"),
])
def test_bad_code(kw, match):
    with pytest.raises(ValueError, match=match):
        PopulationCode(**kw)


def test_bad_angles():
    code = PopulationCode()
    a = np.zeros((3, 8))
    a[2, 5] = 3.5
    with pytest.raises(ValueError, match=r"angles\[2, 5\] = 3.5 rad is outside \[0, pi\]"):
        code.encode(a)
    with pytest.raises(ValueError, match="shape"):
        code.encode(np.zeros((3, 7)))


def test_diffuse_quantizer_tracks_every_running_average_without_bias():
    """quantizer='diffuse' (error diffusion): each window within one spike of the angle, and the running sum of
    decoded angles within half a spike of the true one at every window, so a slow angle is not held on a
    biased level as 'nearest' holds it (45 deg is 6.25 spikes: 'nearest' reads 43.2 deg for ever)."""
    code = PopulationCode()
    step = np.pi / 25
    t = np.arange(400)
    angles = np.pi / 4 + 0.4 * np.sin(2 * np.pi * t / 69.0)[:, None] * np.linspace(0.2, 1.0, 8)[None]
    for q in ("nearest", "diffuse"):
        n, tt = code.encode(angles, seed=2, quantizer=q)
        back = code.decode(n, tt, 400)
        lag = np.abs(np.cumsum(back - angles, axis=0)).max()
        if q == "nearest":
            assert np.abs(back - angles).max() <= step / 2 + 1e-12
            assert lag > 10 * step  # the staircase's bias adds up
        else:
            assert np.abs(back - angles).max() <= step + 1e-12
            assert lag <= step / 2 + 1e-9
    flat = np.full((100, 8), np.pi / 4)
    c_near, c_diff = code.counts_of(flat), code.counts_of(flat, "diffuse")
    assert (c_near == 6).all() and set(np.unique(c_diff)) == {6, 7} and c_diff.mean() == pytest.approx(6.25)
    ends = code.counts_of(np.array([[0.0] * 8, [np.pi] * 8] * 5), "diffuse")
    assert ends.min() == 0 and ends.max() == 25  # the extremes stay exact, inside [0, N]


def test_leaky_quantizer_carries_three_quarters_of_each_error():
    """quantizer='leaky': the counts a plain loop gives for error diffusion carrying LEAKY_CARRY of each window's
    rounding error; each window within (1 + carry) / 2 spikes of the angle, counts inside [0, N]; a resting angle
    between two levels still averages to it (45 deg, 6.25 spikes: every fourth window at 7)."""
    from cpgjax.cpg.coding import LEAKY_CARRY

    code = PopulationCode()
    rng = np.random.default_rng(0)
    angles = np.clip(np.pi / 4 + np.cumsum(rng.normal(0, 0.05, (300, 8)), axis=0), 0, np.pi)
    x = angles / np.pi * 25
    want, err = np.zeros((300, 8), np.int64), np.zeros(8)
    for w in range(300):
        for j in range(8):
            v = x[w, j] + err[j]
            want[w, j] = min(max(int(np.floor(v + 0.5)) if v % 1 != 0.5 else int(np.rint(v)), 0), 25)
            err[j] = LEAKY_CARRY * (v - want[w, j])
    got = code.counts_of(angles, "leaky")
    assert LEAKY_CARRY == 0.75 and np.array_equal(got, want)
    assert np.abs(got - x).max() <= (1 + LEAKY_CARRY) / 2 + 1e-12 and got.min() >= 0 and got.max() <= 25
    flat = code.counts_of(np.full((40, 8), np.pi / 4), "leaky")[:, 0]
    assert set(flat) == {6, 7} and flat.mean() == pytest.approx(6.25)
    assert np.array_equal(np.flatnonzero(flat == 7), np.arange(2, 40, 4))  # every fourth window


def test_unknown_quantizer_is_refused_by_name():
    with pytest.raises(ValueError, match="quantizer = 'floor': expected one of"):
        PopulationCode().counts_of(np.zeros((2, 8)), "floor")
