"""Malformed input gives a clear ValueError naming the field and the first bad entry."""
import numpy as np
import pytest

from cpgjax.sim import interop

N = {"C_m": np.full(3, 250.0), "tau_m": np.full(3, 10.0)}
C = {"pre": np.array([0, 1]), "post": np.array([1, 2]), "weight": np.array([100.0, -50.0]),
     "delay": np.array([1.0, 0.5])}


def run(neurons=N, conns=C, gens=None, **kw):
    return interop.simulate(neurons, conns, gens, 10.0, **kw)


def test_valid_input_runs():
    out = run()
    assert set(out) >= {"senders", "times"}


@pytest.mark.parametrize("neurons, match", [
    ({"C_m": np.array([250.0, 0.0, 250.0])}, r"C_m'\]\[1\] = 0.0 must be > 0"),
    ({"tau_m": np.array([10.0, 10.0, np.nan])}, r"tau_m'\]\[2\] = nan is not a finite number"),
    ({"tau_syn_ex": np.array([-1.0, 2.0, 2.0])}, r"tau_syn_ex'\]\[0\] = -1.0 must be > 0"),
    ({"C_m": np.full(3, 250.0), "tau_m": np.full(2, 10.0)}, r"unequal length"),
    ({"V_thresh": np.zeros(3)}, r"unknown field"),
    ({"V_reset": np.array([-70.0, -50.0, -70.0])}, r"V_reset'\]\[1\] = -50.0 must be below V_th"),
])
def test_bad_neurons(neurons, match):
    with pytest.raises(ValueError, match=match):
        run(neurons=neurons)


@pytest.mark.parametrize("field, value, match", [
    ("post", np.array([1, 3]), r"post'\]\[1\] = 3 is out of range \[0, 3\)"),
    ("pre", np.array([-1, 0]), r"pre'\]\[0\] = -1 is out of range"),
    ("delay", np.array([1.0, 0.05]), r"delay'\]\[1\] = 0.05 ms is not a multiple"),
    ("delay", np.array([0.0, 1.0]), r"delay'\]\[0\] = 0.0 ms is below one step"),
    ("weight", np.array([np.nan, 1.0]), r"weight'\]\[0\] = nan is not finite"),
    ("weight", np.array([1.0, 2.0, 3.0]), r"unequal length"),
])
def test_bad_connections(field, value, match):
    with pytest.raises(ValueError, match=match):
        run(conns=dict(C, **{field: value}))


def test_offgrid_spike_time_is_an_error_unless_rounding():
    g = {"spike_times": [np.array([1.0, 2.05])], "source": np.array([0]), "target": np.array([0]),
         "weight": np.array([500.0]), "delay": np.array([1.0])}
    with pytest.raises(ValueError, match=r"spike_times'\]\[0\]\[1\] = 2.05 ms is not on the 0.1 ms grid"):
        run(gens=g)
    run(gens=g, round_offgrid=True)


def test_generator_source_out_of_range():
    g = {"spike_times": [np.array([1.0])], "source": np.array([1]), "target": np.array([0]),
         "weight": np.array([500.0]), "delay": np.array([1.0])}
    with pytest.raises(ValueError, match=r"source'\]\[0\] = 1 is out of range \[0, 1\)"):
        run(gens=g)


@pytest.mark.parametrize("t_sim", [float("nan"), float("inf"), "100", None])
def test_bad_t_sim_is_named(t_sim):
    with pytest.raises(ValueError, match=r"t_sim = .*expected a finite number of ms"):
        interop.simulate(N, C, None, t_sim)


def test_a_run_that_would_not_fit_in_memory_is_refused_up_front(monkeypatch):
    """A delay of 1e7 ms (the ring buffer holds every pending step: 5.6 GB here) is refused with the figure it
    would need, before anything is allocated, under a 1 GiB budget; so is a V_m recording that would not fit
    (22 GiB for 1e8 ms)."""
    far = dict(C, delay=np.array([1.0, 1e7]))
    monkeypatch.setenv("CPGJAX_MEMORY_BUDGET_GB", "1")
    with pytest.raises(ValueError, match=r"ring buffer would need [0-9.]+ GiB .*longest delay 1e\+07 ms"):
        interop.simulate(N, far, None, 10.0)
    with pytest.raises(ValueError, match=r"recording V_m of 3 neurons for 1e\+08 ms would need [0-9.]+ GiB"):
        interop.simulate(N, C, None, 1e8, record_v=[0, 1, 2])
    with pytest.raises(ValueError, match=r"t_sim = 1e\+09 ms is 10,000,000,000 steps; the engine counts steps in int32"):
        interop.simulate(N, C, None, 1e9)
    from cpgjax import CPGConfig, Simulator, build_cpg
    from cpgjax.sim.engine import memory_budget

    cpg = build_cpg(CPGConfig.npg_only())
    res = Simulator(cpg.net, cpg.inputs(100.0)).run(100.0)
    assert res.raster("npg").shape == (1000, cpg.net.n)
    with pytest.raises(ValueError, match=r"a raster of 100,000,000 steps x [0-9,]+ neurons would need"):
        res.raster("npg", n_steps=10**8)

    assert memory_budget(2.0) == 2 * 2**30
    with pytest.raises(ValueError, match="memory_budget_gb"):
        memory_budget(-1.0)


def test_inputs_shorter_than_the_run_warn():
    from cpgjax import CPGConfig, Simulator, build_cpg

    cpg = build_cpg(CPGConfig.npg_only())
    sim = Simulator(cpg.net, cpg.inputs(100.0))
    with pytest.warns(UserWarning, match="inputs were built for 100 ms and this run goes to 200 ms"):
        sim.run(200.0)


@pytest.mark.parametrize("kw, msg", [
    (dict(chunk_steps=0), "chunk_steps = 0: expected an integer >= 1"), (dict(chunk_steps="a"), "chunk_steps = 'a'"),
    (dict(block=0), "block = 0: expected an integer >= 1"), (dict(x64="yes"), "x64 = 'yes': expected True or False"),
    (dict(record_spikes="nope"), "record_spikes / record_v: unknown population 'nope'"),
])
def test_simulator_arguments_are_named(kw, msg):
    from cpgjax import CPGConfig, Simulator, build_cpg

    cpg = build_cpg(CPGConfig.npg_only())
    with pytest.raises((ValueError, TypeError), match=msg):
        Simulator(cpg.net, cpg.inputs(100.0), **kw)
