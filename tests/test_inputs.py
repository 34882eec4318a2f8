"""Input generators: Poisson drive statistics, keys and independence; regular drive; DC."""
import math

import jax
import numpy as np
import pytest

from cpgjax import Inputs, NetworkBuilder, RateSchedule, Simulator, make_params
from cpgjax.sim.inputs import regular_spike_times
from conftest import require_nest


def _passive(n):
    b = NetworkBuilder(0.1)
    b.add("n", make_params(n, V_th=1e6))
    return b.build()


def _poisson_run(key, rate=1000.0, w=10.0, n=40, t=2000.0):
    net = _passive(n)
    inp = Inputs()
    inp.add_poisson(RateSchedule.constant(rate), np.arange(n), w, 1.0, 0.1)
    return Simulator(net, inp, record_v=np.arange(n), x64=True, key=key).run(t)


def test_poisson_mean_matches_closed_form_and_targets_are_independent():
    rate, w, tau_s, tau_m, C = 1000.0, 10.0, 2.0, 10.0, 250.0
    res = _poisson_run(jax.random.key(1), rate, w)
    v = res.v[5000:] + 70.0  # after 500 ms
    expected = rate / 1000.0 * w * math.e * tau_s * tau_m / C  # mean current nu*w*e*tau_s, times tau_m/C
    assert abs(v.mean() - expected) / expected < 0.03
    c = np.corrcoef(v[:, :10].T)
    # independent draws per target: shared draws would correlate at 1; chance level here is ~0.1 (+-0.08)
    assert np.abs(c[np.triu_indices(10, 1)]).max() < 0.5


def test_poisson_key_reproducible_and_required():
    a = _poisson_run(jax.random.key(3), n=4, t=300.0)
    b = _poisson_run(jax.random.key(3), n=4, t=300.0)
    c = _poisson_run(jax.random.key(4), n=4, t=300.0)
    np.testing.assert_array_equal(a.v, b.v)
    assert not np.array_equal(a.v, c.v)
    inp = Inputs()
    inp.add_poisson(RateSchedule.constant(10.0), [0], 1.0, 1.0, 0.1)
    with pytest.raises(ValueError, match="explicit PRNG key"):
        Simulator(_passive(1), inp)


def test_poisson_mean_matches_nest():
    nest = require_nest()
    from cpgjax.sim.interop import run_in_nest

    n, rate, w = 40, 1000.0, 10.0
    net = _passive(n)
    inp = Inputs()
    inp.add_poisson(RateSchedule.constant(rate), np.arange(n), w, 1.0, 0.1)
    ref = run_in_nest(net, inp, 2000.0, record_v=np.arange(n))
    got = Simulator(net, inp, record_v=np.arange(n), x64=True, key=jax.random.key(0)).run(2000.0)
    a, b = got.v[5000:].mean(), np.nanmean(ref["V_m"][5000:])
    assert abs(a - b) < 0.03 * abs(b + 70.0)
    assert nest.__version__


def test_regular_drive_follows_schedule():
    t = regular_spike_times(RateSchedule((0.0, 100.0), (250.0, 500.0)), 200.0, 0.1)
    isi = np.diff(t)
    assert np.allclose(isi[t[1:] <= 100.0], 4.0) and np.allclose(isi[t[:-1] >= 100.0], 2.0)
    with pytest.raises(ValueError, match="exceeds one spike per step"):
        regular_spike_times(RateSchedule.constant(20000.0), 10.0, 0.1)
    with pytest.raises(ValueError, match="must start at 0"):
        RateSchedule((5.0,), (100.0,))


def test_dc_input_charges_like_i_e():
    """A DC input of amplitude I from t=0 equals I_e = I, one step later (it arrives with 1 step delay)."""
    net = _passive(1)
    inp = Inputs()
    inp.add_dc(300.0, [0])
    a = Simulator(net, inp, record_v=[0], x64=True).run(50.0)
    b = NetworkBuilder(0.1)
    b.add("n", make_params(1, V_th=1e6, I_e=300.0))
    ref = Simulator(b.build(), None, record_v=[0], x64=True).run(50.0)
    np.testing.assert_allclose(a.v[2:, 0], ref.v[:-2, 0], atol=1e-9)


def test_cpg_runs_on_poisson_tonic_drive():
    from cpgjax import CPGConfig, build_cpg
    from cpgjax.cpg import analysis as A

    cpg = build_cpg(CPGConfig.npg_only(tonic_kind="poisson"))
    res = Simulator(cpg.net, cpg.inputs(6000.0), key=jax.random.key(0)).run(6000.0)
    iv = A.phase_intervals(res, cpg)
    p = A.periods(res, cpg)
    assert len(p) >= 4 and A.in_order(iv)
    assert 850 < np.median(p) < 1150
