"""The engine's one-kernel mode: on XLA:CPU the window loop is written without scatters, so XLA
compiles it as one kernel (cpgjax.sim.xla_cpu). It must give the same spikes as the scatter kernels (float64:
identical, bit for bit), and the loop must really be hoisted, or the mode is only slower."""
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from conftest import random_network
from test_merged_channels import mixed_network

import cpgjax.sim.chunk as chunk_mod
from cpgjax.sim import delivery
from cpgjax import Simulator
from cpgjax.sim import interop, xla_cpu


def nest_shaped(seed=4, n=60):
    """The NEST-equivalence tests' random network: delays from 0.1 ms (one-step windows), mixed time
    constants (two channels in float32 too), three spike generators."""
    return interop.build(*random_network(seed, n))


def both(net, inp, **kw):
    out = []
    for one in (True, False):
        s = Simulator(net, inp, key=jax.random.key(3), record_v=np.arange(0, net.n, 7), one_kernel=one, **kw)
        out.append((s, s.run(400.0)))
    return out


@pytest.mark.parametrize("case", ["windows", "short_refractory", "one_step", "compacting"])
def test_one_kernel_equals_scatter_kernels_float64(case):
    if case == "one_step":
        net, inp = nest_shaped()
    elif case == "compacting":  # 1200 neurons, 150 blocks x 10 steps: over _LOOP_ALL_ITEMS, so compacted
        net, inp = mixed_network(n=1200, t_ref=0.5)
        rng = np.random.default_rng(7)  # and a generator reaching 400 neurons, with mixed delays and weights
        inp.add_spike_generator(np.unique(rng.integers(1, 4000, 60)) * 0.1, rng.choice(1200, 400, replace=False),
                                rng.uniform(-200.0, 400.0, 400), rng.integers(1, 40, 400) * 0.1, 0.1)
    else:  # every input path (generators, Poisson of both signs, DC); 10-step windows
        net, inp = mixed_network(**({"t_ref": 0.5} if case == "short_refractory" else {}))
    kw = {"k_override": {c: 2 for c in range(12)}} if case in ("compacting", "windows") else {}
    (s1, a), (s0, b) = both(net, inp, x64=True, **kw)
    assert s1.static.one_kernel and not s0.static.one_kernel
    assert s1.static.block == (1 if case == "one_step" else 10)
    if case in ("short_refractory", "compacting"):  # sources that can spike twice in a window: (step, block) items
        assert not any(s1.static.bucket_once)
    items = [r * (1 if once else s1.static.block) for r, once in zip(s1.static.bucket_rows, s1.static.bucket_once)]
    if case == "compacting":  # capacities of 2 overflow and are raised by re-running chunks, in both modes
        assert max(items) > delivery._LOOP_ALL_ITEMS and s1.retries > 0 and s0.retries > 0
    if case == "windows":  # every item tested, nothing to overflow; the scatter kernels compact and overflow
        assert max(items) <= delivery._LOOP_ALL_ITEMS and s1.retries == 0 and s0.retries > 0
    assert a.senders.size > 150
    assert np.array_equal(a.senders, b.senders) and np.array_equal(a.times, b.times)
    assert np.array_equal(a.v, b.v)


def test_one_kernel_float32_spikes_match():
    net, inp = mixed_network()
    (_, a), (_, b) = both(net, inp)
    assert np.array_equal(a.senders, b.senders) and np.array_equal(a.times, b.times)
    assert np.abs(a.v - b.v).max() < 1e-3


_CHUNK = chunk_mod.chunk


def _compiled_chunk(one_kernel: bool, monkeypatch) -> str:
    """The optimized HLO of the chunk a small simulation runs."""
    calls = []
    monkeypatch.setattr(chunk_mod, "chunk", lambda *a: calls.append(a) or _CHUNK(*a))
    net, inp = mixed_network()
    Simulator(net, inp, key=jax.random.key(0), one_kernel=one_kernel).run(20.0)
    txt = _CHUNK.lower(*calls[0]).compile().as_text()
    return txt[txt.index("ENTRY"):]


def test_window_loop_is_compiled_as_one_kernel(monkeypatch):
    """This process has one-kernel loops (cpgjax was imported before jax ran), the default plan uses them,
    and its window loop is hoisted whole: a scatter put back into the loop fails this test."""
    assert xla_cpu.one_kernel_loops() and f"{xla_cpu.OPTION}=" in os.environ["XLA_FLAGS"]
    net, inp = mixed_network()
    assert Simulator(net, inp, key=jax.random.key(0)).static.one_kernel  # the default on the CPU
    entry = _compiled_chunk(True, monkeypatch)
    assert "xla_cpu_small_call" in entry and " while(" not in entry
    entry = _compiled_chunk(False, monkeypatch)  # the scatter kernels: a loop of thunks
    assert "xla_cpu_small_call" not in entry and " while(" in entry


def test_threaded_compiler_options_keep_a_loop_on_the_thread_pool():
    def f(x):
        return lax.scan(lambda c, _: (c * 0.5 + 1.0, c.sum()), x, None, length=8)

    x = jnp.zeros(16)
    assert "xla_cpu_small_call" in jax.jit(f).lower(x).compile().as_text()
    assert "xla_cpu_small_call" not in jax.jit(f, compiler_options=xla_cpu.THREADED).lower(x).compile().as_text()


def test_xla_flags_setup(monkeypatch):
    flag = f"--xla_backend_extra_options={xla_cpu.OPTION}={xla_cpu.THRESHOLD}"
    monkeypatch.delenv("CPGJAX_KEEP_XLA_FLAGS", raising=False)
    monkeypatch.setattr(xla_cpu, "_backend_started", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert xla_cpu._setup() and os.environ["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {flag}"
    for given, active in ((f"a=1,{xla_cpu.OPTION}=65536", True), (f"{xla_cpu.OPTION}=0", False)):
        monkeypatch.setenv("XLA_FLAGS", f"--xla_backend_extra_options={given}")  # the user's own value wins
        assert xla_cpu._setup() is active and os.environ["XLA_FLAGS"] == f"--xla_backend_extra_options={given}"
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=other=1")  # other options: left alone
    assert not xla_cpu._setup() and os.environ["XLA_FLAGS"] == "--xla_backend_extra_options=other=1"
    monkeypatch.delenv("XLA_FLAGS")
    monkeypatch.setenv("CPGJAX_KEEP_XLA_FLAGS", "1")
    assert not xla_cpu._setup() and "XLA_FLAGS" not in os.environ
    monkeypatch.delenv("CPGJAX_KEEP_XLA_FLAGS")
    monkeypatch.setattr(xla_cpu, "_backend_started", lambda: True)  # too late for this process: says so
    with pytest.warns(RuntimeWarning, match="ran before cpgjax was imported"):
        assert not xla_cpu._setup()
    assert "XLA_FLAGS" not in os.environ
