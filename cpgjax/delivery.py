"""The delivery kernels: a window's spikes scatter-added into the ring buffer of pending arrivals.

Each bucket (:class:`cpgjax.plan.Bucket`) delivers its active blocks only: the active ones are compacted
(:func:`_compact`) and their rows scatter-added into the ring. Buckets whose sources cannot spike twice in a
window (refractory time >= m - 1 steps) compact over sources instead of (step, source) pairs. The branch is
sized by the window's activity (a small and a full capacity, nested ``lax.cond``), and a window without
spikes in a bucket skips it. Pure functions of traced arrays and static sizes (:class:`cpgjax.plan.Static`).
"""
from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from .plan import Bucket, DeviceNet, Static


def _compact(on, K: int):
    """Indices of the first ``K`` True entries of the bool vector ``on`` ``(n,)``; ``n`` where there are fewer.

    An inclusive prefix sum (associative scan: O(n log n), unlike ``jnp.nonzero``'s cumsum, which XLA's CPU
    backend lowers to an O(n^2) reduce-window) and a binary search for each rank."""
    n = on.shape[0]
    if K <= 8:  # a few argmax passes are cheaper than a prefix sum
        out = []
        for _ in range(K):
            i = jnp.argmax(on)
            hit = on[i]
            out.append(jnp.where(hit, i, n))
            on = on.at[i].set(False)
        return jnp.stack(out).astype(jnp.int32)
    c = lax.associative_scan(jnp.add, on.astype(jnp.int32))
    return jnp.searchsorted(c, jnp.arange(1, K + 1, dtype=jnp.int32), side="left", method="scan_unrolled")


def _tiers(K: int, n: int) -> list[int]:
    """Capacities of the delivery branches: small ones for the common sparse windows, then ``K``."""
    if K >= n:  # dense: one branch over everything
        return [n]
    return sorted({k for k in (16,) if k < K} | {K})



def _switch_by_count(ring, cnt, tiers, make_branch):
    """The smallest tier holding ``cnt`` items (identity when ``cnt == 0``), as nested two-way conds: the
    work of a window follows its activity, not the bucket's worst-case capacity. (A many-way
    ``lax.switch`` here makes XLA copy the ring.)"""
    def level(i):
        if i == len(tiers) - 1:
            return make_branch(tiers[i])
        return lambda r: lax.cond(cnt <= tiers[i], make_branch(tiers[i]), level(i + 1), r)
    return lax.cond(cnt > 0, level(0), lambda r: r, ring)


def deliver(ring, act, b: Bucket, K: int, nblk: int, first_step, st: Static, once: bool = False):
    """Scatter-add the rows of the active blocks of one bucket into the ring.

    ``act``: ``(m, nblk, B)`` source activity (spike multiplicity) for steps ``first_step + j``; a spike of
    step ``first_step + j`` over delay ``d`` lands in slot ``(first_step + j + d) % R``. Returns
    ``(ring, number of active items)`` (blocks when ``once``, else (step, block) pairs).
    """
    R, C = st.ring_rows, st.cols
    RC = R * C
    m, _, B = act.shape
    dtype = ring.dtype
    width = b.off.shape[1]
    if once:  # at most one spike per source and window: compact over blocks, recover each spike's step
        a_src = jnp.max(act, axis=0)  # (nblk, B)
        j_src = jnp.argmax(act, axis=0).astype(jnp.int32)  # (nblk, B)
        on = jnp.any(a_src > 0, axis=1)
        cnt = jnp.sum(on, dtype=jnp.int32)
        a_pad = jnp.concatenate([a_src, jnp.zeros((1, B), dtype)])
        j_pad = jnp.concatenate([j_src, jnp.zeros((1, B), jnp.int32)])

        def branch_once(k):
            def go(ring):
                sel = jnp.arange(nblk, dtype=jnp.int32) if k >= nblk else _compact(on, k)  # nblk = padding
                # materialise: fused into the (k, width) gathers below, XLA recomputes the search per column
                sel = lax.optimization_barrier(sel)
                D = width // B
                val = b.w[sel] * jnp.repeat(a_pad[sel], D, axis=1)
                base = jnp.repeat(((first_step + j_pad[sel]) % R) * C, D, axis=1)
                off = base + b.off[sel]
                off = jnp.where(off >= RC, off - RC, off)
                return ring.at[off.ravel()].add(val.ravel(), mode="promise_in_bounds")
            return go

        return _switch_by_count(ring, cnt, _tiers(K, nblk), branch_once), cnt
    flat = act.reshape(m * nblk, B)
    on = jnp.any(flat > 0, axis=1)
    cnt = jnp.sum(on, dtype=jnp.int32)
    flat_pad = jnp.concatenate([flat, jnp.zeros((1, B), dtype)])

    def branch(k):
        def go(ring):
            # dense (every (step, block) pair, no compaction) when sized for all of them
            sel = jnp.arange(m * nblk, dtype=jnp.int32) if k >= m * nblk else _compact(on, k)
            sel = lax.optimization_barrier(sel)  # see branch_once
            pad = sel >= m * nblk
            j = jnp.where(pad, 0, sel // nblk)
            blk = jnp.where(pad, nblk, sel % nblk)
            val = b.w[blk] * jnp.repeat(flat_pad[jnp.where(pad, m * nblk, sel)], width // B, axis=1)
            base = ((first_step + j) % R) * C
            off = base[:, None] + b.off[blk]
            off = jnp.where(off >= RC, off - RC, off)
            return ring.at[off.ravel()].add(val.ravel(), mode="promise_in_bounds")
        return go

    return _switch_by_count(ring, cnt, _tiers(K, m * nblk), branch), cnt


def bucket_act(mult, b: Bucket, nblk: int, sl, dtype):
    """``(m, nblk, B)`` activity of a bucket's sources: a static slice of the neuron spikes ``(m, N)``, or a
    gather from the generator raster ``(m, G + 1)`` (column G: always zero, the padding)."""
    m = mult.shape[0]
    if sl is None:
        return mult[:, b.src].reshape(m, nblk, -1)
    lo, hi, blk = sl
    act = mult[:, lo:hi]
    if nblk * blk > hi - lo:
        act = jnp.concatenate([act, jnp.zeros((m, nblk * blk - (hi - lo)), dtype)], axis=1)
    return act.reshape(m, nblk, blk)


def deliver_generators(ring, gen, dev: DeviceNet, st: Static, first_step, counts):
    """Deliver spike-generator events emitted in steps ``first_step + j`` (``gen``: ``(m, G)`` counts)."""
    if not st.n_gen:
        return ring
    dtype = ring.dtype
    m = gen.shape[0]
    mult = jnp.concatenate([gen, jnp.zeros((m, 1), dtype)], axis=1)  # (m, G + 1)
    for i, (b, K, nblk, sl) in enumerate(zip(dev.buckets, st.K, st.bucket_rows, st.bucket_slices)):
        if sl is None:
            ring, c = deliver(ring, bucket_act(mult, b, nblk, sl, dtype), b, K, nblk, first_step, st)
            counts[i] = c
    return ring
