"""The plan: a network and its inputs turned into what the engine's compiled chunks run on (host work only).

:func:`make_plan` is a pure step, ``(network, inputs, options) -> Plan``: device arrays (:class:`DeviceNet`),
the static sizes the chunk functions are compiled for (:class:`Static`), the initial state (:class:`Carry`)
and the host-side maps (internal numbering, recorded ids, generator events). :class:`cpgjax.Simulator` is the
host layer that advances a plan; :mod:`cpgjax.sim.chunk` holds the compiled window loop, :mod:`cpgjax.sim.delivery`
its scatter kernels.

Connection storage (no ``(time x synapses)`` array is ever built):

* synapses with the same ``(pre, post, delay, channel)`` are merged (their weights summed, float64);
* neurons are renumbered internally so that the sources of each out-degree class (powers of two) are one
  contiguous range; a class forms a bucket of padded rows ``(blocks + 1, B * D)`` of flat ring offsets
  ``delay * C + column`` and weights (the last row is padding). ``C = 2N + 1`` columns: excitatory,
  inhibitory, and one trash column for padding; ``C = N + 1`` with merged channels (float32, where every
  neuron has ``tau_syn_ex == tau_syn_in``: one synaptic current per neuron).
* spike generators: one :class:`GenTable` per out-degree class, a padded row of flat offsets per generator.
  Their events are known ahead, so each chunk scatters all of them into a table of the chunk's arrivals at
  once (:func:`cpgjax.sim.chunk.generator_input`) instead of delivering them window by window.
* the window size ``m`` is the smallest neuron->neuron delay (at most 20 steps); each bucket's capacity ``K``
  (active items per window) starts at :func:`_default_k` and is doubled by the host layer on overflow.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

import jax
import jax.numpy as jnp

from . import xla_cpu
from .inputs import Inputs
from .network import Network
from .neuron import LIFState, cast_propagators, lif_init, propagators as nest_propagators, ref_steps_of
from ..util.values import is_finite


class Bucket(NamedTuple):
    off: jnp.ndarray  # (blocks + 1, B * D) int32 flat offsets delay * C + column; the last row is padding
    w: jnp.ndarray  # (blocks + 1, B * D) weights (pA), padding 0


class GenTable(NamedTuple):
    """The synapses of the spike generators of one out-degree class, one row per generator."""

    off: jnp.ndarray  # (generators + 1, D) int32 flat offsets delay * T + table column; the last row is padding
    w: jnp.ndarray  # (generators + 1, D) weights (pA), padding 0


class DeviceNet(NamedTuple):
    prop: tuple  # Propagators, device arrays (N,)
    E_L: jnp.ndarray  # (N,)
    buckets: tuple  # of Bucket (neuron sources)
    gen_tables: tuple  # of GenTable (spike-generator sources)
    gen_cols: jnp.ndarray  # (T - 1,) int32 ring columns of the generator table's columns (compact table; else (0,))
    bands: tuple  # per band: weights (length,)
    pois_off: jnp.ndarray  # (P,) int32
    pois_w: jnp.ndarray  # (P,)
    pois_gen: jnp.ndarray  # (P,) int32
    dc_col: jnp.ndarray  # (Q,) int32 internal target neuron of each DC connection
    dc_gen: jnp.ndarray  # (Q,) int32
    rec_spikes: jnp.ndarray  # (n_rs,) int32
    rec_v: jnp.ndarray  # (n_rv,) int32


class Carry(NamedTuple):
    lif: LIFState
    ring: jnp.ndarray  # (R * C,) pending arrivals; slot r holds steps t with t % R == r
    rows: jnp.ndarray  # (m, C) arrivals of the coming window, read at the end of the previous one
    band_rings: tuple  # per band (R, length): arrivals through the band, by step slot
    t: jnp.ndarray  # () int32 global step index
    maxcount: jnp.ndarray  # (n_buckets,) int32 most active items of a bucket in one window, this chunk
    key: jnp.ndarray  # PRNG key (Poisson drives)


@dataclass(frozen=True)
class Static:
    block: int  # m: steps per window, <= the smallest neuron->neuron delay
    n: int
    n_gen: int
    ring_rows: int
    cols: int
    K: tuple  # per bucket: most active items (blocks, or (step, block) pairs) handled per window
    bucket_rows: tuple  # blocks per bucket
    bucket_once: tuple  # per bucket: every source spikes at most once per window (compact over sources)
    bands: tuple  # per band: (first internal source, length, delay steps, first ring column)
    bucket_slices: tuple  # per bucket: (lo, hi, B) contiguous internal neuron range and block size
    resolution: float
    n_pois_gen: int
    n_dc_gen: int
    record_all_spikes: bool
    merged: bool = False  # one synaptic channel (C = N + 1 columns): float32, every tau_syn_ex == tau_syn_in
    gen_width: int = 0  # T: columns of the generator table (C, or the generator targets' columns + 1 trash)
    gen_compact: bool = False  # the generator table holds only the columns dev.gen_cols (T - 1 of them)
    one_kernel: bool = False  # no scatter in the window loop, so XLA:CPU compiles it as one kernel (cpgjax.sim.xla_cpu)



def _check_targets(targets, n: int, where: str) -> None:
    bad = (targets < 0) | (targets >= n)
    if bad.any():
        j = int(np.argmax(bad))
        raise ValueError(f"{where}: target[{j}] = {targets[j]} out of range [0, {n})")


def _merge(pre, post, w, d, n_cols_offset: int, *, n_src: int):
    """Merge synapses with equal (pre, post, delay, channel).

    Returns pre, col, w, d (col includes the channel offset) and the merged out-degree per source ``(n_src,)``.
    """
    inh = w <= 0
    col = post.astype(np.int64) + np.where(inh, n_cols_offset, 0)
    if pre.size == 0:
        return pre, col, w, d, np.zeros(n_src, np.int64)
    key = (pre.astype(np.int64) * (col.max() + 1) + col) * (int(d.max()) + 1) + d
    uniq, inv = np.unique(key, return_inverse=True)
    wsum = np.zeros(uniq.size, np.float64)
    np.add.at(wsum, inv, w)
    first = np.zeros(uniq.size, np.int64)
    first[inv[::-1]] = np.arange(inv.size)[::-1]
    pre_m = pre[first]
    return pre_m, col[first], wsum, d[first], np.bincount(pre_m, minlength=n_src)


_BLOCK_ELEMS = 64
_BAND_MIN = 256  # shortest run of one-to-one synapses delivered as a band (each band is one op per window)
_MAX_BANDS = 16  # used only with Simulator(bands=True)


def _find_bands(pre, col, w, d, m: int, n: int):
    """Runs of >= _BAND_MIN synapses ``i -> c0 + (i - lo)`` (consecutive sources, consecutive columns of
    one channel, one delay that is a multiple of m). Returns (mask of band synapses, bands) with each band
    ``(lo, length, delay, c0, weights)`` in the user's numbering."""
    mask = np.zeros(pre.size, bool)
    if pre.size == 0:
        return mask, []
    off = col - pre
    order = np.lexsort((pre, off, d))
    p, o, dd, c = pre[order], off[order], d[order], col[order]
    new = np.ones(p.size, bool)
    new[1:] = (dd[1:] != dd[:-1]) | (o[1:] != o[:-1]) | (p[1:] != p[:-1] + 1) | ((c[1:] >= n) != (c[:-1] >= n))
    run = np.cumsum(new) - 1
    lengths = np.bincount(run)
    starts = np.nonzero(new)[0]
    bands = []
    runs = [r for r in np.nonzero(lengths >= _BAND_MIN)[0] if dd[starts[r]] % m == 0]
    chosen, spans = [], []
    for r in sorted(runs, key=lambda r: -lengths[r]):  # longest first; target spans equal or disjoint
        span = (int(c[starts[r]]), int(lengths[r]))
        if all(span == sp or span[0] + span[1] <= sp[0] or sp[0] + sp[1] <= span[0] for sp in spans):
            chosen.append(r)
            spans.append(span)
        if len(chosen) == _MAX_BANDS:
            break
    for r in sorted(chosen):
        a0 = starts[r]
        ln = int(lengths[r])
        idx = order[a0: a0 + ln]
        mask[idx] = True
        bands.append((int(p[a0]), ln, int(dd[a0]), int(c[a0]), w[idx].astype(np.float64)))
    return mask, bands


_MAX_BLOCK = 20  # steps per window at most


# a bucket whose whole window is at most this many entries (one delivery group) is scattered densely
_DENSE_ELEMS = 4096


def _default_k(rows: int, width: int, m: int) -> int:
    """Initial number of active (step, block) pairs a bucket handles per window (doubled on overflow);
    ``rows`` (all of them, no compaction) for buckets small enough to scatter densely."""
    if rows * width <= _DENSE_ELEMS:
        return int(rows)
    return int(min(rows, max(2, (m * 1024) // max(width, 1))))


def memory_budget(gb: float | None = None) -> int:
    """Bytes a single buffer of a run may take: ``gb``, else ``$CPGJAX_MEMORY_BUDGET_GB``, else half of this
    machine's memory."""
    if gb is None and os.environ.get("CPGJAX_MEMORY_BUDGET_GB"):
        try:
            gb = float(os.environ["CPGJAX_MEMORY_BUDGET_GB"])
        except ValueError:
            raise ValueError(f"$CPGJAX_MEMORY_BUDGET_GB = {os.environ['CPGJAX_MEMORY_BUDGET_GB']!r}: expected GiB") from None
    if gb is not None:
        if not (is_finite(gb) and gb > 0):
            raise ValueError(f"memory_budget_gb = {gb!r}: expected a number of GiB > 0")
        return int(gb * 2**30)
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2)
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 8 * 2**30


class Plan(NamedTuple):
    """What :func:`make_plan` returns: everything a :class:`cpgjax.Simulator` needs to run a network."""

    dev: DeviceNet  # device arrays
    static: Static  # static sizes (the compiled chunk's key)
    carry: Carry  # the state at t = 0
    dtype: object  # jnp.float32 or jnp.float64
    perm: np.ndarray  # (N,) user index of each internal neuron
    inv: np.ndarray  # (N,) internal index of each user neuron
    rec_spike_ids: np.ndarray  # user ids of the recorded spike columns, in the order recorded
    rec_v_ids: np.ndarray  # (n_v,) user ids whose V_m is traced
    ev_step: np.ndarray  # (E,) spike-generator events: emission step, sorted
    ev_gen: np.ndarray  # (E,) their generator
    gen_table: np.ndarray  # (G,) the GenTable of each generator (-1: it has no targets)
    gen_row: np.ndarray  # (G,) its row in that table
    gen_max_delay: int  # longest generator delay (steps)
    bucket_info: list  # per bucket: class, sources, degree, block, blocks, K, once_per_window
    gen_info: list  # per generator table: class, generators, degree
    band_info: list  # per band: sources, delay
    memory_bytes: int  # device arrays and ring buffers


def record_indices(net: Network, spec) -> np.ndarray:
    """Neuron indices ``(k,)`` int32 of a recording spec: None, population name(s), or indices."""
    if spec is None:
        return np.zeros(0, np.int32)
    if isinstance(spec, str):
        spec = [spec]
    if len(spec) and isinstance(spec[0], str):
        return np.concatenate([net.indices(p) for p in spec]).astype(np.int32)
    idx = np.asarray(spec, np.int32)
    if ((idx < 0) | (idx >= net.n)).any():
        raise ValueError(f"record index out of range [0, {net.n})")
    return idx


def _renumber(epre, ecol, ew, ed, m: int, n: int, use_bands: bool):
    """The internal numbering of the merged neuron->neuron synapses (and, with ``use_bands``, the bands).
    Returns ``perm`` (user index of each internal neuron), ``inv``, ``cls_int`` (bucket class of each internal
    neuron, -1: none), the mask of band synapses and the bands ``(first source, length, delay, first column,
    weights)`` in internal numbering."""
    band_mask, bands_ext = _find_bands(epre, ecol, ew, ed, m, n) if use_bands else \
        (np.zeros(epre.size, bool), [])
    for attempt in range(2):
        # Internal numbering: neurons sorted by the out-degree class of their bucketed synapses, so that
        # each bucket's sources are one contiguous range (a static slice instead of an XLA gather, which
        # is slow on CPU). perm[i] is the user's index of internal neuron i; inv maps user -> internal.
        deg_ext = np.bincount(epre[~band_mask], minlength=n)
        cls_ext = np.where(deg_ext > 0, np.ceil(np.log2(np.maximum(deg_ext, 1))).astype(int), -1)
        for _ in range(3):  # a band's source and target ranges share one class: they stay contiguous
            for lo, ln, dd, col0, wb in bands_ext:
                for a0 in (lo, col0 % n):
                    cls_ext[a0: a0 + ln] = cls_ext[a0: a0 + ln].max()
        perm = np.argsort(np.where(cls_ext < 0, 10**6, cls_ext), kind="stable")
        inv = np.empty(n, np.int64)
        inv[perm] = np.arange(n)
        bands = []
        for lo, ln, dd, col0, wb in bands_ext:
            chan, p0 = divmod(col0, n)
            si, ti = inv[lo: lo + ln], inv[p0: p0 + ln]
            if (np.diff(si) != 1).any() or (np.diff(ti) != 1).any():
                break
            bands.append((int(si[0]), ln, int(dd), int(chan * n + ti[0]), wb))
        else:
            break
        band_mask[:] = False  # a band would not stay contiguous: deliver everything through buckets
        bands_ext = []
    cls_int = cls_ext[perm]  # bucket class of each internal neuron (-1: no bucketed synapses)
    return perm, inv, cls_int, band_mask, bands


def _bucket(c: int, srcs, deg, starts, d, col, w, C: int, m: int, ref_int, k_override: dict, dtype):
    """One bucket: the neurons ``srcs`` (internal ids, one contiguous range) of out-degree class ``c``, their
    merged synapses (``starts[s]:starts[s + 1]`` of ``d``, ``col``, ``w``, sorted by source) as padded rows of
    flat ring offsets. Returns ``(Bucket, K, blocks, slice, once_per_window, info)``."""
    D = int(deg[srcs].max())
    B = max(1, _BLOCK_ELEMS // D)  # sources per block: a block's rows are ~_BLOCK_ELEMS scatter entries
    nblk = -(-srcs.size // B)
    off, ww = _source_rows(srcs, starts, d, col, w, C, D, (nblk + 1) * B)  # source r: block r // B, slot r % B
    # a source spikes at most once per window when its refractory time is >= m - 1 steps
    once = bool((ref_int[srcs] >= m - 1).all())
    K = int(k_override.get(("neurons", c), k_override.get(c, _default_k(nblk if once else m * nblk, B * D, m))))
    assert (np.diff(srcs) == 1).all()
    sl = (int(srcs[0]), int(srcs[-1]) + 1, B)
    bucket = Bucket(jnp.asarray(off.reshape(nblk + 1, B * D), jnp.int32),
                    jnp.asarray(ww.reshape(nblk + 1, B * D), dtype))
    info = {"class": c, "sources": int(srcs.size), "degree": D, "block": B, "blocks": int(nblk), "K": K,
            "once_per_window": once}
    return bucket, K, int(nblk), sl, once, info


def _source_rows(srcs, starts, d, col, w, C: int, D: int, n_rows: int):
    """Row ``r`` of ``(n_rows, D)`` flat offsets ``delay * C + column`` and weights: the merged synapses of
    ``srcs[r]`` (``starts[s]:starts[s + 1]`` of ``d``, ``col``, ``w``), padded with the trash column ``C - 1``
    and weight 0; rows past ``srcs`` are all padding."""
    off = np.full((n_rows, D), C - 1, np.int64)
    ww = np.zeros((n_rows, D), np.float64)
    for r, s_ in enumerate(srcs):
        a_, b_ = starts[s_], starts[s_ + 1]
        off[r, : b_ - a_] = d[a_:b_] * C + col[a_:b_]
        ww[r, : b_ - a_] = w[a_:b_]
    return off, ww


def _gen_table(c: int, srcs, deg, starts, d, col, w, C: int, dtype):
    """The generators ``srcs`` (sources ``n + g``) of out-degree class ``c`` as a :class:`GenTable`: row ``r``
    holds the synapses of ``srcs[r]``, padded with the trash column; the last row is all padding. ``col``:
    columns of the generator table, ``C`` its width (``T``)."""
    D = int(deg[srcs].max())
    off, ww = _source_rows(srcs, starts, d, col, w, C, D, srcs.size + 1)
    return GenTable(jnp.asarray(off, jnp.int32), jnp.asarray(ww, dtype)), \
        {"class": c, "generators": int(srcs.size), "degree": D}


def _generator_events(gens):
    """Spike-generator events ``(step, generator)``, int64 ``(E,)`` each, sorted by emission step (stamp - 1);
    stamps <= 0 are never emitted (NEST)."""
    ev_step, ev_gen = [], []
    for i, g in enumerate(gens):
        s = g.stamps[g.stamps >= 1]
        ev_step.append(s - 1)
        ev_gen.append(np.full(s.shape, i))
    ev_step = np.concatenate(ev_step).astype(np.int64) if ev_step else np.zeros(0, np.int64)
    ev_gen = np.concatenate(ev_gen).astype(np.int64) if ev_gen else np.zeros(0, np.int64)
    o = np.argsort(ev_step, kind="stable")
    ev_step, ev_gen = ev_step[o], ev_gen[o]
    return ev_step, ev_gen


def merged_applies(net: Network, x64: bool) -> bool:
    """Whether the engine merges the two synaptic channels by default: in float32, when every neuron has
    ``tau_syn_ex == tau_syn_in`` (NEST's default, and every neuron of the CPG). The update is then the same
    equations summed in another order (:func:`cpgjax.sim.neuron.lif_step_merged`); float64 keeps NEST's."""
    p = net.params
    return (not x64) and bool(np.all(np.asarray(p.tau_syn_ex) == np.asarray(p.tau_syn_in)))


def one_kernel_applies() -> bool:
    """Whether the engine's window loop should avoid scatters: on XLA:CPU with one-kernel loops enabled
    (:mod:`cpgjax.sim.xla_cpu`). Elsewhere (a GPU, or a process that ran jax before importing cpgjax) its
    scatter kernels are faster: a loop of scalar updates run op by op pays XLA's dispatch per entry."""
    return jax.default_backend() == "cpu" and xla_cpu.one_kernel_loops()


class _Synapses(NamedTuple):
    """Every synapse in the internal numbering, sorted by (pre, delay, column), and how the sources group."""

    pre: np.ndarray
    col: np.ndarray
    w: np.ndarray
    d: np.ndarray
    deg: np.ndarray  # (n + generators,) out-degree per source
    starts: np.ndarray  # (n + generators + 1,) first synapse of each source
    classes: np.ndarray  # (n + generators,) out-degree class per source (-1: none)
    perm: np.ndarray  # internal -> user id
    inv: np.ndarray  # user -> internal id
    bands: list  # (first source, length, delay, first column, weights)
    block: int  # m: steps per window


def _channels(net: Network, x64: bool, merge_channels: bool | None) -> bool:
    """Whether the run uses one synaptic channel (where it applies, or as asked; a request that cannot hold is
    refused)."""
    applies = merged_applies(net, x64)
    merged = applies if merge_channels is None else bool(merge_channels)
    if merged and not applies:
        why = ("float64 is NEST's arithmetic, two channels" if x64 else
               "some neuron has tau_syn_ex != tau_syn_in")
        raise ValueError(f"merge_channels=True: {why}; leave merge_channels=None (merged where it applies)")
    return merged


def _synapses(net: Network, gens, block: int | None, use_bands: bool, merged: bool) -> _Synapses:
    """Merge the neuron->neuron synapses, choose the window ``m`` (the smallest delay, capped), renumber the
    neurons by out-degree class, split off the bands, add the generators' synapses and sort."""
    n = net.n
    epre, ecol, ew, ed, _ = _merge(net.pre.astype(np.int64), net.post.astype(np.int64), net.weight,
                                   net.delay.astype(np.int64), n, n_src=n)
    m = int(min(_MAX_BLOCK, ed.min(initial=_MAX_BLOCK))) if block is None else int(block)
    if ed.size and m > ed.min():
        raise ValueError(f"block = {m} steps exceeds the smallest neuron->neuron delay {ed.min()} steps")
    m = max(m, 1)
    # Bands: runs of consecutive sources mapped one-to-one onto consecutive columns with one delay
    # (a multiple of m), e.g. PFN->IN, IN->PFN, IN autapses: delivered as one 2-D slice-add per window.
    perm, inv, cls_int, band_mask, bands = _renumber(epre, ecol, ew, ed, m, n, use_bands)
    if merged:  # a band's columns: the one channel
        bands = [(s0, ln, dd, c0 % n, wb) for s0, ln, dd, c0, wb in bands]
    keep = ~band_mask
    chan = ecol[keep] >= n
    g_pre = [np.full(g.targets.shape, n + i, np.int64) for i, g in enumerate(gens)]
    pre = np.concatenate([inv[epre[keep]]] + g_pre)
    post = np.concatenate([inv[ecol[keep] - chan * n]] + [inv[g.targets] for g in gens]).astype(np.int64)
    w = np.concatenate([ew[keep]] + [g.weights for g in gens])
    d = np.concatenate([ed[keep]] + [g.delays for g in gens]).astype(np.int64)
    pre, col, w, d, deg = _merge(pre, post, w, d, 0 if merged else n, n_src=n + len(gens))
    order = np.lexsort((col, d, pre))
    pre, col, w, d = pre[order], col[order], w[order], d[order]
    starts = np.concatenate([[0], np.cumsum(deg)])
    classes = np.where(deg > 0, np.ceil(np.log2(np.maximum(deg, 1))).astype(int), -1)
    classes[:n] = np.where(deg[:n] > 0, np.maximum(cls_int, classes[:n]), -1)
    return _Synapses(pre, col, w, d, deg, starts, classes, perm, inv, bands, m)


def _ring_size(sy: _Synapses, n: int, h: float, merged: bool, x64: bool, budget: int) -> tuple[int, int]:
    """``(R, C)``: ring rows (a multiple of ``m``, so a window's slots are contiguous) and columns; refused over
    the memory budget. The ring holds neuron->neuron arrivals only (generators arrive through each chunk's
    input table)."""
    m = sy.block
    max_d = int(max(sy.d[sy.pre < n].max(initial=1), max([b_[2] for b_ in sy.bands], default=1)))
    R = m * (-(-(max_d + 2 * m) // m))
    C = (n if merged else 2 * n) + 1
    item = np.dtype(np.float64 if x64 else np.float32).itemsize
    need = (R * C + R * sum(b_[1] for b_ in sy.bands)) * item
    if need > budget:
        raise ValueError(f"the ring buffer would need {need / 2**30:.1f} GiB (longest delay {max_d * h:g} ms = "
                         f"{max_d} steps x {C} columns), over the memory budget of {budget / 2**30:.1f} "
                         "GiB (Simulator(memory_budget_gb=...) or $CPGJAX_MEMORY_BUDGET_GB); shorten the delays")
    return R, C


def _neuron_buckets(sy: _Synapses, net: Network, C: int, k_override: dict, dtype):
    """One bucket per out-degree class of the neurons: ``(buckets, Ks, rows, slices, onces, info)``."""
    n = net.n
    ref_int = ref_steps_of(net.params.t_ref, net.resolution)[sy.perm]
    out = ([], [], [], [], [], [])
    for c in sorted(set(sy.classes[:n][sy.classes[:n] >= 0].tolist())):
        for lst, x in zip(out, _bucket(c, np.nonzero(sy.classes[:n] == c)[0], sy.deg, sy.starts, sy.d, sy.col, sy.w,
                                       C, sy.block, ref_int, k_override, dtype)):
            lst.append(x)
    return out


class _GenTables(NamedTuple):
    tables: list
    info: list
    table_of: np.ndarray  # (generators,) which table holds each generator
    row_of: np.ndarray  # (generators,) its row there
    cols: np.ndarray  # ring columns the generators reach
    compact: bool  # the table has only those columns (mapped back by DeviceNet.gen_cols)
    width: int  # T
    max_delay: int


def _generator_tables(sy: _Synapses, n: int, n_gens: int, C: int, dtype) -> _GenTables:
    """The generators' tables, one per out-degree class: every column (``T = C``) where the generators reach
    over half of them, else only the columns they reach (the CPG: ~30 of 4,235)."""
    is_gen = sy.pre >= n
    gcols = np.unique(sy.col[is_gen])
    compact = bool(2 * gcols.size < C - 1)
    T = gcols.size + 1 if compact else C
    tcol = sy.col.copy()
    if compact:
        tcol[is_gen] = np.searchsorted(gcols, sy.col[is_gen])
    tables, info = [], []
    table_of = np.full(n_gens, -1, np.int64)
    row_of = np.zeros(n_gens, np.int64)
    for c in sorted(set(sy.classes[n:][sy.classes[n:] >= 0].tolist())):
        srcs = n + np.nonzero(sy.classes[n:] == c)[0]
        table_of[srcs - n], row_of[srcs - n] = len(tables), np.arange(srcs.size)
        tab, inf = _gen_table(c, srcs, sy.deg, sy.starts, sy.d, tcol, sy.w, T, dtype)
        tables.append(tab)
        info.append(inf)
    return _GenTables(tables, info, table_of, row_of, gcols, compact, int(T), int(sy.d[is_gen].max(initial=0)))


def _drives(inp: Inputs, inv, n: int, merged: bool, dtype) -> dict:
    """The Poisson and DC inputs' device arrays (columns in the internal numbering)."""
    pois_off, pois_w, pois_gen = [], [], []
    for i, p in enumerate(inp.poisson):
        if p.delays.size and (p.delays != p.delays[0]).any():
            raise ValueError(f"poisson drive {i}: all its connections must share one delay")
        pois_off.append(inv[p.targets] + np.where(p.weights <= 0, 0 if merged else n, 0))
        pois_w.append(p.weights)
        pois_gen.append(np.full(p.targets.shape, i))
    dc_col = [inv[dc.targets] for dc in inp.dc]
    dc_gen = [np.full(dc.targets.shape, i) for i, dc in enumerate(inp.dc)]
    cat = lambda xs, dt: jnp.asarray(np.concatenate(xs) if xs else np.zeros(0), dt)  # noqa: E731
    return dict(pois_off=cat(pois_off, jnp.int32), pois_w=cat(pois_w, dtype), pois_gen=cat(pois_gen, jnp.int32),
                dc_col=cat(dc_col, jnp.int32), dc_gen=cat(dc_gen, jnp.int32))


def _recording(net: Network, record_spikes, record_v, perm, inv):
    """``(all, internal ids recorded, user ids in the order recorded, user ids of V_m)``."""
    rec_all = isinstance(record_spikes, str) and record_spikes == "all"
    rec_s = np.arange(net.n, dtype=np.int32) if rec_all else record_indices(net, record_spikes)
    return rec_all, (rec_s if rec_all else inv[rec_s]), (perm[rec_s] if rec_all else rec_s), \
        record_indices(net, record_v)


def make_plan(net: Network, inp: Inputs, *, record_spikes="all", record_v=None, x64: bool = False, key=None,
              k_override: dict | None = None, block: int | None = None, use_bands: bool = False,
              budget: int | None = None, propagators=nest_propagators, merge_channels: bool | None = None,
              one_kernel: bool | None = None) -> Plan:
    """Plan a run of ``net`` under ``inp`` (arguments as for :class:`cpgjax.Simulator`; ``budget``: bytes a
    buffer may take, default :func:`memory_budget`; ``propagators(params, h)``: the exact-integration
    propagators, NEST's by default; ``merge_channels``: one synaptic channel, None: where it applies, see
    :func:`merged_applies`; ``one_kernel``: the window loop without scatters, None: on the CPU where XLA
    compiles such loops as one kernel, see :func:`one_kernel_applies`). Host work only; call inside
    ``jax.enable_x64(x64)``.

    The steps: the channel mode, the synapses (merged, renumbered, sorted; :func:`_synapses`), the ring's size,
    the neurons' buckets, the generators' tables, the Poisson and DC drives, the recorded ids; then the device
    arrays, the static sizes and the initial state."""
    k_override = k_override or {}
    budget = memory_budget() if budget is None else budget
    merged = _channels(net, x64, merge_channels)
    n, h = net.n, net.resolution
    dtype = jnp.float64 if x64 else jnp.float32
    gens = inp.spike_generators
    for kind, items in (("spike generator", gens), ("poisson drive", inp.poisson), ("dc input", inp.dc)):
        for i, g in enumerate(items):
            _check_targets(g.targets, n, f"{kind} {i}")
    sy = _synapses(net, gens, block, use_bands, merged)
    m, perm, inv, bands = sy.block, sy.perm, sy.inv, sy.bands
    R, C = _ring_size(sy, n, h, merged, x64, budget)
    buckets, Ks, rows, slices, onces, bucket_info = _neuron_buckets(sy, net, C, k_override, dtype)
    gt = _generator_tables(sy, n, len(gens), C, dtype)
    rec_all, rec_s_int, rec_spike_ids, rec_v_ids = _recording(net, record_spikes, record_v, perm, inv)
    iparams = type(net.params)(*[np.asarray(f)[perm] for f in net.params])
    dev = DeviceNet(
        prop=cast_propagators(propagators(iparams, h), dtype),
        E_L=jnp.asarray(iparams.E_L, dtype),
        buckets=tuple(buckets),
        gen_tables=tuple(gt.tables),
        gen_cols=jnp.asarray(gt.cols if gt.compact else np.zeros(0), jnp.int32),
        bands=tuple(jnp.asarray(b_[4], dtype) for b_ in bands),
        **_drives(inp, inv, n, merged, dtype),
        rec_spikes=jnp.asarray(rec_s_int, jnp.int32),
        rec_v=jnp.asarray(inv[rec_v_ids], jnp.int32),
    )
    static = Static(block=m, n=n, n_gen=len(gens), ring_rows=R, cols=C, K=tuple(Ks),
                    bucket_rows=tuple(rows), bucket_slices=tuple(slices), bucket_once=tuple(onces),
                    bands=tuple((b_[0], b_[1], b_[2], b_[3]) for b_ in bands), resolution=h,
                    n_pois_gen=len(inp.poisson), n_dc_gen=len(inp.dc), record_all_spikes=rec_all, merged=merged,
                    gen_width=gt.width if gens else 0, gen_compact=gt.compact and bool(gens),
                    one_kernel=one_kernel_applies() if one_kernel is None else bool(one_kernel))
    memory_bytes = int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(dev))
                       + (R * C + R * sum(b_[1] for b_ in bands)) * np.dtype(dtype).itemsize)
    ev_step, ev_gen = _generator_events(gens)
    key = jax.random.key(0) if key is None else key
    carry = Carry(
        lif=lif_init(iparams, dtype),
        ring=jnp.zeros(R * C, dtype),
        rows=jnp.zeros((m, C), dtype),
        band_rings=tuple(jnp.zeros((R, b_[1]), dtype) for b_ in bands),
        t=jnp.asarray(0, jnp.int32),
        maxcount=jnp.zeros(len(buckets), jnp.int32),
        key=key,
    )
    return Plan(dev, static, carry, dtype, perm, inv, rec_spike_ids, rec_v_ids, ev_step, ev_gen, gt.table_of,
                gt.row_of, gt.max_delay, bucket_info, gt.info, [{"sources": b_[1], "delay": b_[2]} for b_ in bands],
                memory_bytes)
