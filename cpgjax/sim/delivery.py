"""The delivery kernels: a window's spikes scatter-added into the ring buffer of pending arrivals.

Each bucket (:class:`cpgjax.sim.plan.Bucket`) delivers its active blocks only: the active ones are compacted
(:func:`_compact`) and their rows scatter-added into the ring, in groups, by a loop that runs as many groups
as the window has active items (a window without spikes in a bucket runs none). Buckets whose sources cannot
spike twice in a window (refractory time >= m - 1 steps) compact over sources instead of (step, source)
pairs. The ring is the loop's carry: with nested ``lax.cond`` branches sized by activity instead (the engine
before), XLA:CPU copied the whole ring inside a branch on some networks, which kept the branches coarse (the
3k-neuron network at 1 ms delivered ~20k padded entries per window for ~9k; the loop of groups ran it 2.6x
faster). Only a bucket of one group keeps a two-way cond (any spikes or none). Pure functions of traced
arrays and static sizes (:class:`cpgjax.sim.plan.Static`).

On XLA:CPU with one-kernel loops (:mod:`cpgjax.sim.xla_cpu`, the default there) the window loop must hold no
scatter, so :func:`deliver_loop` and :func:`col_add` deliver by loops of scalar updates instead.
"""
from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from .plan import Bucket, Static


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


def bucket_act(mult, nblk: int, sl, dtype):
    """``(m, nblk, B)`` activity of a bucket's sources: a static slice ``sl = (lo, hi, B)`` of the neuron
    spikes ``mult`` ``(m, N)``, zero-padded to whole blocks."""
    m = mult.shape[0]
    lo, hi, blk = sl
    act = mult[:, lo:hi]
    if nblk * blk > hi - lo:
        act = jnp.concatenate([act, jnp.zeros((m, nblk * blk - (hi - lo)), dtype)], axis=1)
    return act.reshape(m, nblk, blk)


def _items(act, once: bool):
    """The items of a window's bucket activity ``act`` ``(m, nblk, B)``: blocks when ``once`` (``a_src``,
    ``j_src`` ``(nblk, B)``: each source's multiplicity and step), else (step, block) pairs (``flat``
    ``(m * nblk, B)``); returns ``(a_src, j_src, flat, on, n_items, cnt)``, ``on`` ``(n_items,)`` the active
    items and ``cnt`` their number (the unused ones None)."""
    m, nblk, B = act.shape
    if once:
        a_src = jnp.max(act, axis=0)
        j_src = jnp.argmax(act, axis=0).astype(jnp.int32)
        on, flat = jnp.any(a_src > 0, axis=1), None
    else:
        flat = act.reshape(m * nblk, B)
        on, a_src, j_src = jnp.any(flat > 0, axis=1), None, None
    return a_src, j_src, flat, on, on.shape[0], jnp.sum(on, dtype=jnp.int32)


_GROUP_ELEMS = 4096  # scatter entries per group of the delivery loop (4096 measured best of 2k/4k/8k)


def deliver(ring, act, b: Bucket, K: int, nblk: int, first_step, st: Static, once: bool = False):
    """Scatter-add the rows of the active items of one bucket into the ring.

    ``act``: ``(m, nblk, B)`` source activity (spike multiplicity) for steps ``first_step + j``; a spike of
    step ``first_step + j`` over delay ``d`` lands in slot ``(first_step + j + d) % R``. Items are blocks
    when ``once`` (each source spikes at most once per window: compact over blocks, recover each spike's
    step), else (step, block) pairs. The first ``K`` active items are compacted, then scattered in groups of
    ``G`` (about ``_GROUP_ELEMS`` entries each) by a loop that runs only as many groups as the window has
    active items, so the work follows the activity. A bucket whose capacity is one group delivers it in a
    ``lax.cond`` instead (cheaper on one-step windows). Returns ``(ring, number of active items)``.
    """
    R, C = st.ring_rows, st.cols
    RC = R * C
    B = act.shape[2]
    dtype = ring.dtype
    width = b.off.shape[1]
    D = width // B
    a_src, j_src, flat, on, n_items, cnt = _items(act, once)
    if once:
        a_pad = jnp.concatenate([a_src, jnp.zeros((1, B), dtype)])
        j_pad = jnp.concatenate([j_src, jnp.zeros((1, B), jnp.int32)])
    else:
        flat_pad = jnp.concatenate([flat, jnp.zeros((1, B), dtype)])
    dense = K >= n_items
    K = min(K, n_items)
    G = max(1, min(K, _GROUP_ELEMS // max(width, 1)))
    n_groups = -(-K // G)

    def selection():  # (n_groups * G,) the active items (dense: all of them), padded with n_items
        sel = jnp.arange(n_items, dtype=jnp.int32) if dense else _compact(on, K)
        if n_groups * G > K:
            sel = jnp.concatenate([sel, jnp.full((n_groups * G - K,), n_items, jnp.int32)])
        # materialise: fused into the (G, width) gathers, XLA recomputes the search per column
        return lax.optimization_barrier(sel)

    def group(s, ring):  # scatter the items s (G,)
        if once:
            val = b.w[s] * jnp.repeat(a_pad[s], D, axis=1)
            base = jnp.repeat(((first_step + j_pad[s]) % R) * C, D, axis=1)
            off = base + b.off[s]
        else:
            pad = s >= n_items
            j = jnp.where(pad, 0, s // nblk)
            blk = jnp.where(pad, nblk, s % nblk)
            val = b.w[blk] * jnp.repeat(flat_pad[jnp.where(pad, n_items, s)], D, axis=1)
            off = (((first_step + j) % R) * C)[:, None] + b.off[blk]
        off = jnp.where(off >= RC, off - RC, off)
        return ring.at[off.ravel()].add(val.ravel(), mode="promise_in_bounds")

    if n_groups == 1:  # one group: a cond (a one-trip loop costs more on one-step windows)
        return lax.cond(cnt > 0, lambda r: group(selection(), r), lambda r: r, ring), cnt
    sel = selection()
    todo = jnp.where(cnt > 0, n_groups, 0) if dense else (jnp.minimum(cnt, K) + G - 1) // G
    return lax.fori_loop(0, todo, lambda i, r: group(lax.dynamic_slice(sel, (i * G,), (G,)), r), ring), cnt


def _add_at(buf, i, v):
    """``buf[i] += v`` for a scalar index: a dynamic-update-slice (a scatter would keep the loop from being
    compiled as one kernel, see :mod:`cpgjax.sim.xla_cpu`)."""
    i = i.astype(jnp.int32)
    return lax.dynamic_update_slice(buf, lax.dynamic_slice(buf, (i,), (1,)) + v, (i,))


def col_add(buf, cols, vals, loop: bool):
    """``buf`` ``(m, X)`` with ``vals`` ``(m, P)`` added into its columns ``cols`` ``(P,)`` (repeats add up)."""
    if not loop:
        return buf.at[:, cols].add(vals)
    m = buf.shape[0]

    def one(k, buf):
        z, c, k = jnp.int32(0), cols[k].astype(jnp.int32), jnp.asarray(k, jnp.int32)
        return lax.dynamic_update_slice(buf, lax.dynamic_slice(buf, (z, c), (m, 1)) +
                                        lax.dynamic_slice(vals, (z, k), (m, 1)), (z, c))
    return lax.fori_loop(0, cols.shape[0], one, buf)


def table_loop(buf, off, w, row, step, L: int, C: int):
    """The one-kernel form of :func:`cpgjax.sim.chunk.generator_input` for one generator table: ``buf``
    ``(L * C,)`` plus each event's row (``off``, ``w`` ``(rows, D)``; event ``k`` of generator row
    ``row[k]`` emitted in step ``step[k]``); arrivals outside the ``L`` steps are dropped (a 0 added to
    element 0). Events come first, padding (the table's last row) after them: the loop stops at the padding."""
    pad = off.shape[0] - 1
    D = off.shape[1]
    if row.shape[0] == 0:  # no event capacity (no spikes for this table in the run)
        return buf
    delay = off // C  # (rows, D), divided once per chunk, not per entry
    col = off - delay * C

    def event(k, buf):
        r, s = row[k], step[k]

        def entry(e, buf):
            a = s + delay[r, e]
            ok = (a >= 0) & (a < L)
            return _add_at(buf, jnp.where(ok, a * C + col[r, e], 0), jnp.where(ok, w[r, e], 0))
        return lax.fori_loop(0, D, entry, buf)
    return lax.fori_loop(0, jnp.sum(row != pad, dtype=jnp.int32), event, buf)


_LOOP_ALL_ITEMS = 1024  # one-kernel delivery: up to this many items, test each one instead of compacting


def deliver_loop(ring, act, b: Bucket, K: int, nblk: int, first_step, st: Static, once: bool = False):
    """:func:`deliver` without scatters, for the one-kernel window loop (:mod:`cpgjax.sim.xla_cpu`): nested loops
    of scalar updates over the active items, their active sources, and each source's row entries.

    Same arguments and result as :func:`deliver`, and the same sums in the same order (float64 spikes are
    identical). Compiled as one kernel, a loop costs nanoseconds per trip, so a bucket of up to
    ``_LOOP_ALL_ITEMS`` items tests every item (measured faster than compacting on the 1k-neuron random
    networks: 0.27 -> 0.23 s at 0.1 ms, 0.16 -> 0.13 s at 1 ms; slower on the CPG's 2004-block PFN bucket and
    the 10k network, which compact), and nothing can overflow there (the count returned is capped at ``K``).
    """
    R, C = st.ring_rows, st.cols
    RC = R * C
    B = act.shape[2]
    width = b.off.shape[1]
    D = width // B
    a_src, j_src, flat, on, n_items, cnt = _items(act, once)
    K = min(K, n_items)

    def item(i, ring):  # item i: a block (once) or a (step, block) pair
        if once:
            blk, a_row, j_row = i, a_src[i], j_src[i]
        else:
            blk, a_row, j_row = i % nblk, flat[i], jnp.full((B,), i // nblk, jnp.int32)

        def source(q, ring):  # source q of the block: its D entries, if it spiked
            a = a_row[q]
            base = ((first_step + j_row[q]) % R) * C

            def entry(e, ring):
                off = base + b.off[blk, q * D + e]
                off = jnp.where(off >= RC, off - RC, off)
                return _add_at(ring, off, b.w[blk, q * D + e] * a)
            return lax.cond(a > 0, lambda r: lax.fori_loop(0, D, entry, r), lambda r: r, ring)
        return lax.cond(on[i], lambda r: lax.fori_loop(0, B, source, r), lambda r: r, ring)

    if K >= n_items or n_items <= _LOOP_ALL_ITEMS:
        return lax.fori_loop(0, n_items, item, ring), jnp.minimum(cnt, K)
    sel = _compact(on, K)
    return lax.fori_loop(0, jnp.minimum(cnt, K), lambda k, r: item(sel[k], r), ring), cnt
