"""The fixed-step simulation engine, host layer: :class:`Simulator` advances a plan in compiled chunks.

Time axis convention: time-major everywhere (``(T, ...)``), step ``n`` covers ``(n h, (n+1) h]`` and a
spike emitted in step ``n`` carries NEST's stamp ``(n+1) h``.

Where the work lives:

* :mod:`cpgjax.sim.plan` (host): the network and inputs -> device arrays, static sizes and the initial state
  (merged synapses, internal numbering, out-degree buckets, Poisson/DC tables, recording, propagators);
* :mod:`cpgjax.sim.chunk` (device): the jitted window loop, ``m`` LIF steps then one delivery per window;
* :mod:`cpgjax.sim.delivery` (device): the scatter kernels that write a window's spikes into the ring buffer;
* here: per-chunk host inputs (generator events, Poisson rates, DC), the capacity retry, and the
  unpacking of recorded spikes into a :class:`SimResult`.

Time advances in windows of ``m`` steps, ``m`` = the smallest neuron->neuron delay (at most 20): no spike
emitted inside a window reaches a neuron inside it. So each window reads its ``m`` rows of the ring once
(at the end of the previous window, after every write: reading and writing the ring within one step made
XLA copy all of it every step), runs its ``m`` LIF steps in a rolled inner scan, then delivers all its
spikes bucket by bucket. Spike-generator events are known ahead: each chunk scatters all of its generator
arrivals into one table first, and each window adds the next window's rows of it to the rows it carries
(before, generators were delivered window by window like neurons; see benchmarks/README.md for what that
cost). ``bands=True`` also delivers long one-to-one projections as slice-adds (exact; not faster on XLA:CPU
here, so off by default).

If more sources spike in one window than a bucket's capacity ``K``, the chunk is re-run from its saved
start state with ``K`` doubled: results are always exact; ``K`` only trades speed.

Exactness: in float64 mode the update is NEST's arithmetic (``neuron.lif_step``); merged multapses and
scatter order change the summation order of simultaneous arrivals (differences ~1e-16 relative).
"""
from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

import jax

from . import chunk as chunk_mod
from .inputs import Inputs, times_to_stamps
from .network import Network
from .neuron import propagators
from .plan import make_plan, memory_budget
from ..util.values import is_finite, is_int

__all__ = ["GEN_TABLE_BYTES", "SimResult", "Simulator", "memory_budget", "run_network", "stamp_ms", "stamps_of"]

#: at most this many bytes for a chunk's table of spike-generator arrivals (steps x columns); it bounds the
#: chunk length of networks with spike generators (1k neurons, float32: 4,000 steps)
GEN_TABLE_BYTES = 16 * 2**20
_GEN_EVENTS_DENSE = 2**16  # scatter entries of a generator table sized for a spike in every step (live drives)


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


class Simulator:
    """Compiles a network and its inputs, then advances them in chunks (state kept between ``run`` calls).

    Args:
      net: the network.
      inputs: external inputs (or None).
      record_spikes: "all", None, or population names / an index array.
      record_v: None, population names or neuron indices whose V_m is traced each step.
      x64: float64 mode (NEST arithmetic); float32 otherwise.
      key: PRNG key, required when ``inputs`` has Poisson drives.
      chunk_steps: steps per compiled ``lax.scan`` call (at most; with spike generators, also at most what
        keeps the chunk's generator table, ``steps x (its columns)``, within :data:`GEN_TABLE_BYTES`).
      k_override: initial bucket capacities, keyed by ``(kind, degree class)`` (see :meth:`capacities`) or by
        degree class alone; they only trade speed (overflow re-runs a chunk with more).
      block: steps per window (default: the smallest neuron->neuron delay, at most 20).
      bands: deliver long one-to-one projections as slice-adds (exact; not faster on XLA:CPU here).
      merge_channels: one synaptic channel instead of two (:func:`cpgjax.sim.neuron.lif_step_merged`); None (the
        default): in float32 where every neuron has ``tau_syn_ex == tau_syn_in``; never in float64 (NEST's
        arithmetic). ``self.static.merged`` says which ran.
      one_kernel: a window loop without scatters, which XLA:CPU compiles as one kernel (:mod:`cpgjax.sim.xla_cpu`;
        the same arithmetic, float64 spikes identical); None (the default): on the CPU when this process has
        one-kernel loops. ``self.static.one_kernel`` says which ran.
    """

    def __init__(self, net: Network, inputs: Inputs | None = None, *, record_spikes="all", record_v=None,
                 x64: bool = False, key=None, chunk_steps: int = 5000, k_override: dict | None = None,
                 block: int | None = None, bands: bool = False, memory_budget_gb: float | None = None,
                 merge_channels: bool | None = None, one_kernel: bool | None = None):
        net.validate()
        self.net = net
        self.inputs = inputs or Inputs()
        for name, v in (("x64", x64), ("bands", bands), ("merge_channels", merge_channels), ("one_kernel", one_kernel)):
            if not isinstance(v, (bool, np.bool_)) and not (name in ("merge_channels", "one_kernel") and v is None):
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
                p = make_plan(net, self.inputs, record_spikes=record_spikes, record_v=record_v, x64=self.x64, key=key,
                              k_override=k_override, block=block, use_bands=bands, budget=self.memory_budget,
                              propagators=propagators, merge_channels=merge_channels, one_kernel=one_kernel)
        except KeyError as e:  # an unknown population name in record_spikes / record_v
            raise ValueError(f"Simulator: record_spikes / record_v: {e.args[0]}") from None
        self.dev, self.static, self.carry, self.dtype = p.dev, p.static, p.carry, p.dtype
        self.perm, self.inv = p.perm, p.inv
        self.rec_spike_ids, self.rec_v_ids = p.rec_spike_ids, p.rec_v_ids
        self._ev_step, self._ev_gen = p.ev_step, p.ev_gen
        self._gen_table, self._gen_row, self._gen_max_delay = p.gen_table, p.gen_row, p.gen_max_delay
        self._gen_cap = [0] * len(p.gen_info)  # events per generator table and chunk the program was built for
        self.bucket_info, self.gen_info, self.band_info = p.bucket_info, p.gen_info, p.band_info
        self.memory_bytes = p.memory_bytes
        item = 8 if self.x64 else 4
        self._chunk_max = self.chunk_steps
        if self.static.n_gen:
            m = self.static.block
            self._chunk_max = max(m, min(self.chunk_steps, GEN_TABLE_BYTES // (self.static.gen_width * item)) // m * m)
        #: bytes of the generator table a chunk allocates (0 without spike generators); not in memory_bytes,
        #: which counts what lives for the whole run
        self.gen_table_bytes = self._chunk_max * self.static.gen_width * item if self.static.n_gen else 0
        self.retries = 0
        self._primed = not self.static.n_gen  # the first window's generator arrivals are in carry.rows
        self._ragged = False  # a run ended inside a window: the state is past its end

    def capacities(self) -> dict:
        """Per-bucket capacities reached so far, as ``k_override`` for a new simulator of the same network
        (it then compiles the same program as this one, and never needs a retry where this one did not)."""
        return {("neurons", bi["class"]): bi["K"] for bi in self.bucket_info}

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

    def _gen_slice(self, t0: int, L: int):
        """The generator events a chunk of steps ``t0 .. t0+L-1`` needs: those emitted from ``t0 -
        gen_max_delay`` on (earlier ones arrive before ``t0``); ``(step - t0, generator, table)``."""
        a, b = np.searchsorted(self._ev_step, [t0 - self._gen_max_delay, t0 + L])
        gen = self._ev_gen[a:b]
        return self._ev_step[a:b] - t0, gen, self._gen_table[gen]

    def _size_gen_caps(self, tab) -> None:
        """Grow the event capacity of each generator table to hold the events of a :meth:`_gen_slice` (``tab``:
        their tables): a power of two with room for twice the busiest chunk so far, or for a spike of every
        generator in every step where that is at most ``_GEN_EVENTS_DENSE`` scatter entries (a live drive that
        speeds up then does not recompile). A new capacity recompiles the chunk."""
        counts = np.bincount(tab[tab >= 0], minlength=len(self._gen_cap))
        for i, (gt, k) in enumerate(zip(self.dev.gen_tables, counts)):
            k = int(k)
            if k <= self._gen_cap[i]:
                continue
            cap = max(16, 1 << (2 * k - 1).bit_length())
            bound = (gt.off.shape[0] - 1) * (self._chunk_max + self._gen_max_delay)  # one spike per step each
            if bound * gt.off.shape[1] <= _GEN_EVENTS_DENSE and bound >= k:
                cap = max(cap, 1 << (bound - 1).bit_length())
            self._gen_cap[i] = cap

    def _gen_events(self, events):
        """A :meth:`_gen_slice` per generator table as ``(row, step - t0)`` int32, padded to the table's
        capacity (grown here if needed; padding: the table's last row, an all-zero one)."""
        step, gen, tab = events
        self._size_gen_caps(tab)
        out = []
        for i, gt in enumerate(self.dev.gen_tables):
            sel = tab == i
            k = int(sel.sum())
            row = np.full(self._gen_cap[i], gt.off.shape[0] - 1, np.int32)
            rel = np.zeros(self._gen_cap[i], np.int32)
            row[:k], rel[:k] = self._gen_row[gen[sel]], step[sel]
            out.append((row, rel))
        return tuple(out)

    def _chunk_xs(self, t0: int, L: int):
        """Per-window inputs of steps ``t0 .. t0+L-1`` (``L`` a multiple of ``m``), each ``(L/m, m, ...)``:
        Poisson rates and DC amplitudes.

        They are given for the step in which the input arrives: a drive of delay ``d`` arriving in step ``n``
        was emitted in step ``n - d`` at the rate in force then (none before step ``d``); DC arrives with a
        delay of one step.
        """
        st, h, m = self.static, self.static.resolution, self.static.block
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
        return (sh(pois), sh(dc))

    # ------------------------------------------------------------------ compiled chunk
    def _fits(self, carry) -> bool:
        """Whether no bucket overflowed its capacity in ``carry``'s span; if one did, the capacities grow (the
        span is then re-run from its saved start: results never depend on the capacities)."""
        mc = np.asarray(carry.maxcount)
        if not (mc > np.asarray(self.static.K)).any():
            return True
        self.retries += 1
        m = self.static.block
        K = tuple(int(min(m * r, max(2 * k, c))) for k, c, r in zip(self.static.K, mc, self.static.bucket_rows))
        self.static = dataclasses.replace(self.static, K=K)
        for bi, kk in zip(self.bucket_info, K):
            bi["K"] = kk
        return False

    def _check_span(self, t_ms: float) -> int:
        """The steps of a run of ``t_ms``; refused when it is not a whole number of steps, passes the int32 step
        counter, would record more V_m than the memory budget, or follows a run that ended inside a window."""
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
                          stacklevel=3)
        if n_steps < 0 or abs(n_steps * h - t_ms) > 1e-6 * max(1.0, t_ms):
            raise ValueError(f"t_sim = {t_ms} ms must be a non-negative multiple of the resolution {h} ms")
        if self._ragged:
            raise RuntimeError("the previous run ended inside a window of "
                               f"{m} steps; continue only from runs that are multiples of {m * h} ms")
        return n_steps

    def _spikes_of(self, spk, keep: int):
        """``(steps within the chunk, user ids)`` of a chunk's recorded spikes (its first ``keep`` steps)."""
        spk = np.asarray(spk)[:keep]
        if self.static.record_all_spikes:  # packed bits: unpack only the nonzero bytes (spikes are sparse)
            tt, bb = np.nonzero(spk)
            bits = np.unpackbits(spk[tt, bb][:, None], axis=1).astype(bool)  # (k, 8), MSB first
            r, c = np.nonzero(bits)
            tt, ii = tt[r], bb[r] * 8 + c
        else:
            tt, ii = np.nonzero(spk)
        return tt, self.rec_spike_ids[ii]

    def _run_chunk(self, xs, gen_ev):
        """One chunk from the current state, re-run with larger bucket capacities until every window fit."""
        while True:
            start = self.carry._replace(maxcount=np.zeros(self.carry.maxcount.shape, np.int32))
            carry, out = chunk_mod.chunk(self.static, self.dev, start, xs, gen_ev)
            if self._fits(carry):
                return carry, out

    def run(self, t_ms: float, *, progress: bool = False) -> SimResult:
        """Advance by ``t_ms`` (a whole number of steps) and return what was recorded in that span.
        ``progress``: a tqdm bar over the simulated time (it also behaves in a redirected log).

        The engine advances in windows of ``m`` steps; a span that is not a multiple of ``m`` is simulated
        to the end of its last window and its records cut at ``t_ms``; such a run must be the last one.
        """
        from tqdm.auto import tqdm

        h, m = self.static.resolution, self.static.block
        n_steps = self._check_span(t_ms)
        t_start = int(self.carry.t)
        total = -(-n_steps // m) * m
        chunk = max(m, (self._chunk_max // m) * m)
        sp_steps, sp_ids, vs = [], [], []
        bar = tqdm(total=round(total * h), unit="ms", desc="simulating", disable=not progress, mininterval=1.0)
        with jax.enable_x64(self.x64), bar:
            if not self._primed:
                first = self._gen_events(self._gen_slice(0, m))
                self.carry = chunk_mod.prime(self.static, self.dev, self.carry, first)
                self._primed = True
            # each chunk's generator events (the next window's on, see chunk.chunk), all sliced first so that the
            # tables are sized for the whole run up front: one compilation
            gen_slices = [self._gen_slice(t0 + m, min(chunk, t_start + total - t0))
                          for t0 in range(t_start, t_start + total, chunk)] if self._gen_cap else []
            for events in gen_slices:
                self._size_gen_caps(events[2])
            done = 0
            while done < total:
                L = min(chunk, total - done)
                gen_ev = self._gen_events(gen_slices[done // chunk]) if gen_slices else ()
                self.carry, (spk, v) = self._run_chunk(self._chunk_xs(t_start + done, L), gen_ev)
                keep = min(L, n_steps - done)
                tt, ids = self._spikes_of(spk, keep)
                sp_steps.append(tt + t_start + done)
                sp_ids.append(ids)
                if self.rec_v_ids.size:
                    vs.append(np.asarray(v)[:keep])
                done += L
                bar.update(round(done * h) - bar.n)
        self._ragged = total != n_steps
        steps = np.concatenate(sp_steps) if sp_steps else np.zeros(0, np.int64)
        ids = np.concatenate(sp_ids) if sp_ids else np.zeros(0, np.int64)
        o = np.lexsort((ids, steps))
        return SimResult(
            senders=ids[o].astype(np.int64),
            times=stamp_ms(steps[o] + 1, h),
            v=np.concatenate(vs) if vs else np.zeros((n_steps, 0)),
            v_times=stamp_ms(np.arange(t_start, t_start + n_steps) + 1, h),
            v_ids=self.rec_v_ids.copy(),
            t_sim=t_ms,
            n_neurons=self.net.n,
            resolution=h,
            populations=dict(self.net.populations),
        )



def run_network(net: Network, inputs: Inputs | None, t_sim: float, **kwargs) -> SimResult:
    """Build a :class:`Simulator` and run it for ``t_sim`` ms: a :class:`SimResult`. Keyword arguments as for
    ``Simulator``. (:func:`cpgjax.sim.interop.simulate` is the other entry: NEST-named dictionaries in, NEST's
    spike-recorder dictionary out.)"""
    return Simulator(net, inputs, **kwargs).run(t_sim)
