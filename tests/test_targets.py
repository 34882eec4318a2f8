"""Targets: random targets in the paper's sense, the file format, and clear errors for bad input."""
import json

import numpy as np
import pytest

from cpgjax.learn import targets as T


def test_random_targets_follow_the_spec():
    t = T.random_targets(40, 997.0, seed=3, pool_sizes=(5, 250), spikes_per_neuron=(1, 3), min_gap_ms=5.0)
    assert t.n_targets == 40 and t.n_motor.min() >= 5 and t.n_motor.max() <= 250
    assert np.all((t.time_ms > 0) & (t.time_ms <= 997.0))
    assert np.allclose(t.time_ms * 10, np.round(t.time_ms * 10))  # on the grid
    per = np.zeros((40, 250), int)
    np.add.at(per, (t.target, t.neuron), 1)
    valid = np.arange(250)[None] < t.n_motor[:, None]
    assert per[valid].min() == 1 and per[valid].max() == 3 and per[~valid].max() == 0
    for b in range(3):
        for d in t.of(b):
            assert np.all(np.diff(d) >= 5.0 - 1e-9)
    # uniform over the cycle: each tenth holds ~10% of the spikes
    hist, _ = np.histogram(t.time_ms, bins=10, range=(0, 997.0))
    assert hist.min() / hist.sum() > 0.08 and hist.max() / hist.sum() < 0.12
    t2 = T.random_targets(40, 997.0, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip(t, t2))  # seeded
    assert not np.array_equal(T.random_targets(40, 997.0, seed=4).time_ms[:50], t.time_ms[:50])


@pytest.mark.parametrize("ext", [".npz", ".json", ".csv"])
def test_file_round_trip(tmp_path, ext):
    t = T.random_targets(5, 600.0, seed=1, pool_sizes=(3, 9))
    p = str(tmp_path / f"t{ext}")
    T.save(p, t)
    u = T.load(p, cycle_ms=600.0)
    for a, b in zip(T.validate(t), u):
        np.testing.assert_allclose(a, b)


def write_npz(path, **kw):
    base = dict(n_motor=np.array([3, 2]), target=np.array([0, 0, 1]), neuron=np.array([0, 2, 1]),
                time_ms=np.array([10.0, 20.0, 30.0]))
    base.update(kw)
    np.savez(path, **base)
    return path


@pytest.mark.parametrize("kw, msg", [
    (dict(time_ms=np.array([10.0, 2000.0, 30.0])), r"time_ms\[1\] = 2000.0 .*outside \(0, 997\] ms"),
    (dict(time_ms=np.array([10.0, np.nan, 30.0])), r"time_ms\[1\] = nan is not a finite time"),
    (dict(neuron=np.array([0, 3, 1])), r"entry 1: neuron 3 is outside target 0's pool \[0, 3\)"),
    (dict(time_ms=np.array([10.0, 20.0, 30.0]), target=np.array([0, 0, 0]), neuron=np.array([0, 0, 1]),
          **{}), None),
    (dict(time_ms=np.array([10.0, 11.5, 30.0]), target=np.array([0, 0, 1]), neuron=np.array([1, 1, 0])),
     r"entries 0 and 1 \(target 0, neuron 1\) at 10 and 11.5 ms are closer than the refractory period"),
    (dict(n_motor=np.array([3, 0])), r"n_motor\[1\] = 0: target 1 has an empty pool"),
    (dict(target=np.array([0, 0, 5])), r"target\[2\] = 5 is outside \[0, 2\)"),
    (dict(time_ms=np.array([10.0, 20.0])), "equal lengths"),
    (dict(time_ms=np.array([10.0, -1.0, 30.0])), r"time_ms\[1\] = -1.0"),
])
def test_bad_target_files(tmp_path, kw, msg):
    p = write_npz(str(tmp_path / "t.npz"), **kw)
    if msg is None:
        assert T.load(p, cycle_ms=997.0).n_targets == 2
        return
    with pytest.raises(ValueError, match=msg) as e:
        T.load(p, cycle_ms=997.0)
    assert p in str(e.value)


def test_bad_files_name_the_file(tmp_path):
    empty = tmp_path / "e.npz"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="the file is empty"):
        T.load(str(empty))
    txt = tmp_path / "x.npz"
    txt.write_text("not a zip")
    with pytest.raises(ValueError, match=r"x.npz: not a valid .npz target file"):
        T.load(str(txt))
    miss = tmp_path / "m.npz"
    np.savez(miss, n_motor=np.array([2]))
    with pytest.raises(ValueError, match=r"missing array\(s\) \['target', 'neuron', 'time_ms'\]"):
        T.load(str(miss))
    js = tmp_path / "b.json"
    js.write_text(json.dumps({"n_motor": [2], "target": [0], "neuron": [0]}))
    with pytest.raises(ValueError, match=r"missing key\(s\) \['time_ms'\]"):
        T.load(str(js))
    cs = tmp_path / "c.csv"
    cs.write_text("target,neuron,time_ms\n0,0,abc\n")
    with pytest.raises(ValueError, match="row 2"):
        T.load(str(cs))
    with pytest.raises(ValueError, match="unknown target file type '.npy'"):
        (tmp_path / "z.npy").write_bytes(b"x"); T.load(str(tmp_path / "z.npy"))
    with pytest.raises(ValueError, match="no such target file"):
        T.load(str(tmp_path / "none.npz"))


def test_csv_without_header_line_infers_pools(tmp_path):
    cs = tmp_path / "c.csv"
    cs.write_text("target,neuron,time_ms\n0,4,10.0\n1,0,20.0\n")
    t = T.load(str(cs))
    assert t.n_motor.tolist() == [5, 1]


def test_padded_layout():
    t = T.validate(T.Targets(np.array([2, 3]), np.array([0, 1, 1, 0]), np.array([1, 2, 2, 1]),
                             np.array([30.0, 5.0, 50.0, 10.0])))
    times, ok, counts = T.padded(t, 3)
    assert times.shape == (2, 3, 2)
    assert times[0, 1].tolist() == [10.0, 30.0] and ok[0, 1].all()
    assert times[1, 2].tolist() == [5.0, 50.0]
    assert counts.tolist() == [[0, 2, 0], [0, 0, 2]]


def test_a_range_tuple_is_a_range_for_two_targets_too():
    """(low, high) is a range whatever the number of targets: two random targets with the default (5, 250) are
    not pools of exactly 5 and 250 (as they once were); a list is one size per target."""
    for seed in range(5):
        t = T.random_targets(2, 600.0, seed=seed, pool_sizes=(5, 250))
        assert ((t.n_motor >= 5) & (t.n_motor <= 250)).all()
        assert sorted(t.n_motor.tolist()) != [5, 250]
    assert T.random_targets(2, 600.0, seed=0, pool_sizes=[5, 250]).n_motor.tolist() == [5, 250]
    assert T.random_targets(3, 600.0, seed=0, pool_sizes=7).n_motor.tolist() == [7, 7, 7]
    with pytest.raises(ValueError, match="range"):
        T.random_targets(2, 600.0, seed=0, pool_sizes=(250, 5))
    with pytest.raises(ValueError, match="one size per target"):
        T.random_targets(3, 600.0, seed=0, pool_sizes=[5, 250])
