import numpy as np
import pytest

from cpgjax.coding import PopulationCode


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
