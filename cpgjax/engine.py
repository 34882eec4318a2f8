"""The fixed-step simulation engine: event-driven synaptic delivery into a ring buffer, ``lax.scan`` in chunks.

Time axis convention: time-major everywhere (``(T, ...)``), step ``n`` covers ``(n h, (n+1) h]`` and a
spike emitted in step ``n`` carries NEST's stamp ``(n+1) h``.

Connection storage (no ``(time x synapses)`` array is ever built):

* synapses with the same ``(pre, post, delay, channel)`` are merged (their weights summed, float64);
* neurons are renumbered internally so that the sources of each out-degree class (powers of two) are one
  contiguous range; a class forms a bucket of padded rows ``(blocks + 1, B * D)`` of flat ring offsets
  ``delay * C + column`` and weights (the last row is padding). ``C = 2N + 1`` columns: excitatory,
  inhibitory, and one trash column for padding. Spike generators form buckets of their own.

Time advances in windows of ``m`` steps, ``m`` = the smallest neuron->neuron delay (at most 20): no spike
emitted inside a window reaches a neuron inside it. So each window reads its ``m`` rows of the ring once
(at the end of the previous window, after every write: reading and writing the ring within one step made
XLA copy all of it every step), runs its ``m`` LIF steps in an unrolled inner scan, then delivers all its
spikes bucket by bucket: the active blocks are compacted (``_compact``) and their rows scatter-added into
the ring. Buckets whose sources cannot spike twice in a window (refractory time >= m - 1 steps) compact
over sources instead of (step, source) pairs. The delivery branch is sized by the window's activity (a
small and a full capacity, nested ``lax.cond``), and a window without spikes in a bucket skips it.
Generator spikes are delivered one window ahead. ``bands=True`` also delivers long one-to-one
projections as slice-adds (exact; not faster on XLA:CPU here, so off by default).

If more sources spike in one window than a bucket's capacity ``K``, the chunk is re-run from its saved
start state with ``K`` doubled: results are always exact; ``K`` only trades speed.

Exactness: in float64 mode the update is NEST's arithmetic (``neuron.lif_step``); merged multapses and
scatter order change the summation order of simultaneous arrivals (differences ~1e-16 relative).
"""
from __future__ import annotations

import dataclasses
import math
import os
import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

import jax
import jax.numpy as jnp
from jax import lax

from .inputs import Inputs, times_to_stamps
from .network import Network
from .neuron import LIFState, cast_propagators, lif_init, lif_step, propagators, ref_steps_of
from .values import is_finite, is_int

_CHUNK_FNS: dict = {}
_PRIME_FNS: dict = {}
_POISSON_TERMS = 12  # the CDF is summed up to k = 11: exact for rate*h <~ 0.5 to well below 1e-9


class Bucket(NamedTuple):
    src: jnp.ndarray  # (blocks * B,) int32 generator columns (generator buckets); (0,) for neuron buckets
    off: jnp.ndarray  # (blocks + 1, B * D) int32 flat offsets delay * C + column; the last row is padding
    w: jnp.ndarray  # (blocks + 1, B * D) weights (pA), padding 0


class DeviceNet(NamedTuple):
    prop: tuple  # Propagators, device arrays (N,)
    E_L: jnp.ndarray  # (N,)
    buckets: tuple  # of Bucket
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
    bucket_slices: tuple  # per bucket: (lo, hi, B) contiguous internal neuron range and block size, or None (generators: gather)
    resolution: float
    n_pois_gen: int
    n_dc_gen: int
    record_all_spikes: bool


@dataclass
class SimResult:
    """Spike events (NEST spike-recorder layout) and membrane traces.

    senders: int ``(E,)`` neuron indices; times: float ``(E,)`` ms (the step's stamp ``(n+1) h``), sorted by
    time then sender. v: ``(T, n_v)`` membrane potential (mV) after each step, time-major; v_times ``(T,)``
    stamps; v_ids ``(n_v,)`` neuron indices.
    """

    senders: np.ndarray
    times: np.ndarray
    v: np.ndarray
    v_times: np.ndarray
    v_ids: np.ndarray
    t_sim: float
    n_neurons: int
    resolution: float
    populations: dict

    def of(self, population_or_idx) -> tuple[np.ndarray, np.ndarray]:
        """(senders, times) restricted to a population name or an index array."""
        if isinstance(population_or_idx, str):
            a, b = self.populations[population_or_idx]
            m = (self.senders >= a) & (self.senders < b)
        else:
            m = np.isin(self.senders, np.asarray(population_or_idx))
        return self.senders[m], self.times[m]

    def steps(self) -> np.ndarray:
        """Emission step of every recorded spike ``(E,)`` (stamp - 1)."""
        return stamps_of(self.times, self.resolution) - 1

    def raster(self, population_or_idx, t0_step: int = 0, n_steps: int | None = None) -> np.ndarray:
        """Bool raster ``(n_steps, n)`` (time-major) of a population or index array: entry ``[j, i]`` is
        whether its neuron ``i`` spiked in step ``t0_step + j``. Default: the whole run."""
        if isinstance(population_or_idx, str):
            a, b = self.populations[population_or_idx]
            idx = np.arange(a, b)
        else:
            idx = np.asarray(population_or_idx, np.int64)
        n_steps = int(round(self.t_sim / self.resolution)) - t0_step if n_steps is None else int(n_steps)
        pos = np.full(self.n_neurons, -1, np.int64)
        pos[idx] = np.arange(idx.size)
        need = n_steps * idx.size
        budget = memory_budget()
        if need > budget:
            raise ValueError(f"a raster of {n_steps:,} steps x {idx.size:,} neurons would need {need / 2**30:.1f} GiB, "
                             f"over the memory budget of {budget / 2**30:.1f} GiB ($CPGJAX_MEMORY_BUDGET_GB); ask for "
                             "fewer steps (t0_step, n_steps) or neurons, or use the spike lists (senders, times)")
        st = self.steps() - t0_step
        m = (pos[self.senders] >= 0) & (st >= 0) & (st < n_steps)
        out = np.zeros((n_steps, idx.size), bool)
        out[st[m], pos[self.senders[m]]] = True
        return out

    def counts(self) -> np.ndarray:
        """Spike count per neuron ``(N,)``."""
        return np.bincount(self.senders, minlength=self.n_neurons)


def stamp_ms(stamps, resolution: float) -> np.ndarray:
    """Step stamps -> ms exactly as NEST's ``Time::get_ms`` forms them (tics of 1 us times ms_per_tic = 0.001)."""
    return (np.asarray(stamps, np.int64) * int(round(resolution * 1000))) * 0.001


def stamps_of(times_ms, resolution: float) -> np.ndarray:
    """Spike times (ms, on the grid) -> integer stamps; the inverse of :func:`stamp_ms`. A spike with stamp
    ``s`` was emitted in step ``s - 1`` (the one stamp <-> step convention of the whole package)."""
    return np.rint(np.asarray(times_ms, np.float64) / resolution).astype(np.int64)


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


_DENSE_ELEMS = 50_000  # a bucket whose whole window is at most this many entries is scattered densely


def _default_k(rows: int, width: int, m: int) -> int:
    """Initial number of active (step, block) pairs a bucket handles per window (doubled on overflow);
    ``rows`` (all of them, no compaction) for buckets small enough to scatter densely."""
    if rows * width <= _DENSE_ELEMS:
        return int(rows)
    return int(min(rows, max(2, (m * 1024) // max(width, 1))))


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


class Simulator:
    """Compiles a network and its inputs, then advances them in chunks (state kept between ``run`` calls).

    Args:
      net: the network.
      inputs: external inputs (or None).
      record_spikes: "all", None, or population names / an index array.
      record_v: None, population names or neuron indices whose V_m is traced each step.
      x64: float64 mode (NEST arithmetic); float32 otherwise.
      key: PRNG key, required when ``inputs`` has Poisson drives.
      chunk_steps: steps per compiled ``lax.scan`` call.
      k_override: initial bucket capacities, keyed by ``(kind, degree class)`` (see :meth:`capacities`) or by
        degree class alone; they only trade speed (overflow re-runs a chunk with more).
      block: steps per window (default: the smallest neuron->neuron delay, at most 20).
      bands: deliver long one-to-one projections as slice-adds (exact; not faster on XLA:CPU here).
    """

    def __init__(self, net: Network, inputs: Inputs | None = None, *, record_spikes="all", record_v=None,
                 x64: bool = False, key=None, chunk_steps: int = 5000, k_override: dict | None = None,
                 block: int | None = None, bands: bool = False, memory_budget_gb: float | None = None):
        net.validate()
        self.net = net
        self.inputs = inputs or Inputs()
        for name, v in (("x64", x64), ("bands", bands)):
            if not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"Simulator: {name} = {v!r}: expected True or False")
        self.x64 = bool(x64)
        self.memory_budget = memory_budget(memory_budget_gb)
        for name, v in (("chunk_steps", chunk_steps), ("block", block)):
            if v is None and name == "block":
                continue
            if not is_int(v) or v < 1:
                raise ValueError(f"Simulator: {name} = {v!r}: expected an integer >= 1 (steps)")
        self.chunk_steps = int(chunk_steps)
        if self.inputs.poisson and key is None:
            raise ValueError("Poisson drives need an explicit PRNG key: pass key=jax.random.key(seed)")
        try:
            with jax.enable_x64(self.x64):
                self._build(record_spikes, record_v, key, k_override or {}, block, bands)
        except KeyError as e:  # an unknown population name in record_spikes / record_v
            raise ValueError(f"Simulator: record_spikes / record_v: {e.args[0]}") from None

    # ------------------------------------------------------------------ compile
    def _idx(self, spec) -> np.ndarray:
        if spec is None:
            return np.zeros(0, np.int32)
        if isinstance(spec, str):
            spec = [spec]
        if len(spec) and isinstance(spec[0], str):
            return np.concatenate([self.net.indices(p) for p in spec]).astype(np.int32)
        idx = np.asarray(spec, np.int32)
        if ((idx < 0) | (idx >= self.net.n)).any():
            raise ValueError(f"record index out of range [0, {self.net.n})")
        return idx

    def _build(self, record_spikes, record_v, key, k_override, block, use_bands):
        net, inp = self.net, self.inputs
        n, h = net.n, net.resolution
        dtype = jnp.float64 if self.x64 else jnp.float32
        self.dtype = dtype
        gens = inp.spike_generators
        for kind, items in (("spike generator", gens), ("poisson drive", inp.poisson), ("dc input", inp.dc)):
            for i, g in enumerate(items):
                _check_targets(g.targets, n, f"{kind} {i}")
        # Merge neuron->neuron synapses; the window size m is the smallest delay (capped).
        epre, ecol, ew, ed, _ = _merge(net.pre.astype(np.int64), net.post.astype(np.int64), net.weight,
                                       net.delay.astype(np.int64), n, n_src=n)
        m = int(min(_MAX_BLOCK, ed.min(initial=_MAX_BLOCK))) if block is None else int(block)
        if ed.size and m > ed.min():
            raise ValueError(f"block = {m} steps exceeds the smallest neuron->neuron delay {ed.min()} steps")
        m = max(m, 1)
        # Bands: runs of consecutive sources mapped one-to-one onto consecutive columns with one delay
        # (a multiple of m), e.g. PFN->IN, IN->PFN, IN autapses: delivered as one 2-D slice-add per window.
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
        self.perm, self.inv = perm, inv
        cls_int = cls_ext[perm]  # bucket class of each internal neuron (-1: no bucketed synapses)
        self.band_info = [{"sources": b_[1], "delay": b_[2]} for b_ in bands]
        keep = ~band_mask
        chan = ecol[keep] >= n
        g_pre = [np.full(g.targets.shape, n + i, np.int64) for i, g in enumerate(gens)]
        pre = np.concatenate([inv[epre[keep]]] + g_pre)
        post = np.concatenate([inv[ecol[keep] - chan * n]] + [inv[g.targets] for g in gens]).astype(np.int64)
        w = np.concatenate([ew[keep]] + [g.weights for g in gens])
        d = np.concatenate([ed[keep]] + [g.delays for g in gens]).astype(np.int64)
        n_src = n + len(gens)
        pre, col, w, d, deg = _merge(pre, post, w, d, n, n_src=n_src)
        max_d = int(max(d.max(initial=1), max([b_[2] for b_ in bands], default=1)))
        R = m * (-(-(max_d + 2 * m) // m))  # a multiple of m: a window's slots are contiguous
        C = 2 * n + 1
        item = np.dtype(np.float64 if self.x64 else np.float32).itemsize
        need = (R * C + R * sum(b_[1] for b_ in bands)) * item
        if need > self.memory_budget:
            raise ValueError(f"the ring buffer would need {need / 2**30:.1f} GiB (longest delay {max_d * h:g} ms = "
                             f"{max_d} steps x {C} columns), over the memory budget of {self.memory_budget / 2**30:.1f} "
                             "GiB (Simulator(memory_budget_gb=...) or $CPGJAX_MEMORY_BUDGET_GB); shorten the delays")
        trash = C - 1
        order = np.lexsort((col, d, pre))
        pre, col, w, d = pre[order], col[order], w[order], d[order]
        starts = np.concatenate([[0], np.cumsum(deg)])
        classes = np.where(deg > 0, np.ceil(np.log2(np.maximum(deg, 1))).astype(int), -1)
        classes[:n] = np.where(deg[:n] > 0, np.maximum(cls_int, classes[:n]), -1)
        buckets, Ks, rows, slices, onces = [], [], [], [], []
        ref_int = ref_steps_of(net.params.t_ref, h)[perm]
        self.bucket_info = []
        groups = []
        for c in sorted(set(classes[:n][classes[:n] >= 0].tolist())):
            groups.append((c, np.nonzero(classes[:n] == c)[0], True))
        for c in sorted(set(classes[n:][classes[n:] >= 0].tolist())):
            groups.append((c, n + np.nonzero(classes[n:] == c)[0], False))
        for c, srcs, contiguous in groups:
            D = int(deg[srcs].max())
            B = max(1, _BLOCK_ELEMS // D)  # sources per block: a block's rows are ~_BLOCK_ELEMS scatter entries
            nblk = -(-srcs.size // B)
            off = np.full((nblk + 1, B, D), trash, np.int64)
            ww = np.zeros((nblk + 1, B, D), np.float64)
            for r, s_ in enumerate(srcs):
                a_, b_ = starts[s_], starts[s_ + 1]
                off[r // B, r % B, : b_ - a_] = d[a_:b_] * C + col[a_:b_]
                ww[r // B, r % B, : b_ - a_] = w[a_:b_]
            # a source spikes at most once per window when its refractory time is >= m - 1 steps
            once = bool(contiguous and (ref_int[srcs] >= m - 1).all())
            kind = "neurons" if contiguous else "generators"
            K = int(k_override.get((kind, c), k_override.get(c, _default_k(nblk if once else m * nblk, B * D, m))))
            onces.append(once)
            if contiguous:
                assert (np.diff(srcs) == 1).all()
                slices.append((int(srcs[0]), int(srcs[-1]) + 1, B))
                src_arr = jnp.zeros(0, jnp.int32)
            else:  # generator columns of the (m, G + 1) raster; G is an always-zero padding column
                slices.append(None)
                src_pad = np.full(nblk * B, len(gens), np.int64)
                src_pad[: srcs.size] = srcs - n
                src_arr = jnp.asarray(src_pad, jnp.int32)
            buckets.append(Bucket(src_arr, jnp.asarray(off.reshape(nblk + 1, B * D), jnp.int32),
                                  jnp.asarray(ww.reshape(nblk + 1, B * D), dtype)))
            Ks.append(K)
            rows.append(int(nblk))
            self.bucket_info.append({"class": c, "sources": int(srcs.size), "degree": D, "block": B,
                                     "blocks": int(nblk), "K": K, "generators": not contiguous,
                                     "once_per_window": once})
        pois_off, pois_w, pois_gen = [], [], []
        for i, p in enumerate(inp.poisson):
            if p.delays.size and (p.delays != p.delays[0]).any():
                raise ValueError(f"poisson drive {i}: all its connections must share one delay")
            c = inv[p.targets] + np.where(p.weights <= 0, n, 0)
            pois_off.append(c)
            pois_w.append(p.weights)
            pois_gen.append(np.full(p.targets.shape, i))
        dc_col, dc_gen = [], []
        for i, dc in enumerate(inp.dc):
            dc_col.append(inv[dc.targets])
            dc_gen.append(np.full(dc.targets.shape, i))
        cat = lambda xs, dt: jnp.asarray(np.concatenate(xs) if xs else np.zeros(0), dt)  # noqa: E731
        rec_all = isinstance(record_spikes, str) and record_spikes == "all"
        rec_s = np.arange(n, dtype=np.int32) if rec_all else self._idx(record_spikes)
        self.rec_spike_ids = perm[rec_s] if rec_all else rec_s  # user ids, in the order recorded
        rec_s_int = rec_s if rec_all else inv[rec_s]
        self.rec_v_ids = self._idx(record_v)
        iparams = type(net.params)(*[np.asarray(f)[perm] for f in net.params])
        prop = propagators(iparams, h)
        self.dev = DeviceNet(
            prop=cast_propagators(prop, dtype),
            E_L=jnp.asarray(iparams.E_L, dtype),
            buckets=tuple(buckets),
            bands=tuple(jnp.asarray(b_[4], dtype) for b_ in bands),
            pois_off=cat(pois_off, jnp.int32),
            pois_w=cat(pois_w, dtype),
            pois_gen=cat(pois_gen, jnp.int32),
            dc_col=cat(dc_col, jnp.int32),
            dc_gen=cat(dc_gen, jnp.int32),
            rec_spikes=jnp.asarray(rec_s_int, jnp.int32),
            rec_v=jnp.asarray(inv[self.rec_v_ids], jnp.int32),
        )
        self.static = Static(block=m, n=n, n_gen=len(gens), ring_rows=R, cols=C, K=tuple(Ks),
                             bucket_rows=tuple(rows), bucket_slices=tuple(slices),
                             bucket_once=tuple(onces), bands=tuple((b_[0], b_[1], b_[2], b_[3]) for b_ in bands), resolution=h, n_pois_gen=len(inp.poisson),
                             n_dc_gen=len(inp.dc), record_all_spikes=rec_all)
        self.memory_bytes = int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(self.dev))
                                + (R * C + R * sum(b_[1] for b_ in bands)) * np.dtype(dtype).itemsize)
        # generator events sorted by emission step (stamp - 1); stamps <= 0 are never emitted (NEST).
        ev_step, ev_gen = [], []
        for i, g in enumerate(gens):
            s = g.stamps[g.stamps >= 1]
            ev_step.append(s - 1)
            ev_gen.append(np.full(s.shape, i))
        self._ev_step = np.concatenate(ev_step).astype(np.int64) if ev_step else np.zeros(0, np.int64)
        self._ev_gen = np.concatenate(ev_gen).astype(np.int64) if ev_gen else np.zeros(0, np.int64)
        o = np.argsort(self._ev_step, kind="stable")
        self._ev_step, self._ev_gen = self._ev_step[o], self._ev_gen[o]
        key = jax.random.key(0) if key is None else key
        self.carry = Carry(
            lif=lif_init(iparams, dtype),
            ring=jnp.zeros(R * C, dtype),
            rows=jnp.zeros((m, C), dtype),
            band_rings=tuple(jnp.zeros((R, b_[1]), dtype) for b_ in bands),
            t=jnp.asarray(0, jnp.int32),
            maxcount=jnp.zeros(len(buckets), jnp.int32),
            key=key,
        )
        self.retries = 0
        self._primed = False
        self._ragged = False  # a run ended inside a window: the state is past its end

    def capacities(self) -> dict:
        """Per-bucket capacities reached so far, as ``k_override`` for a new simulator of the same network
        (it then compiles the same program as this one, and never needs a retry where this one did not)."""
        return {("generators" if bi["generators"] else "neurons", bi["class"]): bi["K"] for bi in self.bucket_info}

    # ------------------------------------------------------------------ per-chunk host inputs
    @property
    def t_ms(self) -> float:
        """Simulated time so far (ms)."""
        return int(self.carry.t) * self.static.resolution

    def set_generator_spikes(self, index: int, times_ms, *, replace: bool = True) -> None:
        """Replace the future spikes of spike generator ``index`` (in ``inputs.spike_generators`` order) by
        ``times_ms`` (on the grid), for a live change of a drive between :meth:`run` calls.

        Spikes already handed to the engine cannot change: those emitted before the end of the next window
        (``t_ms + block * h``). ``times_ms`` must all lie at or after that; earlier spikes of the generator
        are kept; later ones are dropped first (``replace=False``: kept, the new spikes are added).
        """
        self.inputs.horizon_ms = None  # the drive is now set by hand: no horizon to warn about
        if not 0 <= index < self.static.n_gen:
            raise ValueError(f"spike generator index {index} out of range [0, {self.static.n_gen})")
        h, m = self.static.resolution, self.static.block
        first = int(self.carry.t) + (m if self._primed else 0)  # first emission step still open
        stamps = times_to_stamps(times_ms, h, where="times_ms")
        steps = stamps[stamps >= 1] - 1
        if steps.size and steps.min() < first:
            raise ValueError(f"spike at {(steps.min() + 1) * h:.1f} ms is already delivered: live changes can "
                             f"only add spikes from {(first + 1) * h:.1f} ms on")
        keep = ~((self._ev_gen == index) & (self._ev_step >= first)) if replace else \
            np.ones(self._ev_step.shape, bool)
        ev_step = np.concatenate([self._ev_step[keep], steps.astype(np.int64)])
        ev_gen = np.concatenate([self._ev_gen[keep], np.full(steps.size, index, np.int64)])
        o = np.argsort(ev_step, kind="stable")
        self._ev_step, self._ev_gen = ev_step[o], ev_gen[o]

    def _gen_raster(self, t0: int, L: int) -> np.ndarray:
        """Spike-generator events emitted in steps ``t0 .. t0+L-1``: counts ``(L, G)``."""
        gen = np.zeros((L, self.static.n_gen), np.float64)
        a, b = np.searchsorted(self._ev_step, [t0, t0 + L])
        np.add.at(gen, (self._ev_step[a:b] - t0, self._ev_gen[a:b]), 1.0)
        return gen

    def _chunk_xs(self, t0: int, L: int):
        """Per-window inputs of steps ``t0 .. t0+L-1`` (``L`` a multiple of ``m``), each ``(L/m, m, ...)``.

        Generator events are those of the *next* window. Poisson rates and DC amplitudes are given for the
        step in which the input arrives: a drive of delay ``d`` arriving in step ``n`` was emitted in step
        ``n - d`` at the rate in force then (none before step ``d``); DC arrives with a delay of one step.
        """
        st, h, m = self.static, self.static.resolution, self.static.block
        gen = self._gen_raster(t0 + m, L)
        n_arr = np.arange(t0, t0 + L)
        cols = []
        for p in self.inputs.poisson:
            dly = int(p.delays[0]) if p.delays.size else 1
            emit = n_arr - dly
            r = p.schedule.per_step(L, h, t0 - dly)
            cols.append(np.where(emit >= 0, r, 0.0))
        pois = np.stack(cols, 1) if cols else np.zeros((L, 0))
        t_emit = (n_arr - 1) * h
        dc = np.stack([np.where((n_arr >= 1) & (t_emit >= c.start) & (t_emit < c.stop), c.amplitude, 0.0)
                       for c in self.inputs.dc], 1) if st.n_dc_gen else np.zeros((L, 0))
        dt = np.dtype(self.dtype)  # host arrays: jit transfers them (a jnp conversion per array cost ~0.2 ms)
        sh = lambda x: np.ascontiguousarray(x.reshape((L // m, m) + x.shape[1:]), dt)  # noqa: E731
        return (sh(gen), sh(pois), sh(dc))

    # ------------------------------------------------------------------ compiled chunk
    def _fn(self, L: int, static: Static):
        k = (L, static)
        if k not in _CHUNK_FNS:  # shared by simulators of the same static shape: one compilation each
            _CHUNK_FNS[k] = jax.jit(_make_chunk(static))
        return _CHUNK_FNS[k]

    def _prime(self):
        m = self.static.block
        gen0 = jnp.asarray(self._gen_raster(0, m), self.dtype)
        if self.static not in _PRIME_FNS:
            _PRIME_FNS[self.static] = jax.jit(_make_prime(self.static))
        self.carry = _PRIME_FNS[self.static](self.dev, self.carry, gen0)
        self._primed = True

    def run(self, t_ms: float, *, progress: bool = False) -> SimResult:
        """Advance by ``t_ms`` (a whole number of steps) and return what was recorded in that span.
        ``progress``: a tqdm bar over the simulated time (it also behaves in a redirected log).

        The engine advances in windows of ``m`` steps; a span that is not a multiple of ``m`` is simulated
        to the end of its last window and its records cut at ``t_ms``; such a run must be the last one.
        """
        h, m = self.static.resolution, self.static.block
        if not is_finite(t_ms):
            raise ValueError(f"t_sim = {t_ms!r}: expected a finite number of ms")
        n_steps = int(round(t_ms / h))
        limit = 2**31 - 1 - 2 * self.static.block  # the step counter is int32
        if n_steps > 0 and int(self.carry.t) + n_steps > limit:
            raise ValueError(f"t_sim = {t_ms:g} ms is {n_steps:,} steps; the engine counts steps in int32 and a run "
                             f"may reach {limit:,} steps in all ({limit * h / 1000:,.0f} s at {h} ms)")
        n_v = len(self.rec_v_ids)
        item = 8 if self.x64 else 4
        if n_v and n_steps * n_v * item > self.memory_budget:
            raise ValueError(f"recording V_m of {n_v} neurons for {t_ms:g} ms would need "
                             f"{n_steps * n_v * item / 2**30:.1f} GiB, over the memory budget of "
                             f"{self.memory_budget / 2**30:.1f} GiB; record fewer neurons or run in shorter spans")
        hz = self.inputs.horizon_ms
        if hz is not None and (self.t_ms + t_ms) > hz + 1e-9:
            warnings.warn(f"the inputs were built for {hz:g} ms and this run goes to {self.t_ms + t_ms:g} ms: their "
                          f"regular drive ends at {hz:g} ms (build them for the whole run, e.g. cpg.inputs(t_sim))",
                          stacklevel=2)
        if n_steps < 0 or abs(n_steps * h - t_ms) > 1e-6 * max(1.0, t_ms):
            raise ValueError(f"t_sim = {t_ms} ms must be a non-negative multiple of the resolution {h} ms")
        if self._ragged:
            raise RuntimeError("the previous run ended inside a window of "
                               f"{m} steps; continue only from runs that are multiples of {m * h} ms")
        t_start = int(self.carry.t)
        total = -(-n_steps // m) * m
        chunk = max(m, (self.chunk_steps // m) * m)
        sp_steps, sp_ids, vs = [], [], []
        from tqdm.auto import tqdm

        bar = tqdm(total=round(total * h), unit="ms", desc="simulating", disable=not progress, mininterval=1.0)
        with jax.enable_x64(self.x64), bar:
            if not self._primed:
                self._prime()
            done = 0
            while done < total:
                L = min(chunk, total - done)
                xs = self._chunk_xs(t_start + done, L)
                while True:
                    start = self.carry._replace(maxcount=np.zeros(self.carry.maxcount.shape, np.int32))
                    carry, (spk, v) = self._fn(L, self.static)(self.dev, start, xs)
                    mc = np.asarray(carry.maxcount)
                    over = mc > np.asarray(self.static.K)
                    if not over.any():
                        break
                    self.retries += 1
                    K = tuple(int(min(m * r, max(2 * k, c)))
                              for k, c, r in zip(self.static.K, mc, self.static.bucket_rows))
                    self.static = dataclasses.replace(self.static, K=K)
                    for bi, kk in zip(self.bucket_info, K):
                        bi["K"] = kk
                self.carry = carry
                keep = min(L, n_steps - done)
                spk = np.asarray(spk)[:keep]
                if self.static.record_all_spikes:  # packed bits: unpack only the nonzero bytes (spikes are sparse)
                    tt, bb = np.nonzero(spk)
                    bits = np.unpackbits(spk[tt, bb][:, None], axis=1).astype(bool)  # (k, 8), MSB first
                    r, c = np.nonzero(bits)
                    tt, ii = tt[r], bb[r] * 8 + c
                else:
                    tt, ii = np.nonzero(spk)
                sp_steps.append(tt + t_start + done)
                sp_ids.append(self.rec_spike_ids[ii])
                if self.rec_v_ids.size:
                    vs.append(np.asarray(v)[:keep])
                done += L
                bar.update(round(done * h) - bar.n)
        self._ragged = total != n_steps
        steps = np.concatenate(sp_steps) if sp_steps else np.zeros(0, np.int64)
        ids = np.concatenate(sp_ids) if sp_ids else np.zeros(0, np.int64)
        o = np.lexsort((ids, steps))
        v = np.concatenate(vs) if vs else np.zeros((n_steps, 0))
        return SimResult(
            senders=ids[o].astype(np.int64),
            times=stamp_ms(steps[o] + 1, h),
            v=v,
            v_times=stamp_ms(np.arange(t_start, t_start + n_steps) + 1, h),
            v_ids=self.rec_v_ids.copy(),
            t_sim=t_ms,
            n_neurons=self.net.n,
            resolution=h,
            populations=dict(self.net.populations),
        )


def _tiers(K: int, n: int) -> list[int]:
    """Capacities of the delivery branches: small ones for the common sparse windows, then ``K``."""
    if K >= n:  # dense: one branch over everything
        return [n]
    return sorted({k for k in (16,) if k < K} | {K})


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


def _switch_by_count(ring, cnt, tiers, make_branch):
    """The smallest tier holding ``cnt`` items (identity when ``cnt == 0``), as nested two-way conds: the
    work of a window follows its activity, not the bucket's worst-case capacity. (A many-way
    ``lax.switch`` here makes XLA copy the ring.)"""
    def level(i):
        if i == len(tiers) - 1:
            return make_branch(tiers[i])
        return lambda r: lax.cond(cnt <= tiers[i], make_branch(tiers[i]), level(i + 1), r)
    return lax.cond(cnt > 0, level(0), lambda r: r, ring)


def _deliver(ring, act, b: Bucket, K: int, nblk: int, first_step, st: Static, once: bool = False):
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


def _bucket_act(mult, b: Bucket, nblk: int, sl, dtype):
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


def _deliver_generators(ring, gen, dev: DeviceNet, st: Static, first_step, counts):
    """Deliver spike-generator events emitted in steps ``first_step + j`` (``gen``: ``(m, G)`` counts)."""
    if not st.n_gen:
        return ring
    dtype = ring.dtype
    m = gen.shape[0]
    mult = jnp.concatenate([gen, jnp.zeros((m, 1), dtype)], axis=1)  # (m, G + 1)
    for i, (b, K, nblk, sl) in enumerate(zip(dev.buckets, st.K, st.bucket_rows, st.bucket_slices)):
        if sl is None:
            ring, c = _deliver(ring, _bucket_act(mult, b, nblk, sl, dtype), b, K, nblk, first_step, st)
            counts[i] = c
    return ring


def _make_prime(st: Static):
    """Before the first window: deliver the first window's generator spikes, read its rows."""
    m, R, C = st.block, st.ring_rows, st.cols

    def prime(dev: DeviceNet, carry: Carry, gen0):
        counts = [jnp.int32(0)] * len(st.K)
        ring = _deliver_generators(carry.ring, gen0, dev, st, carry.t, counts)
        rows = lax.dynamic_slice(ring, ((carry.t % R) * C,), (m * C,)).reshape(m, C)
        return carry._replace(ring=ring, rows=rows)

    return prime


def _make_chunk(st: Static):
    """A chunk: ``lax.scan`` over windows of ``m = st.block`` steps (``m`` <= the smallest neuron->neuron delay).

    No spike emitted inside a window reaches a neuron inside the same window, so the window's arrivals are
    read up front (``rows``, carried from the previous window), its ``m`` LIF steps run in an inner scan,
    and then all its spikes are delivered at once; spike-generator events are delivered one window ahead.
    The ring only ever sees a chain of writes followed by one read per window, so XLA updates it in place.
    """
    N, R, C, m = st.n, st.ring_rows, st.cols, st.block
    h = st.resolution

    def chunk(dev: DeviceNet, carry: Carry, xs):
        dtype = carry.ring.dtype

        def inner(c, x):
            lif, key = c
            row, pois_rate, dc_amp, t = x
            w_ex, w_in = row[:N], row[N: 2 * N]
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
                extra = jnp.zeros((2 * N,), dtype).at[dev.pois_off].add(count * dev.pois_w)
                w_ex, w_in = w_ex + extra[:N], w_in + extra[N:]
            if st.n_dc_gen:
                i0 = i0 + jnp.zeros((N,), dtype).at[dev.dc_col].add(dc_amp[dev.dc_gen])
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
                    ring, counts[i] = _deliver(ring, _bucket_act(mult, b, nblk, sl, dtype), b, K, nblk, t, st, once)
            ring = _deliver_generators(ring, gen_next, dev, st, t + m, counts)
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

    return chunk


def run_network(net: Network, inputs: Inputs | None, t_sim: float, **kwargs) -> SimResult:
    """Build a :class:`Simulator` and run it for ``t_sim`` ms: a :class:`SimResult`. Keyword arguments as for
    ``Simulator``. (:func:`cpgjax.interop.simulate` is the other entry: NEST-named dictionaries in, NEST's
    spike-recorder dictionary out.)"""
    return Simulator(net, inputs, **kwargs).run(t_sim)
