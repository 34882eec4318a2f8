"""The motor pool as a feed-forward layer: NEST's ``iaf_psc_alpha`` update (:func:`cpgjax.sim.neuron.lif_step`)
driven by the PFN arrivals of one cycle span (:class:`cpgjax.learn.upstream.CycleInputs`).

Single target: ``M`` motor neurons, weights ``W`` ``(n_pfn, M)`` (pA; row r is PFN row r of
``CPG.motor_pre``). Batch with ``jax.vmap`` at the outermost call (:mod:`cpgjax.learn.train` does).

Per chunk of ``chunk`` steps, the input of step j is the sum of the weight rows of the PFN spikes arriving
in step j, split into the excitatory (w > 0) and inhibitory (w <= 0) channel per synapse exactly as the
engine does: a scatter of the chunk's ``Ec`` arriving rows into ``(chunk, M)``. No ``(time x PFN x motor)``
array exists. A neuron spikes at most once in a sub-window of ``sub`` = refractory steps + 1, so each
chunk's spike raster is reduced per sub-window to exact spike steps (the first ``max_spikes`` of a span are
kept; the count is always exact). After ``n_steps`` the state is frozen,
so that cycles of different lengths share one compiled program and the state at the span's end can be
carried into the next cycle exactly.

Time-major inside the scans; spike steps are span steps (a spike in span step j is at ``j h`` ms from the
cycle's time 0, see :mod:`cpgjax.learn.upstream`).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from ..sim.neuron import LIFState, cast_propagators, lif_init, lif_step, make_params, propagators, ref_steps_of, threshold


class MotorRecord(NamedTuple):
    """Motor spikes of one span: ``steps`` int32 ``(M, L)`` span step of each of the first ``L`` spikes
    of each neuron, in order (-1: none); ``count`` int32 ``(M,)`` all spikes of the span."""

    steps: jnp.ndarray
    count: jnp.ndarray


def motor_propagators(resolution: float, dtype):
    """Propagators of the motor pool's neurons (NEST defaults, as ``build_cpg`` makes them): scalars."""
    return cast_propagators(propagators(make_params(1), resolution), dtype)


def sub_steps(resolution: float) -> int:
    """Steps per sub-window: the motor neurons' refractory steps + 1 (at most one spike in it)."""
    return int(ref_steps_of(make_params(1).t_ref, resolution)[0]) + 1


def motor_init(n: int, dtype) -> LIFState:
    """Motor neurons at rest (``V_m = E_L``, no current), as the engine starts them."""
    return lif_init(make_params(n), dtype)


def merged_step(prop, st: LIFState, w, zeros):
    """NEST's update with the two synaptic channels merged, for neurons with ``tau_syn_ex == tau_syn_in`` and no
    current input (the motor pool): ``dI = dI_ex + dI_in``, ``I = I_ex + I_in`` (kept in the ex fields; the in
    fields stay 0). The same equations, summed in another order: for float32 training only (the float64 path
    is the engine's two-channel update, spike for spike). Kept apart from :func:`cpgjax.sim.neuron.lif_step_merged`
    on purpose: that one's current term (zero here) changes how XLA contracts the float32 sums, and with it the
    trained weights' bits (measured: the shipped walking CPG then no longer regenerates bit for bit)."""
    y3_free = prop.P31_ex * st.dI_ex + prop.P32_ex * st.I_ex + prop.expm1_tm * st.y3 + st.y3
    I = prop.P21_ex * st.dI_ex + prop.P11_ex * st.I_ex
    dI = st.dI_ex * prop.P11_ex + prop.psc_ex * w
    y3, r, spiked = threshold(prop, st, y3_free)
    return LIFState(y3, zeros, dI, I, zeros, zeros, r), spiked


def run_span(prop, W, state: LIFState, chunk_rows, chunk_offs, n_steps, *, chunk: int, sub: int,
             max_spikes: int, merged: bool = False, tonic_w=None) -> tuple[LIFState, MotorRecord]:
    """Simulate one cycle span for one target.

    Args:
      prop: motor propagators (:func:`motor_propagators`).
      W: ``(n_pfn, M)`` PFN -> motor weights.
      state: motor state at the span's start (``(M,)`` fields).
      chunk_rows, chunk_offs: ``(n_chunks, Ec)`` arrivals (:class:`~cpgjax.learn.upstream.CycleInputs`, one cycle).
      n_steps: () span length; the state is frozen after it.
      chunk, sub, max_spikes: static sizes (``chunk`` a multiple of ``sub``).
      merged: one synaptic channel (:func:`merged_step`; float32 speed mode, needs the motor pool's equal
        time constants; the state must come from the same mode).
      tonic_w: ``(M,)`` weights of the tonic input onto the motor neurons (``CPGConfig.motor_tonic_gain``), the
        weight row of the arrivals with row index ``n_pfn + 1`` (:func:`cpgjax.learn.upstream.cycle_inputs` with
        ``tonic=True``); None: no such row.
    Returns:
      the state after ``n_steps`` steps, and the spikes.

    Each chunk is one flat ``lax.scan`` (its spikes ``(chunk, M)`` come out as the scan's output); only the
    chunk holding the span's end pays for the per-step freeze (``lax.cond``; with a batched ``n_steps``,
    i.e. one network instance per target, vmap turns it into a select and every chunk pays). Measured on
    2 CPU cores: this layout is 4x faster than a nested scan over sub-windows that records spikes per step.
    """
    if chunk % sub:
        raise ValueError(f"chunk = {chunk} steps must be a multiple of sub = {sub}")
    K, M = W.shape
    dtype = W.dtype
    Wp = jnp.concatenate([W, jnp.zeros((1, M), dtype)] + ([] if tonic_w is None else [tonic_w.astype(dtype)[None]]))
    zeros = jnp.zeros((M,), dtype)
    L = max_spikes
    nsub = chunk // sub

    def upd(st, z):  # z: the step's merged input, or (excitatory, inhibitory)
        return merged_step(prop, st, z, zeros) if merged else lif_step(prop, st, z[0], z[1], zeros)

    def step_frozen(c, z):
        st, t = c
        new, spk = upd(st, z)
        live = t < n_steps
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), new, st)
        return (new, t + 1), spk & live

    def chunk_fn(c, x):
        st, slots, count, t0 = c
        rows, offs = x
        g = Wp[rows]  # (Ec, M)
        if merged:
            xs = jnp.zeros((chunk, M), dtype).at[offs].add(g)
        else:
            xs = (jnp.zeros((chunk, M), dtype).at[offs].add(jnp.where(g > 0, g, 0.0)),
                  jnp.zeros((chunk, M), dtype).at[offs].add(jnp.where(g > 0, 0.0, g)))
        plain = lambda s: lax.scan(upd, s, xs)  # noqa: E731
        frozen = lambda s: (lambda r: (r[0][0], r[1]))(lax.scan(step_frozen, (s, t0), xs))  # noqa: E731
        dead = lambda s: (s, jnp.zeros((chunk, M), bool))  # noqa: E731
        st, spk = lax.cond(t0 + chunk <= n_steps, plain,
                           lambda s: lax.cond(t0 >= n_steps, dead, frozen, s), st)
        s3 = spk.reshape(nsub, sub, M)  # at most one spike per neuron and sub-window
        hit = jnp.any(s3, axis=1)
        first = t0 + jnp.arange(nsub, dtype=jnp.int32)[:, None] * sub + jnp.argmax(s3, axis=1).astype(jnp.int32)
        rank = count[None, :] + jnp.cumsum(hit, axis=0, dtype=jnp.int32) - 1
        for j in range(L):
            mj = hit & (rank == j)
            slots = slots.at[:, j].set(jnp.where(jnp.any(mj, 0), jnp.sum(jnp.where(mj, first, 0), 0, dtype=jnp.int32),
                                                 slots[:, j]))
        return (st, slots, count + jnp.sum(hit, 0, dtype=jnp.int32), t0 + chunk), None

    c0 = (state, jnp.full((M, L), -1, jnp.int32), jnp.zeros((M,), jnp.int32), jnp.int32(0))
    (st, slots, count, _), _ = lax.scan(chunk_fn, c0, (chunk_rows, chunk_offs))
    return st, MotorRecord(slots, count)
