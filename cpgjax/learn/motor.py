"""The motor pool as a feed-forward layer: NEST's ``iaf_psc_alpha`` update (:func:`cpgjax.sim.neuron.lif_step`)
driven by the PFN arrivals of one cycle span (:class:`cpgjax.learn.upstream.CycleInputs`).

Single target: ``M`` motor neurons, weights ``W`` ``(n_pfn, M)`` (pA; row r is PFN row r of
``CPG.motor_pre``). Batch with ``jax.vmap`` at the outermost call (:mod:`cpgjax.learn.train` does).

The input of a step is the sum of the weight rows of the PFN spikes arriving in it, split into the
excitatory (w > 0) and inhibitory (w <= 0) channel per synapse exactly as the engine does, taken row by row
from the span's time-ordered arrival list: no ``(time x PFN x motor)`` array and no per-step input array
exists. A neuron spikes at most once in a window of its refractory steps, and the refractory counter at the
window's end tells in which step (:func:`run_span`); the first ``max_spikes`` spike steps of a span are kept,
the count is always exact. After ``n_steps`` the state is frozen, so that cycles of different lengths share
one compiled program and the state at the span's end can be carried into the next cycle exactly.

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


#: the arrival step given to padding entries (after every span)
_NEVER = 2**30


def span_events(chunk_rows, chunk_offs, chunk: int, pad_row: int):
    """A span's arrivals as one list in time order: ``(steps, rows)``, each ``(n_chunks * Ec,)`` int32, the
    padding entries (row ``pad_row``) last with the step ``2**30``. Arrivals of one step keep their chunk order
    (the order their weight rows are summed in)."""
    chunk_rows, chunk_offs = jnp.asarray(chunk_rows, jnp.int32), jnp.asarray(chunk_offs, jnp.int32)
    nch = chunk_rows.shape[0]
    steps = (jnp.arange(nch, dtype=jnp.int32)[:, None] * chunk + chunk_offs).reshape(-1)
    rows = chunk_rows.reshape(-1)
    steps = jnp.where(rows == pad_row, _NEVER, steps)
    order = jnp.argsort(steps, stable=True)
    return steps[order], rows[order]


def run_span(prop, W, state: LIFState, chunk_rows, chunk_offs, n_steps, *, chunk: int, sub: int,
             max_spikes: int, merged: bool = False, tonic_w=None) -> tuple[LIFState, MotorRecord]:
    """Simulate one cycle span for one target.

    Args:
      prop: motor propagators (:func:`motor_propagators`).
      W: ``(n_pfn, M)`` PFN -> motor weights.
      state: motor state at the span's start (``(M,)`` fields).
      chunk_rows, chunk_offs: ``(n_chunks, Ec)`` arrivals (:class:`~cpgjax.learn.upstream.CycleInputs`, one cycle).
      n_steps: () span length; the state is frozen after it.
      chunk, sub, max_spikes: static sizes: ``chunk`` steps per input chunk, ``sub`` = refractory steps + 1
        (:func:`sub_steps`), the first ``max_spikes`` spike steps of each neuron are kept.
      merged: one synaptic channel (:func:`merged_step`; float32 speed mode, needs the motor pool's equal
        time constants; the state must come from the same mode).
      tonic_w: ``(M,)`` weights of the tonic input onto the motor neurons (``CPGConfig.motor_tonic_gain``), the
        weight row of the arrivals with row index ``n_pfn + 1`` (:func:`cpgjax.learn.upstream.cycle_inputs` with
        ``tonic=True``); None: no such row.
    Returns:
      the state after ``n_steps`` steps, and the spikes.

    The steps run in windows of ``R = sub - 1`` steps (the refractory steps). A neuron spikes at most once in a
    window, and its spike step is read from the refractory counter at the window's end: a spike in the window's
    step ``k`` leaves ``r = k + 1`` there, and ``r = 0`` means no spike (a spike in an earlier window has counted
    down by then). So no step records anything: each step is the neuron update and the weight rows of the
    step's arrivals, taken in time order from one list (:func:`span_events`) and summed as NEST sums them,
    and the loop compiles as one kernel on XLA:CPU (:mod:`cpgjax.sim.xla_cpu`; it holds no scatter). Only the
    window holding the span's end steps with the freeze (and records spikes step by step); with a batched
    ``n_steps`` (one network instance per target) vmap turns that choice into a select.
    """
    if chunk % sub:
        raise ValueError(f"chunk = {chunk} steps must be a multiple of sub = {sub}")
    R = sub - 1
    if R < 1:
        raise ValueError(f"sub = {sub}: the motor neurons need at least one refractory step (t_ref >= resolution)")
    K, M = W.shape
    dtype = W.dtype
    L = max_spikes
    zeros = jnp.zeros((M,), dtype)
    ev_step, ev_row = span_events(chunk_rows, chunk_offs, chunk, K)
    A = ev_step.shape[0]
    n_win = -(-(chunk_rows.shape[0] * chunk) // R)
    none = jnp.full((M,), -1, jnp.int32)

    # the loop carries only the fields that change: merged, y0 and the inhibitory channel stay 0 (and are not
    # carried); the engine's two-channel update carries all
    if merged:
        pack = lambda st: (st.y3, st.dI_ex, st.I_ex, st.r)  # noqa: E731
        unpack = lambda x: LIFState(x[0], zeros, x[1], x[2], zeros, zeros, x[3])  # noqa: E731
    else:
        pack = unpack = lambda st: st  # noqa: E731

    def upd(x, z):  # z: the step's merged input, or (excitatory, inhibitory)
        st = unpack(x)
        new, spk = merged_step(prop, st, z, zeros) if merged else lif_step(prop, st, z[0], z[1], zeros)
        return pack(new), spk

    def arrivals(t, ptr):
        """The summed weight rows of the arrivals in step ``t`` (list position ``ptr`` on)."""
        def more(c):
            return (c[0] < A) & (ev_step[jnp.minimum(c[0], A - 1)] == t)

        def add(c):
            p, acc = c
            r = ev_row[p]
            g = lax.dynamic_index_in_dim(W, jnp.minimum(r, K - 1), 0, keepdims=False)
            if tonic_w is not None:
                g = jnp.where(r == K + 1, tonic_w.astype(dtype), g)
            if merged:
                return p + 1, acc + g
            return p + 1, (acc[0] + jnp.where(g > 0, g, 0.0), acc[1] + jnp.where(g > 0, 0.0, g))

        return lax.while_loop(more, add, (ptr, zeros if merged else (zeros, zeros)))

    def step(t, c):
        st, ptr = c
        ptr, z = arrivals(t, ptr)
        return upd(st, z)[0], ptr

    def step_frozen(t, c):
        st, ptr, first = c
        ptr, z = arrivals(t, ptr)
        new, spk = upd(st, z)
        live = t < n_steps
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), new, st)
        return new, ptr, jnp.where(spk & live & (first < 0), t, first)

    def window(c, w):
        st, ptr, slots, count = c
        t0 = w * R

        def plain(x):
            s, p = lax.fori_loop(t0, t0 + R, step, x)
            r = unpack(s).r
            return s, p, jnp.where(r > 0, t0 + r - 1, -1)  # the refractory counter dates the window's spike

        def frozen(x):
            return lax.fori_loop(t0, t0 + R, step_frozen, x + (none,))

        st, ptr, spike = lax.cond(t0 + R <= n_steps, plain,
                                  lambda x: lax.cond(t0 >= n_steps, lambda y: y + (none,), frozen, x), (st, ptr))
        hit = spike >= 0
        slots = jnp.where(hit[:, None] & (jnp.arange(L)[None, :] == count[:, None]), spike[:, None], slots)
        return (st, ptr, slots, count + hit.astype(jnp.int32)), None

    c0 = (pack(state), jnp.int32(0), jnp.full((M, L), -1, jnp.int32), jnp.zeros((M,), jnp.int32))
    (x, _, slots, count), _ = lax.scan(window, c0, jnp.arange(n_win, dtype=jnp.int32))
    st = state._replace(y3=x[0], dI_ex=x[1], I_ex=x[2], r=x[3]) if merged else x
    return st, MotorRecord(slots, count)
