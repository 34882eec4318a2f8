"""The batch trainer: ``B`` targets trained at once, the batch axis under ``jax.vmap``.

Data flow (docs/design.md, "Training: where the work goes"): the upstream (NPG + PFN + IN) of the CPG is
simulated once (:func:`cpgjax.learn.upstream.simulate_upstream`) for every network instance and tonic rate trained on (one
instance shared by every target by default; ``prepare(..., instance_seeds=...)`` gives each target the CPG
of its own seed, and each target's motor layer then reads its instance's PFN arrivals); each epoch is one CPG cycle of
that run, in turn, on which every target's motor pool is simulated (:func:`cpgjax.learn.motor.run_span`) and the
rule's change (ReSuMe by default, :func:`cpgjax.learn.resume.delta`; any :class:`cpgjax.learn.rule.Rule`) is passed
through an optax optimiser: one target's epoch is :func:`cpgjax.learn.step.step`, vmapped over a bucket here
(:func:`bucket_epoch`) and compiled once per program structure (:func:`epoch_fn`). Pools of different sizes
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

import functools
import os
from typing import NamedTuple

import numpy as np

import jax
import jax.numpy as jnp

from .config import RULES, TrainConfig, train_config_from_dict  # noqa: F401 (the trainer's public names)
from .layout import (Problem, _bucket_arrays, _constrain, _pads, _place, _sharding,  # noqa: F401
                     prepare)
from .step import Hyper, Span, Static, Target, TargetState, init_target, make_hyper, make_static, step
from .resume import block_plan, row_events
from .upstream import CycleInputs

__all__ = ["TrainConfig", "train_config_from_dict", "RULES", "Problem", "prepare", "TrainState", "BucketState",
           "static_of", "init_state", "bucket_epoch", "epoch_fn", "Trainer", "FitResult", "fit", "support_of", "SUPPORT_MAX"]


#: training state of one bucket: :class:`~cpgjax.learn.step.TargetState` with a leading batch axis ``b`` on every
#: field (``W`` ``(b, n_pfn, M)``, motor fields ``(b, M)`` or ``(b, 2, M)``)
BucketState = TargetState


class TrainState(NamedTuple):
    epoch: int
    buckets: tuple  # of BucketState
    history: dict  # name -> list per epoch (host)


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


def bucket_epoch(static: Static, hyper: Hyper, s: TargetState, inputs: CycleInputs, ev_plan, c, pfn_sign, desired, dok,
                 mask, pad, inst, e, seed, i, time_scale, row_ev=None, support=None):
    """One epoch of one bucket: :func:`cpgjax.learn.step.step` vmapped over its ``b`` targets.

    ``s``: the bucket's batched state; ``inputs``: every instance's spans (fields ``(K, spans, ...)``), ``ev_plan``
    their rule's block plans ``(K, spans, n_groups, n_active)`` (:func:`cpgjax.learn.resume.block_plan`), ``c`` the
    span index; ``pfn_sign`` ``(K, n_pfn)``; ``desired``/``dok`` ``(b, M, D)``, ``mask`` ``(b, M)``, ``pad`` ``(b,)``,
    ``inst`` ``(b,)`` each target's instance; ``e`` the epoch, ``seed`` the training seed and ``i`` the bucket (the
    weight noise's keys); ``time_scale`` ``(spans,)``; ``row_ev`` None or each row's arrivals ``(K, spans, n_pfn + 1,
    S)`` (:func:`cpgjax.learn.resume.row_events`) and ``support`` None or the rows that may change ``(b, K_s, M)``
    (:func:`support_of`). Returns ``(state, stats)``, batched."""
    b = s.W.shape[0]
    keys = jax.random.split(jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), i), e), b)
    shared = pfn_sign.shape[0] == 1  # one instance: its inputs broadcast; else each target gathers its instance's
    k = 0 if shared else inst
    span = Span(*[x[k, c] for x in (inputs.chunk_rows, inputs.chunk_offs, inputs.n_steps, inputs.ev_time,
                                    inputs.ev_rows)], pfn_sign[k], time_scale[c], ev_plan[k, c],
                None if row_ev is None else row_ev[k, c])
    ax = None if shared else 0
    span_axes = Span(ax, ax, ax, ax, ax, ax, None, ax, ax)
    one = lambda st, sp, tg, key: step(static, hyper, st, sp, tg, key, e)  # noqa: E731
    new, stats = jax.vmap(one, in_axes=(0, span_axes, 0, 0))(s, span, Target(desired, dok, mask, pad, support), keys)
    return _constrain(new, b), _constrain(stats, b)


@functools.lru_cache(maxsize=None)
def epoch_fn():
    """The jitted :func:`bucket_epoch`, one per process: ``static`` is its static argument and the state is donated,
    so problems of the same structure and shapes (a sweep over :class:`~cpgjax.learn.step.Hyper`) share one
    compilation. On XLA:CPU the motor pool's step loop compiles as one kernel per device (cpgjax.sim.xla_cpu; the
    batch is split over the devices, one per core)."""
    return jax.jit(bucket_epoch, static_argnums=(0,), donate_argnums=(2,))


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
            self.ev_plan = jax.device_put(jnp.asarray(block_plan(p.inputs.ev_rows, p.pfn_sign.shape[1])), rsh)
            self.time_scale = jax.device_put(jnp.asarray(p.time_scale, fdt), rsh)
            for i in range(len(p.buckets)):
                times, ok, mask, _, inst = _bucket_arrays(p, i)
                self._bucket_dev.append(tuple(jax.device_put(jnp.asarray(x), bsh) for x in (
                    times.astype(fdt), ok, mask, _pads(p.buckets[i]), inst)))
        self.state = state or init_state(p, self.hyper)
        #: with ``support_only``, the rows each target's weights may change at (:func:`support_of`) per bucket, and
        #: each row's arrivals: the rule then works on those synapses alone (None: the dense path)
        self.support = tuple(support_of(np.asarray(b.W)) if tc.support_only else None for b in self.state.buckets)
        self.row_ev = None
        if any(x is not None for x in self.support):
            self.row_ev = jax.device_put(jnp.asarray(row_events(p.inputs.ev_rows, p.pfn_sign.shape[1])), rsh)
            self.support = tuple(None if x is None else jax.device_put(jnp.asarray(x), bsh) for x in self.support)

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
                s, stats = fn(self.static, self.hyper, self.state.buckets[i], self.inputs, self.ev_plan, jnp.int32(c),
                              self.pfn_sign, *bd, jnp.int32(e), jnp.int32(tc.seed), jnp.int32(i), self.time_scale,
                              self.row_ev if self.support[i] is not None else None, self.support[i])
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


#: the most weight rows per neuron that :func:`support_of` gathers (more: the dense path, which is then cheaper)
SUPPORT_MAX = 32


def support_of(W) -> np.ndarray | None:
    """The nonzero weight rows of each target's neurons (host): ``W`` ``(b, n_pfn, M)`` -> int32 ``(b, K, M)``, per
    column its nonzero rows in order, padded with ``n_pfn``; ``K`` the most any column has (at least 1). None when
    ``K`` exceeds :data:`SUPPORT_MAX`."""
    W = np.asarray(W)
    b, n_pfn, M = W.shape
    K = max(1, int(np.count_nonzero(W, axis=1).max(initial=0)))
    if K > SUPPORT_MAX:  # decided before listing the nonzeros: drawn weights are dense
        return None
    t, r, m = np.nonzero(W)
    order = np.lexsort((r, m, t))  # by target, column, then row
    t, r, m = t[order], r[order], m[order]
    key = t * M + m
    rank = np.arange(key.size) - np.searchsorted(key, key, side="left")
    out = np.full((b, K, M), n_pfn, np.int32)
    out[t, rank, m] = r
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
