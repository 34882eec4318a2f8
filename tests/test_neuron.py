"""Closed-form checks of the LIF engine (no NEST needed)."""
import math

import numpy as np
import pytest

from cpgjax import Inputs, NetworkBuilder, Simulator, make_params
from cpgjax.sim.neuron import propagators


def one_neuron(x64=True, **kw):
    b = NetworkBuilder(0.1)
    b.add("n", make_params(1, **kw))
    return b.build()


@pytest.mark.parametrize("tau_syn", [2.0, 0.5, 5.0])
def test_single_psc_matches_analytic_alpha_psp(tau_syn):
    """One excitatory PSC of weight w: V(t) - E_L equals the analytic alpha-PSP."""
    tau_m, C, w = 10.0, 250.0, 100.0
    net = one_neuron(tau_syn_ex=tau_syn, V_th=1e6)
    inp = Inputs()
    inp.add_spike_generator([1.0], [0], w, 1.0, 0.1)  # arrives in step 19 (stamp 1.0 -> step 9, +10)
    res = Simulator(net, inp, record_v=[0], x64=True).run(60.0)
    t = res.v_times
    # stamp 1.0 ms = emitted in step 9; + 10 steps: the jump enters dI at the end of step 19 (stamp 2.0 ms)
    # and first moves V in step 20 (stamp 2.1 ms): the continuous PSC starts at t = 2.0 ms.
    s = np.clip(t - 2.0, 0, None)
    a, b = 1 / tau_syn, 1 / tau_m
    # I(s) = w e/tau_s * s * exp(-s/tau_s); V = (1/C) int_0^s I(u) exp(-(s-u)/tau_m) du
    k = w * math.e / tau_syn / C
    d = a - b
    v = k * np.exp(-b * s) * ((1 - np.exp(-d * s) * (1 + d * s)) / d**2)
    np.testing.assert_allclose(res.v[:, 0] + 70.0, v, atol=1e-9, rtol=1e-9)
    assert res.v[:, 0].max() + 70.0 > 0.1


def test_dc_charging_closed_form():
    """Constant bias I_e: V(t) = E_L + I_e tau_m / C (1 - exp(-t/tau_m)), and the first spike time."""
    I_e, tau, C = 400.0, 10.0, 250.0
    net = one_neuron(I_e=I_e, V_th=1e6)
    res = Simulator(net, None, record_v=[0], x64=True).run(100.0)
    v = -70.0 + I_e * tau / C * (1 - np.exp(-res.v_times / tau))
    np.testing.assert_allclose(res.v[:, 0], v, atol=1e-10)
    # with a threshold: the first spike is in the first step where V crosses it
    net = one_neuron(I_e=I_e)
    res = Simulator(net, None, x64=True).run(100.0)
    t_cross = -tau * math.log(1 - 15.0 / (I_e * tau / C))
    assert abs(res.times[0] - t_cross) <= 0.1 + 1e-9
    # the interval: t_ref + the time from reset to threshold
    assert np.allclose(np.diff(res.times), np.round((2.0 + t_cross) / 0.1) * 0.1, atol=0.1 + 1e-9)


def test_limit_form_when_tau_m_equals_tau_syn():
    """tau_m == tau_syn uses NEST's limit propagators, finite and equal to the limit of nearby values."""
    p_eq = propagators(make_params(1, tau_m=2.0, tau_syn_ex=2.0), 0.1)
    p_near = propagators(make_params(1, tau_m=2.0 + 1e-6, tau_syn_ex=2.0), 0.1)
    assert np.isfinite(p_eq.P31_ex).all() and np.isfinite(p_eq.P32_ex).all()
    np.testing.assert_allclose(p_eq.P32_ex, p_near.P32_ex, rtol=1e-5)
    np.testing.assert_allclose(p_eq.P31_ex, p_near.P31_ex, rtol=1e-4)


def test_float32_close_to_float64():
    net = one_neuron(I_e=400.0)
    a = Simulator(net, None, record_v=[0], x64=True).run(200.0)
    b = Simulator(net, None, record_v=[0], x64=False).run(200.0)
    assert b.v.dtype == np.float32 and a.v.dtype == np.float64
    np.testing.assert_allclose(a.times, b.times)
    assert np.abs(a.v - b.v).max() < 1e-3


def test_continuing_runs_equal_one_run():
    from cpgjax import CPGConfig, build_cpg

    cpg = build_cpg(CPGConfig.npg_only())
    inp = cpg.inputs(600.0)
    one = Simulator(cpg.net, inp, x64=True).run(600.0)
    sim = Simulator(cpg.net, inp, x64=True)
    parts = [sim.run(200.0), sim.run(400.0)]
    np.testing.assert_array_equal(np.concatenate([p.senders for p in parts]), one.senders)
    np.testing.assert_array_equal(np.concatenate([p.times for p in parts]), one.times)


def test_overflow_retry_is_exact():
    """A tiny initial K forces the chunk retry path; the result must equal the default run. (The scatter
    kernels: the one-kernel ones test every item of buckets this small and cannot overflow; their retry path is
    in test_one_kernel.py.)"""
    from cpgjax import CPGConfig, build_cpg

    cpg = build_cpg(CPGConfig(pfn_size=60, n_joints=2, neurons_per_joint=5))
    inp = cpg.inputs(400.0)
    ref = Simulator(cpg.net, inp, x64=True).run(400.0)
    sim = Simulator(cpg.net, inp, x64=True, k_override={c: 1 for c in range(12)}, one_kernel=False)
    res = sim.run(400.0)
    assert sim.retries > 0
    np.testing.assert_array_equal(res.senders, ref.senders)
    np.testing.assert_array_equal(res.times, ref.times)


def test_bands_and_windows_do_not_change_results():
    """Band delivery and the window size are performance choices: float64 results are identical."""
    from cpgjax import CPGConfig, build_cpg

    cpg = build_cpg(CPGConfig(pfn_size=300, n_joints=2, neurons_per_joint=5))
    inp = cpg.inputs(600.0)
    ref = Simulator(cpg.net, inp, x64=True, block=1).run(600.0)
    for kw in ({"bands": True}, {"block": 5}, {}):
        sim = Simulator(cpg.net, inp, x64=True, **kw)
        res = sim.run(600.0)
        if kw.get("bands"):
            assert len(sim.band_info) >= 3  # PFN->IN, IN->PFN, IN autapses
        np.testing.assert_array_equal(res.senders, ref.senders)
        np.testing.assert_array_equal(res.times, ref.times)
