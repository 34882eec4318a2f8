"""The compiled chunk: ``lax.scan`` over windows of ``m`` steps (time-major), at module level.

:func:`chunk` and :func:`prime` are jitted with the static sizes (:class:`cpgjax.plan.Static`, hashable) as a
static argument, so every simulator of the same static shape shares one compilation (jax's own cache; the
chunk length is the leading axis of ``xs``). Their array arguments are a plan's :class:`~cpgjax.plan.DeviceNet`
and :class:`~cpgjax.plan.Carry`.
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from .delivery import bucket_act, deliver, deliver_generators
from .neuron import lif_step, lif_step_merged
from .plan import Carry, DeviceNet, Static

_POISSON_TERMS = 12  # the CDF is summed up to k = 11: exact for rate*h <~ 0.5 to well below 1e-9


@partial(jax.jit, static_argnums=0)
def prime(st: Static, dev: DeviceNet, carry: Carry, gen0) -> Carry:
    """Before the first window: deliver the first window's generator spikes (``gen0`` ``(m, G)``), read its
    rows. ``maxcount`` says how many items each bucket had, as after a chunk: the host re-runs the prime with
    more capacity where a bucket overflowed."""
    m, R, C = st.block, st.ring_rows, st.cols
    counts = [jnp.int32(0)] * len(st.K)
    ring = deliver_generators(carry.ring, gen0, dev, st, carry.t, counts)
    rows = lax.dynamic_slice(ring, ((carry.t % R) * C,), (m * C,)).reshape(m, C)
    maxc = jnp.maximum(carry.maxcount, jnp.stack(counts)) if counts else carry.maxcount
    return carry._replace(ring=ring, rows=rows, maxcount=maxc)


@partial(jax.jit, static_argnums=0)
def chunk(st: Static, dev: DeviceNet, carry: Carry, xs):
    """One chunk: ``lax.scan`` over windows of ``m = st.block`` steps (``m`` <= the smallest neuron->neuron delay).

    No spike emitted inside a window reaches a neuron inside the same window, so the window's arrivals are
    read up front (``rows``, carried from the previous window), its ``m`` LIF steps run in an inner scan,
    and then all its spikes are delivered at once; spike-generator events are delivered one window ahead.
    The ring only ever sees a chain of writes followed by one read per window, so XLA updates it in place.

    ``xs``: per-window inputs ``(n_windows, m, ...)`` (:meth:`cpgjax.Simulator._chunk_xs`). Returns ``(carry,
    (spikes (L, ...), V_m (L, n_v)))``, ``L = n_windows * m`` steps, time-major.
    """
    N, R, C, m = st.n, st.ring_rows, st.cols, st.block
    h = st.resolution
    dtype = carry.ring.dtype

    def inner(c, x):
        lif, key = c
        row, pois_rate, dc_amp, t = x
        w_ex, w_in = (row[:N], None) if st.merged else (row[:N], row[N: 2 * N])
        i0 = jnp.zeros((N,), dtype)  # DC arrives through dc_amp (see _chunk_xs), not through the ring
        if st.n_pois_gen:
            lam = pois_rate[dev.pois_gen] * (h / 1000.0)
            u = jax.random.uniform(jax.random.fold_in(key, t), lam.shape, dtype)
            term = jnp.exp(-lam)
            cdf = term
            count = jnp.zeros_like(lam)
            for k in range(1, _POISSON_TERMS):
                count = count + (u > cdf)
                term = term * lam / k
                cdf = cdf + term
            extra = jnp.zeros((C - 1,), dtype).at[dev.pois_off].add(count * dev.pois_w)
            if st.merged:
                w_ex = w_ex + extra
            else:
                w_ex, w_in = w_ex + extra[:N], w_in + extra[N:]
        if st.n_dc_gen:
            i0 = i0 + jnp.zeros((N,), dtype).at[dev.dc_col].add(dc_amp[dev.dc_gen])
        if st.merged:
            lif, spiked = lif_step_merged(dev.prop, lif, w_ex, i0)
        else:
            lif, spiked = lif_step(dev.prop, lif, w_ex, w_in, i0)
        rec_s = jnp.zeros((0,), bool) if st.record_all_spikes else spiked[dev.rec_spikes]
        rec_v = (lif.y3 + dev.E_L)[dev.rec_v]
        return (lif, key), (spiked, rec_s, rec_v)

    def window(carry: Carry, x):
        gen_next, pois_rate, dc_amp = x  # (m, G) events of the NEXT window; (m, Gp), (m, Gd) this window
        lif, ring, rows, band_rings, t, maxc, key = carry
        ring = lax.dynamic_update_slice(ring, jnp.zeros((m * C,), dtype), ((t % R) * C,))
        (lif, key), (spiked, rec_s, rec_v) = lax.scan(
            inner, (lif, key), (rows, pois_rate, dc_amp, t + jnp.arange(m, dtype=jnp.int32)), unroll=True)
        counts = [jnp.int32(0)] * len(st.K)
        mult = spiked.astype(dtype)  # (m, N)
        # Bands: the rows of steps t+d .. t+d+m-1 of a band are written by this window only, so each band
        # has its own ring that is only ever overwritten (no read-modify-write, which makes XLA copy).
        # The update is materialised first (barrier): fused into the update, XLA rewrites the whole ring.
        vals = lax.optimization_barrier(tuple(mult[:, slo: slo + ln] * wb for (slo, ln, dd, c0), wb in
                                              zip(st.bands, dev.bands)))
        band_rings = tuple(lax.dynamic_update_slice(br, v, ((t + dd) % R, jnp.int32(0)))
                           for br, v, (slo, ln, dd, c0) in zip(band_rings, vals, st.bands))
        for i, (b, K, nblk, sl, once) in enumerate(
                zip(dev.buckets, st.K, st.bucket_rows, st.bucket_slices, st.bucket_once)):
            if sl is not None:
                ring, counts[i] = deliver(ring, bucket_act(mult, b, nblk, sl, dtype), b, K, nblk, t, st, once)
        ring = deliver_generators(ring, gen_next, dev, st, t + m, counts)
        if st.record_all_spikes:
            rec_s = jnp.packbits(spiked, axis=1)  # (m, ceil(N/8)) uint8: 8x less to write and copy out
        if counts:
            maxc = jnp.maximum(maxc, jnp.stack(counts))
        rows = lax.dynamic_slice(ring, (((t + m) % R) * C,), (m * C,)).reshape(m, C)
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
        return Carry(lif, ring, rows, band_rings, t + m, maxc, key), (rec_s, rec_v)

    carry, (rec_s, rec_v) = lax.scan(window, carry, xs)
    L = rec_s.shape[0] * m
    return carry, (rec_s.reshape((L,) + rec_s.shape[2:]), rec_v.reshape((L,) + rec_v.shape[2:]))
