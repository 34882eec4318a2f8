"""The compiled chunk: ``lax.scan`` over windows of ``m`` steps (time-major), at module level.

:func:`chunk` (and :func:`prime`, before the first window) is jitted with the static sizes
(:class:`cpgjax.sim.plan.Static`, hashable) as a static argument, so every simulator of the same static shape
shares one compilation (jax's own cache; the chunk length is the leading axis of ``xs``, the generator event
capacity that of ``gen_events``). Its array arguments are a plan's :class:`~cpgjax.sim.plan.DeviceNet` and
:class:`~cpgjax.sim.plan.Carry`.
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from .delivery import bucket_act, col_add, deliver, deliver_loop, table_loop
from .neuron import LIFState, lif_step, lif_step_merged
from .plan import Carry, DeviceNet, Static

_UNROLL_STATE_BYTES = 128 * 1024  # see chunk(): above this, two-channel windows unroll their steps
_POISSON_TERMS = 12  # the CDF is summed up to k = 11: exact for rate*h <~ 0.5 to well below 1e-9


@partial(jax.jit, static_argnums=0)
def prime(st: Static, dev: DeviceNet, carry: Carry, gen_events) -> Carry:
    """Before the first window: add its generator arrivals (events relative to step 0) to ``carry.rows``."""
    return carry._replace(rows=add_generator_rows(st, dev, carry.rows,
                                                  generator_input(st, dev, gen_events, st.block, carry.rows.dtype)[0]))


def add_generator_rows(st: Static, dev: DeviceNet, rows, gen_rows):
    """``rows`` ``(m, C)`` plus a window's rows of the generator table ``(m, T)`` (a compact table: into the
    columns ``dev.gen_cols``; its last column is the trash)."""
    if st.gen_compact:
        return col_add(rows, dev.gen_cols, gen_rows[:, :-1], st.one_kernel)
    return rows + gen_rows


def generator_input(st: Static, dev: DeviceNet, gen_events, L: int, dtype):
    """The spike-generator arrivals of a chunk's ``L`` steps, ``(L // m, m, T)`` (time-major, by window;
    ``T = st.gen_width`` columns, see :func:`add_generator_rows`).

    Generator spikes are known before the chunk runs, so all of them are added at once into a table of the
    chunk's steps, instead of by the window loop: by XLA's scatter, or in one-kernel mode by a loop of scalar
    updates (:func:`cpgjax.sim.delivery.table_loop`, compiled as one kernel too). ``gen_events``: per
    :class:`~cpgjax.sim.plan.GenTable`, ``(row, step)`` int32 ``(E,)`` each: the generator's row (padding: the
    table's last row) and its emission step relative to the chunk's first step (from ``-gen_max_delay`` on:
    earlier spikes still arriving). An event of step ``s`` over delay ``d`` arrives in step ``s + d``;
    arrivals outside the chunk are dropped (the chunk before or after counts them).
    """
    C, m = st.gen_width, st.block
    buf = jnp.zeros((L * C,), dtype)
    for tab, (row, step) in zip(dev.gen_tables, gen_events):
        if st.one_kernel:  # (side by side: 10k / 10M 5.7 -> 3.2 s, 3k 1.14 -> 0.90 s, 1k 0.23 -> 0.21 s)
            buf = table_loop(buf, tab.off, tab.w, row, step, L, C)
            continue
        off = tab.off[row]  # (E, D)
        d = off // C
        arrive = step[:, None] + d
        idx = jnp.where((arrive >= 0) & (arrive < L), arrive * C + (off - d * C), L * C)
        buf = buf.at[idx.ravel()].add(tab.w[row].ravel(), mode="drop")  # L * C: dropped
    return buf.reshape(L // m, m, C)


def _poisson_rows(st: Static, dev: DeviceNet, pois_rate, key, t, dtype):
    """A window's Poisson arrivals ``(m, C)``: every count at once, ``(m, P)``, by inverting the CDF."""
    m, C, h = st.block, st.cols, st.resolution
    lam = pois_rate[:, dev.pois_gen] * (h / 1000.0)
    u = jax.random.uniform(jax.random.fold_in(key, t), lam.shape, dtype)
    term = jnp.exp(-lam)
    cdf = term
    count = jnp.zeros_like(lam)
    for k in range(1, _POISSON_TERMS):
        count = count + (u > cdf)
        term = term * lam / k
        cdf = cdf + term
    return col_add(jnp.zeros((m, C), dtype), dev.pois_off, count * dev.pois_w, st.one_kernel)


def _write_bands(st: Static, dev: DeviceNet, band_rings, mult, t):
    """A window's spikes ``mult`` ``(m, N)`` into the bands' rings. The rows of steps t+d .. t+d+m-1 of a band
    are written by this window only, so each band has its own ring that is only ever overwritten (no
    read-modify-write, which makes XLA copy). The update is materialised first (barrier): fused into the
    update, XLA rewrites the whole ring."""
    R = st.ring_rows
    vals = lax.optimization_barrier(tuple(mult[:, slo: slo + ln] * wb for (slo, ln, dd, c0), wb in
                                          zip(st.bands, dev.bands)))
    return tuple(lax.dynamic_update_slice(br, v, ((t + dd) % R, jnp.int32(0)))
                 for br, v, (slo, ln, dd, c0) in zip(band_rings, vals, st.bands))


def _next_rows(st: Static, dev: DeviceNet, ring, band_rings, gen_next, t):
    """The next window's arrivals ``(m, C)``: its ring rows, the generator table's rows and the bands'."""
    R, C, m = st.ring_rows, st.cols, st.block
    rows = lax.dynamic_slice(ring, (((t + m) % R) * C,), (m * C,)).reshape(m, C)
    if st.n_gen:  # here, not at the start of the window: added there, XLA fused it into every LIF step of
        rows = add_generator_rows(st, dev, rows, gen_next)  # the window and recomputed them (CPG 2.7x slower)
    if st.bands:
        # One concatenate of column pieces: per-band .at[].add lowers to a (slow) scatter, and
        # dynamic_update_slice into rows makes XLA copy rows once per band.
        parts = {}
        for br, (slo, ln, dd, c0) in zip(band_rings, st.bands):
            p = lax.dynamic_slice(br, ((t + m) % R, jnp.int32(0)), (m, ln))
            parts[(c0, ln)] = parts[(c0, ln)] + p if (c0, ln) in parts else p
        pieces, at = [], 0
        for (c0, ln) in sorted(parts):
            pieces += [rows[:, at:c0], rows[:, c0: c0 + ln] + parts[(c0, ln)]]
            at = c0 + ln
        rows = jnp.concatenate(pieces + [rows[:, at:]], axis=1)
    return rows


class _Steps(NamedTuple):
    pack: object  # LIFState -> the carried form ((k, N) floats, (N,) refractory counts)
    unpack: object
    step: object  # (LIFState, step inputs) -> (LIFState, (spiked, recorded spikes, recorded V_m))
    inner: object  # step on the packed state (the inner scan's body)
    unrolled: bool  # the inner scan unrolled (see the window loop)


def _lif_steps(st: Static, dev: DeviceNet, dtype) -> _Steps:
    """The LIF steps of a window. The inner loop carries the LIF state packed, ((k, N) floats, (N,) refractory
    counts): carried as seven arrays, XLA copied each of them in every step (merged: the inhibitory fields stay
    0, not carried)."""
    N = st.n
    fields = ("y3", "y0", "dI_ex", "I_ex") if st.merged else ("y3", "y0", "dI_ex", "I_ex", "dI_in", "I_in")
    unrolled = not (st.merged or st.one_kernel) and len(fields) * N * jnp.dtype(dtype).itemsize > _UNROLL_STATE_BYTES

    def pack(lif):
        return jnp.stack([getattr(lif, f) for f in fields]), lif.r

    def unpack(c):
        F, r = c
        zero = jnp.zeros((N,), dtype)
        return LIFState(r=r, **{f: F[fields.index(f)] if f in fields else zero
                                for f in LIFState._fields if f != "r"})

    def step(lif, x):
        row, i0 = x if st.n_dc_gen else (x, jnp.zeros((N,), dtype))
        # row (C,): this step's arrivals (ring, generators, Poisson drives); i0 (N,): the DC current
        w_ex, w_in = (row[:N], None) if st.merged else (row[:N], row[N: 2 * N])
        if st.merged:
            lif, spiked = lif_step_merged(dev.prop, lif, w_ex, i0)
        else:
            lif, spiked = lif_step(dev.prop, lif, w_ex, w_in, i0)
        rec_s = jnp.zeros((0,), bool) if st.record_all_spikes else spiked[dev.rec_spikes]
        rec_v = (lif.y3 + dev.E_L)[dev.rec_v]
        return lif, (spiked, rec_s, rec_v)

    def inner(c, x):
        lif, ys = step(unpack(c), x)
        return pack(lif), ys

    return _Steps(pack, unpack, step, inner, unrolled)


@partial(jax.jit, static_argnums=0)
def chunk(st: Static, dev: DeviceNet, carry: Carry, xs, gen_events):
    """One chunk: ``lax.scan`` over windows of ``m = st.block`` steps (``m`` <= the smallest neuron->neuron delay).

    No spike emitted inside a window reaches a neuron inside the same window, so the window's arrivals are
    read up front (``rows``, carried from the previous window, which added its rows of the generator table,
    :func:`generator_input`), its ``m`` LIF steps run in an inner scan, and then all its spikes are
    delivered at once. The ring only ever sees a chain of writes followed by one read per window, so XLA
    updates it in place.

    ``xs``: per-window inputs ``(n_windows, m, ...)`` (:meth:`cpgjax.Simulator._chunk_xs`); ``gen_events``:
    the generator events for the arrivals of steps ``t + m`` to ``t + m + L - 1`` (one window ahead: each
    window adds the next one's rows to ``rows``), relative to ``t + m`` (see :func:`generator_input`; the
    first window's arrivals are added by :func:`prime`). Returns ``(carry, (spikes (L, ...), V_m (L, n_v)))``,
    ``L = n_windows * m`` steps, time-major.
    """
    N, R, C, m = st.n, st.ring_rows, st.cols, st.block
    dtype = carry.ring.dtype

    pack, unpack, step, inner, unrolled = _lif_steps(st, dev, dtype)

    def window(carry: Carry, x):
        gen_next, pois_rate, dc_amp = x  # (m, T) generator arrivals of the NEXT window; (m, Gp), (m, Gd) this one
        lif, ring, rows, band_rings, t, maxc, key = carry
        ring = lax.dynamic_update_slice(ring, jnp.zeros((m * C,), dtype), ((t % R) * C,))
        if st.n_pois_gen:
            rows = rows + _poisson_rows(st, dev, pois_rate, key, t, dtype)
        # DC arrives through dc_amp (see _chunk_xs), not through the ring: (m, N) per step
        xs_in = (rows, col_add(jnp.zeros((m, N), dtype), dev.dc_col, dc_amp[:, dev.dc_gen], st.one_kernel)) \
            if st.n_dc_gen else rows
        # The steps: a rolled loop. Unrolled, XLA fused each step's update with all the steps before it and
        # recomputed them (10 steps: ~5x the work). But a rolled loop copies its carried state every step,
        # which costs more than the recomputation where that state is large and the update is not the merged
        # one: unrolled where two channels carry over _UNROLL_STATE_BYTES (float64: the CPG 1.75 -> 1.28 s,
        # 10k neurons 11.1 -> 10.0 s; float32 merged stays rolled: the CPG 0.56 s rolled, 0.69 unrolled).
        # Compiled as one kernel (st.one_kernel), the copies cost no dispatch: rolled always (float64 CPG
        # 0.97 s unrolled, 0.74 rolled; 10k neurons 11.0 -> 9.9 s).
        if m == 1:  # one step: no loop, nothing to pack
            lif, ys = step(lif, jax.tree_util.tree_map(lambda a: a[0], xs_in))
            spiked, rec_s, rec_v = (y[None] for y in ys)
        else:
            c, (spiked, rec_s, rec_v) = lax.scan(inner, pack(lif), xs_in, unroll=m if unrolled else 1)
            lif = unpack(c)
        counts = [jnp.int32(0)] * len(st.K)
        mult = spiked.astype(dtype)  # (m, N)
        band_rings = _write_bands(st, dev, band_rings, mult, t)
        for i, (b, K, nblk, sl, once) in enumerate(
                zip(dev.buckets, st.K, st.bucket_rows, st.bucket_slices, st.bucket_once)):
            kernel = deliver_loop if st.one_kernel else deliver  # one kernel: no scatter in the loop
            ring, counts[i] = kernel(ring, bucket_act(mult, nblk, sl, dtype), b, K, nblk, t, st, once)
        if st.record_all_spikes:
            rec_s = jnp.packbits(spiked, axis=1)  # (m, ceil(N/8)) uint8: 8x less to write and copy out
        if counts:
            maxc = jnp.maximum(maxc, jnp.stack(counts))
        rows = _next_rows(st, dev, ring, band_rings, gen_next, t)
        return Carry(lif, ring, rows, band_rings, t + m, maxc, key), (rec_s, rec_v)

    pois, dc = xs
    n_w = pois.shape[0]
    gen = generator_input(st, dev, gen_events, n_w * m, dtype) if st.n_gen else jnp.zeros((n_w, m, 0), dtype)
    carry, (rec_s, rec_v) = lax.scan(window, carry, (gen, pois, dc))
    L = rec_s.shape[0] * m
    return carry, (rec_s.reshape((L,) + rec_s.shape[2:]), rec_v.reshape((L,) + rec_v.shape[2:]))
