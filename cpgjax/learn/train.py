"""The batch ReSuMe trainer: ``B`` targets trained at once, the batch axis under ``jax.vmap``.

Data flow (docs/design.md, "Training: where the work goes"): the upstream (NPG + PFN + IN) of the CPG is
simulated once (:func:`cpgjax.learn.upstream.simulate_upstream`) for every network instance and tonic rate trained on (one
instance shared by every target by default; ``prepare(..., instance_seeds=...)`` gives each target the CPG
of its own seed, and each target's motor layer then reads its instance's PFN arrivals); each epoch is one CPG cycle of
that run, in turn, on which every target's motor pool is simulated (:func:`cpgjax.learn.motor.run_span`) and the
ReSuMe change (:func:`cpgjax.learn.resume.delta`) is passed through an optax optimiser. Pools of different sizes
share a batch: targets are sorted by size into buckets padded to their largest pool (padding neurons get no
input and no update). The motor state is reset at each cycle's time 0 (``motor_state="reset"``) or carried
from the previous cycle (``"carry"``: the epochs then walk through consecutive cycles of the continuous run,
as the authors' NEST sessions did; after the last training cycle it wraps to the first).

A target stops (its weights freeze) once it was right in ``learned_epochs`` consecutive epochs: every neuron
had the desired spike count and the mean spike shift was within ``tol_ms``. Whether it is *learned* is then
decided in the full network (:func:`cpgjax.learn.evaluate.evaluate`), not here.

Shapes: ``W`` ``(B, n_pfn, M)`` per bucket; motor state fields ``(B, M)``; the batch axis is sharded over every
JAX device (``jax.sharding``), padded to a multiple of the device count.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

import jax
import jax.numpy as jnp

from . import motor as motor_mod
from . import resume as resume_mod
from . import targets as targets_mod
from ..sim import xla_cpu
from ..cpg.builder import CPGConfig, build_cpg, check_instance_seeds
from ..sim.inputs import RateSchedule
from .psd import PSD
from .rule import Rule
from .step import Hyper, Span, Static, Target, TargetState, init_target, make_hyper, make_static, step
from .upstream import CycleInputs, Upstream, cycle_inputs, simulate_upstream, upstream_config
from ..util.values import MAX_RATE_HZ, is_rate


#: the learning rules a configuration may name (:class:`cpgjax.learn.rule.Rule`), by their ``KIND``
RULES = {r.KIND: r for r in (resume_mod.ReSuMe, PSD)}


@dataclass(frozen=True)
class TrainConfig:
    """Everything about training except the network (:class:`~cpgjax.cpg.builder.CPGConfig`) and the targets."""

    rule: Rule = field(default_factory=resume_mod.ReSuMe)  # ReSuMe (the paper's) or any Rule (e.g. PSD)
    optimizer: str = "sgd"  # "sgd" (the plain rule) or "adam" (per-synapse adaptive scaling)
    learning_rate: float = 1.0
    adam_eps: float = 1e-8  # adam's epsilon (pA): >= ~1 keeps the learning window's vanishing tails from being
    # normalised up into full-size steps on every synapse
    lr_decay_epochs: float | None = None  # exponential decay of the learning rate: e-fold every N epochs
    lr_floor: float = 0.0  # the decayed rate never falls below this fraction of learning_rate
    epochs: int = 300
    motor_state: str = "reset"  # or "carry"
    tonic_hz: tuple = (250.0,)  # Hz; several: the epochs alternate between them, and the targets (given in
    # the first rate's cycle) are scaled to each rate's period (Problem.time_scale), as the pattern should be
    train_cycles: int = 8  # cycles of the upstream run trained on (after the first, the start-up cycle)
    skip_cycles: int = 1
    tol_ms: float = 3.0  # the authors' stopping tolerance
    learned_epochs: int | None = None  # consecutive right epochs to stop a target (None: one full rotation of
    # the training cycles and rates, so that every training cycle was right with the final weights)
    neuron_freeze: int | None = None  # freeze a neuron after this many consecutive right epochs (None: never)
    hold_ms: float | None = None  # a neuron with the right count whose every spike lies within hold_ms of its
    # desired one gets no change that epoch (None: the rule always acts). Without it the window term keeps
    # pulling a spike toward a desired time that no PFN arrival can reach (a gap in the PFN's activity) until
    # the spike vanishes, and the neuron oscillates between 0 and 1 spikes
    weight_noise: float = 0.0  # each epoch simulates with W * (1 + weight_noise * N(0, 1)) (seeded per epoch):
    # the rule then keeps correcting spikes that a small perturbation would lose (robustness margin)
    margin_mv: float = 0.0  # > 0: each epoch simulates every pool twice, with the firing threshold raised and
    # lowered by this much (mV); the change is the mean of the two runs' ReSuMe changes and a neuron counts as
    # right only when it is right in both (a desired spike must survive a higher threshold, a spurious one
    # must stay away under a lower one: neurons no longer sit exactly at their threshold)
    aim_gap_ms: float | None = None  # a desired spike whose last PFN arrival lies more than this before it
    # (a gap in the PFN's activity: no arrival can make a spike there) is aimed at, by the rule and by hold, the
    # first arrival after it plus aim_lag_ms, the earliest time a spike can follow it. The errors and the
    # stopping are still measured against the desired time itself (None: the rule aims at the desired times)
    aim_lag_ms: float = 0.5
    end_guard_ms: float | None = None  # aim no later than this before the cycle's end: a spike that comes out a
    # little late there belongs to the next cycle (wrong count in both). None: no guard
    window_ms: float | None = None  # the targets are a rate code in windows of this length from the cycle's
    # time 0 (:class:`~cpgjax.cpg.coding.PopulationCode`: only the count per window is decoded). A neuron with the
    # right count whose actual spike lies in the same window as its desired one is on time there for the rule
    # and for hold (the rule aims at the actual spike, a zero change); the errors, the stopping and the judge
    # still measure against the desired times. Scaled with the period at other tonic rates. None: off
    max_spikes: int = 8  # actual spike times kept per neuron and cycle (the count is always exact)
    chunk_subs: int = 24  # sub-windows (of refractory + 1 steps) per input chunk
    bucket_size: int = 64  # targets per bucket (sorted by pool size)
    x64: bool = False
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.rule, Rule):
            raise ValueError(f"TrainConfig.rule = {self.rule!r}: expected a learning rule (split, change, project; "
                             f"cpgjax.learn.rule.Rule), e.g. ReSuMe() or PSD()")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"TrainConfig.optimizer = {self.optimizer!r}; expected 'sgd' or 'adam'")
        if self.motor_state not in ("reset", "carry"):
            raise ValueError(f"TrainConfig.motor_state = {self.motor_state!r}; expected 'reset' or 'carry'")
        for name in ("learning_rate", "tol_ms"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"TrainConfig.{name} = {v!r} must be a finite number > 0")
        if self.learned_epochs is not None and not (isinstance(self.learned_epochs, (int, np.integer))
                                                    and self.learned_epochs >= 1):
            raise ValueError(f"TrainConfig.learned_epochs = {self.learned_epochs!r} must be an integer >= 1 or None")
        for name in ("epochs", "train_cycles", "max_spikes", "chunk_subs", "bucket_size"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 1):
                raise ValueError(f"TrainConfig.{name} = {v!r} must be an integer >= 1")
        if not (isinstance(self.skip_cycles, (int, np.integer)) and self.skip_cycles >= 0):
            raise ValueError(f"TrainConfig.skip_cycles = {self.skip_cycles!r} must be an integer >= 0")
        if not isinstance(self.tonic_hz, (tuple, list)):
            raise ValueError(f"TrainConfig.tonic_hz = {self.tonic_hz!r}: expected a tuple of rates in Hz")
        rates = tuple(self.tonic_hz)
        if not rates or any(not is_rate(r) for r in rates):
            raise ValueError(f"TrainConfig.tonic_hz = {self.tonic_hz!r}: each must be in (0, {MAX_RATE_HZ:g}] Hz")
        if self.neuron_freeze is not None and not (isinstance(self.neuron_freeze, (int, np.integer)) and
                                                   self.neuron_freeze >= 1):
            raise ValueError(f"TrainConfig.neuron_freeze = {self.neuron_freeze!r} must be an integer >= 1 or None")
        if not (isinstance(self.weight_noise, (int, float)) and 0 <= self.weight_noise < 1):
            raise ValueError(f"TrainConfig.weight_noise = {self.weight_noise!r} must be in [0, 1)")
        if not (isinstance(self.margin_mv, (int, float)) and math.isfinite(self.margin_mv) and
                0 <= self.margin_mv < 5):
            raise ValueError(f"TrainConfig.margin_mv = {self.margin_mv!r} must be in [0, 5) mV")
        if self.hold_ms is not None and not (isinstance(self.hold_ms, (int, float)) and 0 <= self.hold_ms < 100):
            raise ValueError(f"TrainConfig.hold_ms = {self.hold_ms!r} must be in [0, 100) ms or None")
        for name in ("aim_gap_ms", "end_guard_ms"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v < 100):
                raise ValueError(f"TrainConfig.{name} = {v!r} must be in [0, 100) ms or None")
        if not (isinstance(self.aim_lag_ms, (int, float)) and math.isfinite(self.aim_lag_ms) and
                0 <= self.aim_lag_ms < 20):
            raise ValueError(f"TrainConfig.aim_lag_ms = {self.aim_lag_ms!r} must be in [0, 20) ms")
        if self.window_ms is not None and not (isinstance(self.window_ms, (int, float)) and
                                               math.isfinite(self.window_ms) and 0 < self.window_ms <= 1000):
            raise ValueError(f"TrainConfig.window_ms = {self.window_ms!r} must be in (0, 1000] ms or None")
        if self.lr_decay_epochs is not None and not self.lr_decay_epochs > 0:
            raise ValueError(f"TrainConfig.lr_decay_epochs = {self.lr_decay_epochs} must be > 0 or None")

    def replace(self, **kw) -> "TrainConfig":
        return dataclasses.replace(self, **kw)

    @property
    def variants(self) -> int:
        """Motor runs per target and epoch: 2 with a threshold margin (raised, lowered), else 1."""
        return 2 if self.margin_mv > 0 else 1

    @property
    def stop_epochs(self) -> int:
        """Consecutive right epochs that stop a target (``learned_epochs``, default one full rotation)."""
        return self.learned_epochs or len(tuple(self.tonic_hz)) * self.train_cycles


class Problem(NamedTuple):
    """The host-side data of a training run (everything but the trained state).

    Network instances: target b trains on the CPG of ``cpg_config.replace(seed=instance_seeds[b])``; the
    ``K`` distinct seeds (``seeds``, sorted) are the instances, ``instance_of[b]`` indexes them. One shared
    instance (the default) is ``K = 1`` with ``cpg_config.seed``.
    """

    cpg_config: CPGConfig
    train_config: TrainConfig
    targets: targets_mod.Targets
    upstreams: tuple  # per instance: per tonic rate: Upstream
    inputs: CycleInputs  # fields (K, R * train_cycles, ...): per instance, the cycle spans, rate-major
    pfn_sign: np.ndarray  # (K, n_pfn) +1 / -1 per instance
    init_weights: tuple  # per instance: n -> (n_pfn, n) initial weights, those build_cpg gives a pool of n neurons
    buckets: tuple  # per bucket: int64 array of target indices (sorted by pool size; a repeated last entry pads)
    m_pad: tuple  # per bucket: padded pool size
    d_pad: int
    cycle_ms: float  # shortest training cycle at the first tonic rate, over every instance (targets lie inside it)
    seeds: np.ndarray  # (K,) the distinct seeds
    instance_of: np.ndarray  # (B,) index into seeds
    time_scale: np.ndarray  # (R * train_cycles,) desired times are multiplied by this in each training span:
    # the shortest cycle at that span's rate over the one at the first rate (1 at the first rate); a pattern is
    # learned time-normalised, compressed with the period as the paper's Fig. 4 shows

    @property
    def instance_seeds(self) -> np.ndarray:
        """``(B,)`` the CPGConfig seed of each target's network instance."""
        return self.seeds[self.instance_of]

    @property
    def shared(self) -> bool:
        """One network instance for every target."""
        return self.seeds.size == 1


#: training state of one bucket: :class:`~cpgjax.learn.step.TargetState` with a leading batch axis ``b`` on every
#: field (``W`` ``(b, n_pfn, M)``, motor fields ``(b, M)`` or ``(b, 2, M)``)
BucketState = TargetState


class TrainState(NamedTuple):
    epoch: int
    buckets: tuple  # of BucketState
    history: dict  # name -> list per epoch (host)


def train_config_from_dict(d: dict, where: str = "train_config") -> "TrainConfig":
    """A :class:`TrainConfig` from its dict (``config_io.config_to_dict``); CheckpointError naming ``where``
    for a field that does not fit."""
    from .config_io import CheckpointError, dataclass_from_dict

    def rule(v):
        v = dict(v)
        kind = v.pop("kind", "resume")  # configurations written before the rule was named are ReSuMe's
        if kind not in RULES:
            raise CheckpointError(f"{where}.rule: unknown kind {kind!r}; known: {sorted(RULES)}")
        return dataclass_from_dict(RULES[kind], v, f"{where}.rule")

    if "tonic_rates" in d:  # the field's name before the tonic rate had one name across the API
        d = {("tonic_hz" if k == "tonic_rates" else k): v for k, v in d.items()}
    return dataclass_from_dict(TrainConfig, d, where, {"rule": rule})



def prepare(cpg_config: CPGConfig, train_config: TrainConfig, targets: targets_mod.Targets | None = None, *,
            n_random: int = 16, pool_sizes=(5, 250), spikes_per_neuron=(1, 3), target_seed: int = 0,
            upstreams: tuple | None = None, instance_seeds=None) -> Problem:
    """Simulate the upstream once per network instance and tonic rate and lay out the batch. With
    ``targets=None``, ``n_random`` random targets are drawn over the shortest training cycle.

    ``instance_seeds``: None (every target trains on the one instance of ``cpg_config``) or ``(B,)`` integers:
    target b trains on ``cpg_config.replace(seed=instance_seeds[b])`` (each distinct seed's upstream is
    simulated once). ``upstreams``: :attr:`Problem.upstreams` of an earlier call with the same instances (a
    flat per-rate tuple is taken for one instance)."""
    tc = train_config
    h = cpg_config.resolution
    seeds_b = check_instance_seeds(instance_seeds, targets.n_targets if targets is not None else n_random,
                                   cpg_config.seed)
    seeds, instance_of = np.unique(seeds_b, return_inverse=True)
    cfgs = [cpg_config.replace(seed=int(s)) for s in seeds]
    R = len(tuple(tc.tonic_hz))
    if upstreams is None:
        ups = []
        for cfg_k in cfgs:
            per_rate = []
            for rate in tc.tonic_hz:
                t_sim = cpg_config.run_ms(tc.skip_cycles + tc.train_cycles + 2, rate)
                per_rate.append(simulate_upstream(cfg_k, t_sim, tonic=RateSchedule.constant(rate), x64=tc.x64))
            ups.append(tuple(per_rate))
        upstreams = tuple(ups)
    else:
        upstreams = tuple(upstreams)
        if upstreams and isinstance(upstreams[0], Upstream):
            upstreams = (upstreams,)
        if len(upstreams) != seeds.size or any(len(u) != R for u in upstreams):
            raise ValueError(f"upstreams: expected {seeds.size} instance(s) x {R} tonic rate(s), got "
                             f"{len(upstreams)} x {[len(u) for u in upstreams]}")
    for k, per_rate in enumerate(upstreams):
        for rate, up in zip(tc.tonic_hz, per_rate):
            if up.n_cycles < tc.skip_cycles + tc.train_cycles:
                raise ValueError(f"at {rate} Hz the CPG (seed {int(seeds[k])}) made {up.n_cycles} complete cycles; "
                                 f"training needs {tc.skip_cycles + tc.train_cycles} (is the rhythm running at this rate?)")
    sub = motor_mod.sub_steps(h)
    chunk = sub * tc.chunk_subs
    cyc = np.arange(tc.skip_cycles, tc.skip_cycles + tc.train_cycles)
    flat = [up for per_rate in upstreams for up in per_rate]
    lens = np.array([[up.cycle_steps()[cyc] for up in per_rate] for per_rate in upstreams])  # (K, R, C) steps
    nch = int(-(-lens.max() // chunk))
    tonic = cpg_config.motor_tonic_gain > 0  # the tonic's arrivals reach the motor layer
    parts = [cycle_inputs(up, cyc, chunk=chunk, n_chunks=nch, tonic=tonic) for up in flat]
    ec = max(p.chunk_rows.shape[2] for p in parts)
    ep = max(p.ev_rows.shape[1] for p in parts)
    parts = [cycle_inputs(up, cyc, chunk=chunk, n_chunks=nch, ec=ec, e_pad=ep, tonic=tonic) for up in flat]
    K = seeds.size
    inputs = CycleInputs(*[np.stack([np.concatenate([getattr(p, f) for p in parts[k * R:(k + 1) * R]])
                                     for k in range(K)]) for f in CycleInputs._fields])
    shortest = lens.min(axis=(0, 2))  # (R,) the shortest training cycle per rate, over every instance
    cycle_ms = float(shortest[0] * h)  # targets are given in the first rate's cycle
    time_scale = np.repeat(shortest / shortest[0], tc.train_cycles)
    if targets is None:
        targets = targets_mod.random_targets(n_random, cycle_ms, seed=target_seed, pool_sizes=pool_sizes,
                                             spikes_per_neuron=spikes_per_neuron, resolution=h)
    targets = targets_mod.validate(targets, cycle_ms=cycle_ms)
    n_max = int(targets.n_motor.max())
    cpgs = [build_cpg(upstream_config(c)) for c in cfgs]  # no motor pool: signs and the initial draw need none
    order = np.argsort(targets.n_motor, kind="stable")
    n_dev = jax.device_count()
    bs = max(n_dev, -(-tc.bucket_size // n_dev) * n_dev)
    # each bucket padded to a multiple of the device count by repeating its last target (marked as padding)
    buckets = tuple(_pad_batch(order[i: i + bs], -(-min(bs, order.size - i) // n_dev) * n_dev)
                    for i in range(0, order.size, bs))
    m_pad = tuple(int(targets.n_motor[b].max()) for b in buckets)
    counts = np.zeros((targets.n_targets, n_max), np.int64)
    np.add.at(counts, (targets.target, targets.neuron), 1)
    d_pad = max(1, int(counts.max(initial=0)))
    sign = np.stack([np.where(c.pfn_inhibitory, -1, 1).astype(np.int32) for c in cpgs])
    return Problem(cpg_config, tc, targets, upstreams, inputs, sign, tuple(c.initial_motor_weights for c in cpgs),
                   buckets, m_pad, d_pad, cycle_ms, seeds, instance_of.astype(np.int64), time_scale)


def _pad_batch(x, n):
    """Pad the leading (batch) axis to ``n`` by repeating the last entry (padding targets are marked done)."""
    if x.shape[0] == n:
        return x
    return np.concatenate([x, np.repeat(x[-1:], n - x.shape[0], axis=0)])


def _pads(idx) -> np.ndarray:
    """Which entries of a bucket's index array are padding (repeats of its last target)."""
    pad = np.zeros(idx.size, bool)
    first = int(np.argmax(idx == idx[-1]))
    pad[first + 1:] = True
    return pad


def _bucket_arrays(p: Problem, i: int):
    """Host arrays of bucket ``i``: desired times/ok ``(b, M, D)``, neuron mask ``(b, M)``, initial W, instance
    index ``(b,)``; padding entries (repeats of the last target, see :func:`_pads`) copy its arrays."""
    idx = p.buckets[i]
    real = idx[~_pads(idx)]
    M = p.m_pad[i]
    sub = p.targets.select(real)
    times, ok, _ = targets_mod.padded(sub, M, p.d_pad)
    mask = np.arange(M)[None, :] < sub.n_motor[:, None]
    inst = p.instance_of[real]
    W0 = np.zeros((real.size, p.pfn_sign.shape[1], M))
    for j, n in enumerate(sub.n_motor):  # each target starts where build_cpg starts a pool of its size
        W0[j, :, :n] = p.init_weights[inst[j]](int(n))
    return tuple(_pad_batch(x, idx.size) for x in (times, ok, mask, W0, inst.astype(np.int32)))


def _sharding():
    """(batch sharding, replicated) over every device; on one device both are the replicated layout (JAX
    reports a batch-split output there as replicated, and a mismatch would recompile)."""
    devs = np.array(jax.devices())
    mesh = jax.sharding.Mesh(devs, ("batch",))
    rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    if devs.size == 1:
        return rep, rep
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")), rep


def _constrain(tree, b: int):
    """Pin every leaf with the batch axis (leading size ``b``) to the batch sharding, the rest replicated: the
    state keeps one layout from epoch to epoch (one compilation, the batch stays split over the devices)."""
    bsh, rsh = _sharding()
    return jax.tree_util.tree_map(
        lambda x: jax.lax.with_sharding_constraint(x, bsh if x.ndim and x.shape[0] == b else rsh), tree)


def _place(tree, b: int):
    bsh, rsh = _sharding()
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, bsh if x.ndim and x.shape[0] == b else rsh), tree)


def static_of(p: Problem) -> Static:
    """The program structure of ``p``'s epochs (:class:`~cpgjax.learn.step.Static`)."""
    tc = p.train_config
    return make_static(tc, p.cpg_config, p.pfn_sign.shape[1], max(tc.max_spikes, p.d_pad))


def init_state(p: Problem, hyper: Hyper | None = None) -> TrainState:
    """Initial weights (the CPG's random ones, columns of padding neurons 0), optimiser and motor state."""
    tc = p.train_config
    static = static_of(p)
    with jax.enable_x64(tc.x64):
        hyper = make_hyper(tc) if hyper is None else hyper
        out = []
        for i in range(len(p.buckets)):
            _, _, _, W0, _ = _bucket_arrays(p, i)
            st = jax.vmap(lambda w: init_target(static, hyper, w))(jnp.asarray(W0, static.dtype))
            out.append(_place(st, W0.shape[0]))
    return TrainState(0, tuple(out), {})


def bucket_epoch(static: Static, hyper: Hyper, s: TargetState, inputs: CycleInputs, c, pfn_sign, desired, dok, mask,
                 pad, inst, e, seed, i, time_scale):
    """One epoch of one bucket: :func:`cpgjax.learn.step.step` vmapped over its ``b`` targets.

    ``s``: the bucket's batched state; ``inputs``: every instance's spans (fields ``(K, spans, ...)``), ``c`` the
    span index; ``pfn_sign`` ``(K, n_pfn)``; ``desired``/``dok`` ``(b, M, D)``, ``mask`` ``(b, M)``, ``pad`` ``(b,)``,
    ``inst`` ``(b,)`` each target's instance; ``e`` the epoch, ``seed`` the training seed and ``i`` the bucket (the
    weight noise's keys); ``time_scale`` ``(spans,)``. Returns ``(state, stats)``, batched."""
    b = s.W.shape[0]
    keys = jax.random.split(jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), i), e), b)
    shared = pfn_sign.shape[0] == 1  # one instance: its inputs broadcast; else each target gathers its instance's
    k = 0 if shared else inst
    span = Span(*[x[k, c] for x in (inputs.chunk_rows, inputs.chunk_offs, inputs.n_steps, inputs.ev_time,
                                    inputs.ev_rows)], pfn_sign[k], time_scale[c])
    ax = None if shared else 0
    span_axes = Span(ax, ax, ax, ax, ax, ax, None)
    one = lambda st, sp, tg, key: step(static, hyper, st, sp, tg, key, e)  # noqa: E731
    new, stats = jax.vmap(one, in_axes=(0, span_axes, 0, 0))(s, span, Target(desired, dok, mask, pad), keys)
    return _constrain(new, b), _constrain(stats, b)


@functools.lru_cache(maxsize=None)
def epoch_fn():
    """The jitted :func:`bucket_epoch`, one per process: ``static`` is its static argument and the state is donated,
    so problems of the same structure and shapes (a sweep over :class:`~cpgjax.learn.step.Hyper`) share one
    compilation. Its loops stay on XLA's thread pool: batched, each step's ops are large enough to gain from both
    cores (hoisted into one kernel, cpgjax.sim.xla_cpu, 64 targets trained 1.3x slower on 2 cores)."""
    return jax.jit(bucket_epoch, static_argnums=(0,), donate_argnums=(2,),
                   compiler_options=xla_cpu.THREADED if jax.default_backend() == "cpu" else None)


class Trainer:
    """Host loop around the jitted epochs: progress bar, history, checkpoints, Ctrl-C.

    ``Trainer(problem).step()`` trains every bucket one epoch, in lockstep; :func:`fit` loops over it.
    """

    def __init__(self, problem: Problem, state: TrainState | None = None, hyper: Hyper | None = None):
        p = problem
        self.p = p
        tc = p.train_config
        bsh, rsh = _sharding()
        self._bucket_dev = []
        self.static = static_of(p)
        fdt = np.float64 if tc.x64 else np.float32
        with jax.enable_x64(tc.x64):
            #: the traced numbers (:class:`~cpgjax.learn.step.Hyper`); another value of them reuses the compiled epoch
            self.hyper = jax.device_put(make_hyper(tc) if hyper is None else hyper, rsh)
            self.inputs = CycleInputs(*[jax.device_put(jnp.asarray(x), rsh) for x in (
                p.inputs.chunk_rows, p.inputs.chunk_offs, p.inputs.n_steps, p.inputs.ev_rows,
                p.inputs.ev_time.astype(fdt))])
            self.pfn_sign = jax.device_put(jnp.asarray(p.pfn_sign), rsh)
            self.time_scale = jax.device_put(jnp.asarray(p.time_scale, fdt), rsh)
            for i in range(len(p.buckets)):
                times, ok, mask, _, inst = _bucket_arrays(p, i)
                self._bucket_dev.append(tuple(jax.device_put(jnp.asarray(x), bsh) for x in (
                    times.astype(fdt), ok, mask, _pads(p.buckets[i]), inst)))
        self.state = state or init_state(p, self.hyper)

    def cycle_of(self, epoch: int) -> int:
        """Index into the training spans for an epoch: rates alternate, cycles advance in order."""
        tc = self.p.train_config
        R = len(tc.tonic_hz)
        return (epoch % R) * tc.train_cycles + (epoch // R) % tc.train_cycles

    def step(self) -> dict:
        """One epoch for every bucket; returns the epoch's aggregate figures (host floats)."""
        tc = self.p.train_config
        e = self.state.epoch
        c = self.cycle_of(e)
        agg = {"frozen": 0, "right": 0, "n": 0, "shift_sum": 0.0, "pairs": 0, "missed": 0, "extra": 0, "ok": 0}
        new = []
        with jax.enable_x64(tc.x64):
            fn = epoch_fn()
            for i, bd in enumerate(self._bucket_dev):
                s, stats = fn(self.static, self.hyper, self.state.buckets[i], self.inputs, jnp.int32(c), self.pfn_sign,
                              *bd, jnp.int32(e), jnp.int32(tc.seed), jnp.int32(i), self.time_scale)
                new.append(s)
                real = ~_pads(self.p.buckets[i])
                for k in agg:
                    src = s.n_frozen if k == "frozen" else getattr(stats, k)
                    agg[k] += float(np.sum(np.asarray(src)[real]))
        B = self.p.targets.n_targets
        done = sum(int(np.sum(np.asarray(s.done)[~_pads(idx)])) for s, idx in zip(new, self.p.buckets))
        rec = {"epoch": e, "cycle": c, "share_neurons_right": agg["right"] / max(agg["n"], 1),
               "mean_shift_ms": agg["shift_sum"] / max(agg["pairs"], 1), "missed": agg["missed"],
               "extra": agg["extra"], "share_right_this_epoch": agg["ok"] / B, "share_stopped": done / B,
               "share_neurons_frozen": agg["frozen"] / max(agg["n"], 1)}
        hist = self.state.history
        for k, v in rec.items():
            hist.setdefault(k, []).append(v)
        self.state = TrainState(e + 1, tuple(new), hist)
        return rec

    @property
    def all_done(self) -> bool:
        return all(bool(np.all(np.asarray(s.done))) for s in self.state.buckets)

    def weights(self, dtype=np.float32) -> np.ndarray:
        """Trained weights ``(B, n_pfn, max n_motor)`` in the targets' order (columns past a pool: 0). float32 is
        the export format; pass ``np.float64`` after float64 training (a neuron trained to sit at its threshold
        can flip on the rounding to float32)."""
        p = self.p
        n_pfn = p.pfn_sign.shape[1]
        out = np.zeros((p.targets.n_targets, n_pfn, int(p.targets.n_motor.max())), dtype)
        for idx, s in zip(p.buckets, self.state.buckets):
            W = np.asarray(s.W)
            for j, b in enumerate(idx[~_pads(idx)]):
                n = int(p.targets.n_motor[b])
                out[b, :, :n] = W[j, :, :n]
        return out

    def stopped_epochs(self) -> np.ndarray:
        """Epoch at which each target stopped ``(B,)`` (-1: never)."""
        out = np.full(self.p.targets.n_targets, -1, np.int64)
        for idx, s in zip(self.p.buckets, self.state.buckets):
            real = ~_pads(idx)
            out[idx[real]] = np.asarray(s.done_epoch)[real]
        return out


class FitResult(NamedTuple):
    trainer: Trainer
    interrupted: bool  # stopped by Ctrl-C / SIGTERM (a checkpoint was written)
    resumed_from: int | None  # epoch the run resumed from


def fit(problem: Problem, *, out_dir: str | None = None, checkpoint_every: int = 10, resume: bool = False,
        progress: bool = True, stop_after: int | None = None, on_epoch=None, monitor=None) -> FitResult:
    """Train until every target stopped or ``train_config.epochs`` epochs have run.

    ``out_dir``: checkpoints go to ``out_dir/checkpoints`` every ``checkpoint_every`` epochs and at the end;
    ``resume=True`` continues from the newest one (it must belong to the same network, settings and
    targets). Ctrl-C (SIGINT), SIGTERM or SIGHUP finishes the current epoch, writes a checkpoint and returns with
    ``interrupted=True``. ``stop_after``: return after that many epochs of this call (tests). ``on_epoch``:
    called with each epoch's figures, after that epoch's checkpoint (if any) is complete. ``monitor``: called
    with the :class:`Trainer` after each epoch; the dict of host numbers it returns joins that epoch's figures
    and the history (checkpointed with it), e.g. the decoded angle error of a gait (:mod:`cpgjax.tasks.walking`).
    """
    from tqdm.auto import tqdm

    from ..util.signals import deferred
    from .checkpoint import Checkpointer

    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every = {checkpoint_every} must be >= 1")
    tc = problem.train_config
    ck = Checkpointer(os.path.join(out_dir, "checkpoints")) if out_dir else None
    state, resumed = None, None
    if resume:
        if ck is None:
            raise ValueError("resume=True needs out_dir (where the checkpoints are)")
        if ck.latest_epoch() is not None:
            state = ck.restore(problem, lambda: init_state(problem))
            resumed = state.epoch
    tr = Trainer(problem, state)
    bar = tqdm(total=tc.epochs, initial=tr.state.epoch, disable=not progress, unit="epoch", dynamic_ncols=True,
               desc=f"{type(tc.rule).__name__} {problem.targets.n_targets} targets")
    ran = 0
    with deferred() as stop:  # Ctrl-C, SIGTERM, SIGHUP: the epoch finishes, a checkpoint is written
        try:
            while tr.state.epoch < tc.epochs and not tr.all_done and not stop:
                rec = tr.step()
                if monitor is not None:
                    extra = monitor(tr)
                    rec.update(extra)
                    for k, v in extra.items():
                        tr.state.history.setdefault(k, []).append(v)
                ran += 1
                bar.update(1)
                bar.set_postfix(right=f"{rec['share_neurons_right']:.3f}", shift=f"{rec['mean_shift_ms']:.2f}ms",
                                stopped=f"{rec['share_stopped']:.2f}")
                if ck and tr.state.epoch % checkpoint_every == 0:
                    ck.save(problem, tr.state)
                if on_epoch is not None:
                    on_epoch(rec)
                if stop_after is not None and ran >= stop_after:
                    break
            if ck and (ck.latest_epoch() != tr.state.epoch):
                ck.save(problem, tr.state)
        finally:
            bar.close()
    return FitResult(tr, bool(stop), resumed)
