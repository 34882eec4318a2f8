"""The batch layout of a training run: :func:`prepare` simulates the upstream once per network instance and
tonic rate and lays the targets out in buckets (sorted by pool size, padded to their largest pool and to a
multiple of the device count); :class:`Problem` holds the result; the sharding helpers keep the batch axis
split over every JAX device.

Shapes: per bucket, desired times ``(b, M, D)``, neuron mask ``(b, M)``, weights ``(b, n_pfn, M)``; the training
spans' inputs ``(K, R * train_cycles, ...)`` (K instances, R tonic rates).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

import jax

from . import motor as motor_mod
from . import targets as targets_mod
from ..cpg.builder import CPGConfig, build_cpg, check_instance_seeds
from ..sim.inputs import RateSchedule
from .config import TrainConfig
from .upstream import CycleInputs, Upstream, cycle_inputs, simulate_upstream, upstream_config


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
    start_weights: np.ndarray | None = None  # (B, n_pfn, max n_motor): where each target starts instead of the
    # drawn initial weights (a constructed readout, :func:`cpgjax.learn.readout.constructed_start`); None: drawn
    construction: dict | None = None  # how the constructed readout could aim (``TrainConfig(start="constructed")``)

    @property
    def instance_seeds(self) -> np.ndarray:
        """``(B,)`` the CPGConfig seed of each target's network instance."""
        return self.seeds[self.instance_of]

    @property
    def shared(self) -> bool:
        """One network instance for every target."""
        return self.seeds.size == 1


def prepare(cpg_config: CPGConfig, train_config: TrainConfig, targets: targets_mod.Targets | None = None, *,
            n_random: int = 16, pool_sizes=(5, 250), spikes_per_neuron=(1, 3), target_seed: int = 0,
            upstreams: tuple | None = None, instance_seeds=None) -> Problem:
    """Simulate the upstream once per network instance and tonic rate and lay out the batch. With
    ``targets=None``, ``n_random`` random targets are drawn over the shortest training cycle.

    ``instance_seeds``: None (every target trains on the one instance of ``cpg_config``) or ``(B,)`` integers:
    target b trains on ``cpg_config.replace(seed=instance_seeds[b])`` (each distinct seed's upstream is
    simulated once). ``upstreams``: :attr:`Problem.upstreams` of an earlier call with the same instances (a
    flat per-rate tuple is taken for one instance). With ``train_config.start == "constructed"`` every target
    starts at its constructed readout (:func:`cpgjax.learn.readout.constructed_start`, which then also simulates
    the upstream at each of ``construct_hz``), recorded in :attr:`Problem.construction`."""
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
    problem = Problem(cpg_config, tc, targets, upstreams, inputs, sign, tuple(c.initial_motor_weights for c in cpgs),
                      buckets, m_pad, d_pad, cycle_ms, seeds, instance_of.astype(np.int64), time_scale)
    if tc.start == "constructed":  # every target starts at its constructed readout; the rule tunes only those synapses
        from .readout import constructed_start

        problem, info = constructed_start(problem, calibrate_hz=tc.construct_hz, residual_weight=tc.construct_residual,
                                          tune_latency=True)
        problem = problem._replace(construction=info)
    return problem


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
        W0[j, :, :n] = p.init_weights[inst[j]](int(n)) if p.start_weights is None else p.start_weights[real[j], :, :n]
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
