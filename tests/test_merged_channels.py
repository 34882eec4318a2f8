"""The engine's merged synaptic channel (float32 speed mode): where every neuron has
tau_syn_ex == tau_syn_in the two channels are one, with the same spikes and membrane traces as the two-channel
update (float32 rounding apart), and it is refused where it does not apply."""
import jax
import numpy as np
import pytest

from cpgjax import Inputs, Network, Simulator, make_params
from cpgjax.sim.inputs import RateSchedule


def mixed_network(n=60, seed=1, **param_kw):
    """A weakly recurrent network with both signs of synapse, spike-generator, Poisson (both signs) and DC
    input: every input path of the engine."""
    rng = np.random.default_rng(seed)
    k = 6
    pre = np.repeat(np.arange(n), k).astype(np.int32)
    post = rng.integers(0, n, n * k).astype(np.int32)
    w = np.where(rng.random(n * k) < 0.7, 30.0, -90.0)
    d = rng.integers(10, 31, n * k).astype(np.int32)
    net = Network(make_params(n, **param_kw), pre, post, w, d, 0.1, {"all": (0, n)})
    inp = Inputs()
    for g in range(8):
        inp.add_spike_generator(np.unique(rng.integers(1, 5000, 40)) * 0.1, rng.choice(n, 10, replace=False),
                                260.0, 1.0, 0.1)
    inp.add_poisson(RateSchedule.constant(800.0), np.arange(0, n, 2), 60.0, 1.0, 0.1)
    inp.add_poisson(RateSchedule.constant(400.0), np.arange(1, n, 3), -40.0, 1.0, 0.1)
    inp.add_dc(250.0, np.arange(0, n, 5), start=50.0, stop=400.0)
    return net, inp


def run(net, inp, **kw):
    s = Simulator(net, inp, key=jax.random.key(3), record_v=np.arange(0, net.n, 7), **kw)
    return s, s.run(500.0)


def test_merged_equals_two_channels(monkeypatch):
    net, inp = mixed_network()
    s2, two = run(net, inp, merge_channels=False)
    sm, mer = run(net, inp)  # the default: merged in float32 where every tau_syn_ex == tau_syn_in
    assert sm.static.merged and not s2.static.merged and sm.static.cols == net.n + 1 == (s2.static.cols + 1) // 2
    assert two.senders.size > 200  # every input path is driving spikes (the same Poisson draws in both)
    assert np.array_equal(mer.senders, two.senders) and np.array_equal(mer.times, two.times)
    assert np.abs(mer.v - two.v).max() < 2e-3
    # negative control: a wrong merge on the same network (the merged update dropping the inhibitory half of
    # the arriving weights) is caught by the same comparison
    import jax.numpy as jnp

    from cpgjax.sim import chunk
    from cpgjax.sim.neuron import lif_step_merged

    def wrong_merge(prop, state, w, i0):
        return lif_step_merged(prop, state, jnp.maximum(w, 0.0), i0)

    monkeypatch.setattr(chunk, "lif_step_merged", wrong_merge)
    jax.clear_caches()  # retrace with the wrong merge
    sw, worse = run(net, inp)
    assert sw.static.merged
    assert not np.array_equal(worse.senders, two.senders)
    assert worse.senders.size > two.senders.size  # without inhibition more neurons fire
    monkeypatch.undo()
    jax.clear_caches()


def test_merge_refused_where_it_does_not_apply():
    net, inp = mixed_network()
    s, _ = run(net, inp, x64=True)
    assert not s.static.merged  # float64 is NEST's two-channel arithmetic
    with pytest.raises(ValueError, match="merge_channels=True: float64 is NEST's arithmetic"):
        Simulator(net, inp, key=jax.random.key(0), x64=True, merge_channels=True)
    tau = np.full(net.n, 2.0)
    tau[5] = 3.0
    other, _ = mixed_network(tau_syn_in=tau)
    s, res = run(other, inp)
    assert not s.static.merged  # one neuron with another inhibitory time constant: two channels
    _, forced = run(other, inp, merge_channels=False)
    assert np.array_equal(res.senders, forced.senders) and np.array_equal(res.v, forced.v)
    with pytest.raises(ValueError, match="tau_syn_ex != tau_syn_in"):
        Simulator(other, inp, key=jax.random.key(0), merge_channels=True)
    with pytest.raises(TypeError, match="merge_channels = 'yes'"):
        Simulator(net, inp, key=jax.random.key(0), merge_channels="yes")
