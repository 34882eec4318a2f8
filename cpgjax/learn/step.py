"""One training epoch of one target, as pure pieces in optax's style.

:func:`step` takes ``(static, hyper, state, span, target, key, epoch)`` and returns the new
:class:`TargetState` and the epoch's :class:`EpochStats`; the trainer (:mod:`cpgjax.learn.train`) vmaps it over a
bucket of targets. What a sweep varies is split from what shapes the program:

- :class:`Static` (hashable, a static argument of the jitted epoch): sizes, dtype, which transforms are on (the
  threshold margin's second run, hold, aim, end guard, weight noise, coding window, neuron freeze), the rule's
  structure and the optimiser's kind. Changing it compiles a new program.
- :class:`Hyper` (a pytree of traced numbers, like ``optax.inject_hyperparams``): learning rate, the rule's
  constants (``tau``, ``a``, ``A``), margin, hold, aim, noise, tolerance. A sweep over them compiles once
  (``tests/test_step.py`` counts the compilations). A transform that is off reads no number.

The gates that keep a weight from changing (hold: a right neuron near its aims; freeze: a neuron right for
``neuron_freeze`` epochs; stop: a target right for ``stop_epochs`` epochs, or a padding entry) are one function,
:func:`gates`.

With a support (``Target.support``, ``(K, M)`` rows per neuron; ``Span.row_ev``, each row's arrivals) the rule's
change, the optimiser and the projection run on those ``K`` synapses per neuron alone (gathered from ``W`` and the
optimiser's per-weight state, put back after): the numbers of the dense path with ``support_only``, at the cost of
``K`` synapses instead of ``n_pfn``.

Time: a span's step ``j`` covers ``(j h, (j+1) h]`` ms from the cycle's time 0; desired and actual times are ms
from time 0. Shapes (one target): ``W`` ``(n_pfn, M)``, motor state fields ``(M,)`` (``(2, M)`` with a margin),
desired times ``(M, D)``, arrivals ``(E,)``.
"""
from __future__ import annotations

import math
from typing import Any, Hashable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from . import motor as motor_mod
from ..cpg.builder import motor_tonic_weights
from .rule import Rule, as_gradient, gather_support, mean_change, support_change, support_sign


class Static(NamedTuple):
    """The structure of the epoch program (hashable; a static argument of ``jax.jit``)."""

    h: float  # ms, the grid
    delay_ms: float  # PFN -> motor delay (the rule's emission times)
    n_pfn: int
    chunk: int  # steps per input chunk
    sub: int  # steps per sub-window
    max_spikes: int  # actual spike times kept per neuron and cycle
    x64: bool
    variants: int  # motor runs per epoch: 2 with a threshold margin (raised, lowered), else 1
    hold: bool
    aim: bool  # a desired spike in a PFN gap is aimed after it (aim_gap_ms)
    guard: bool  # aims no later than end_guard_ms before the cycle's end
    noise: bool
    window: bool  # the targets are a rate code in windows
    neuron_freeze: int | None
    stop_epochs: int
    rule: type  # a :class:`~cpgjax.learn.rule.Rule`
    rule_static: Hashable
    tonic_gain: float  # the tonic input's gain onto the motor pool (0: no such input)
    optimizer: str  # "sgd" or "adam"
    lr_decay_epochs: float | None
    carry: bool  # motor state carried from cycle to cycle ("carry") or reset ("reset")
    support_only: bool = False  # only nonzero weights change

    @property
    def dtype(self):
        return jnp.float64 if self.x64 else jnp.float32


class Hyper(NamedTuple):
    """The numbers a sweep varies (traced; a transform that is off ignores its number)."""

    learning_rate: Any
    lr_floor: Any  # fraction of learning_rate the decay never falls below
    adam_eps: Any
    tol_ms: Any  # stopping tolerance of the mean spike shift
    margin_mv: Any
    hold_ms: Any
    aim_gap_ms: Any
    aim_lag_ms: Any
    end_guard_ms: Any
    weight_noise: Any
    window_ms: Any
    rule: Any  # the rule's own pytree of numbers (:meth:`Rule.split`)


class TargetState(NamedTuple):
    """Training state of one target (a bucket holds these with a leading batch axis ``b``)."""

    W: jnp.ndarray  # (n_pfn, M)
    opt_state: Any
    motor: Any  # LIFState of (M,) fields ((2, M) with a threshold margin)
    streak: jnp.ndarray  # () int32 consecutive epochs right
    done: jnp.ndarray  # () bool stopped
    done_epoch: jnp.ndarray  # () int32 epoch at which it stopped (-1: not yet)
    n_streak: jnp.ndarray  # (M,) int32 consecutive epochs each neuron was right
    n_frozen: jnp.ndarray  # (M,) bool neurons whose weights no longer change


class Span(NamedTuple):
    """One training span (a CPG cycle) as one target's motor pool hears it."""

    rows: jnp.ndarray  # (n_chunks, ec, r) input rows per chunk (cpgjax.learn.upstream.CycleInputs)
    offs: jnp.ndarray
    n_steps: jnp.ndarray  # () steps in the span
    ev_time: jnp.ndarray  # (E,) arrival times, ms from time 0, sorted
    ev_rows: jnp.ndarray  # (E,) their weight rows (n_pfn: padding or the tonic's row)
    pfn_sign: jnp.ndarray  # (n_pfn,) +1 / -1
    time_scale: jnp.ndarray  # () desired times and windows are multiplied by this (the span's period over the first rate's)
    ev_plan: Any = None  # (n_groups, n_active) the rule's block plan of ev_rows (cpgjax.learn.resume.block_plan), or None
    row_ev: Any = None  # (n_pfn + 1, S) each row's arrivals (cpgjax.learn.resume.row_events): needed with a support


class Target(NamedTuple):
    desired: jnp.ndarray  # (M, D) ms from time 0, at the first tonic rate
    ok: jnp.ndarray  # (M, D) used slots
    mask: jnp.ndarray  # (M,) real neurons (padding columns: False)
    pad: jnp.ndarray  # () a padding entry of the bucket (never trained, never counted)
    support: Any = None  # (K, M) int32 the weight rows that may change per neuron (padding n_pfn), or None: every
    # row. With ``support_only`` the trainer passes the rows nonzero at the start when they are few
    # (cpgjax.learn.train.support_of): the rule's change, the optimiser and the projection then run on those K
    # synapses per neuron alone, the same numbers as the dense path


class EpochStats(NamedTuple):
    """Per target: neurons with the right count, pool size, summed |shift| and matched pairs of the right-count
    neurons, missed and extra spikes (count differences), learned this epoch."""

    right: jnp.ndarray
    neuron_ok: jnp.ndarray  # (M,) right count and the neuron's mean shift within tol
    n: jnp.ndarray
    shift_sum: jnp.ndarray
    pairs: jnp.ndarray
    missed: jnp.ndarray
    extra: jnp.ndarray
    ok: jnp.ndarray


def make_static(tc, cpg_config, n_pfn: int, max_spikes: int) -> Static:
    """The :class:`Static` of a ``TrainConfig`` on a network (``CPGConfig``)."""
    h = cpg_config.resolution
    sub = motor_mod.sub_steps(h)
    rule_static, _ = tc.rule.split()
    return Static(h=float(h), delay_ms=float(cpg_config.delay), n_pfn=int(n_pfn), chunk=sub * tc.chunk_subs, sub=sub,
                  max_spikes=int(max_spikes), x64=bool(tc.x64), variants=tc.variants, hold=tc.hold_ms is not None,
                  aim=tc.aim_gap_ms is not None, guard=tc.end_guard_ms is not None, noise=tc.weight_noise > 0,
                  window=tc.window_ms is not None, neuron_freeze=tc.neuron_freeze, stop_epochs=tc.stop_epochs,
                  rule=type(tc.rule), rule_static=rule_static, tonic_gain=float(cpg_config.motor_tonic_gain),
                  optimizer=tc.optimizer, lr_decay_epochs=tc.lr_decay_epochs, carry=tc.motor_state == "carry",
                  support_only=bool(tc.support_only))


def make_hyper(tc, dtype=None) -> Hyper:
    """The :class:`Hyper` of a ``TrainConfig`` (numbers of the transforms that are off are 0)."""
    dtype = dtype or (jnp.float64 if tc.x64 else jnp.float32)
    num = lambda v: jnp.asarray(0.0 if v is None else v, dtype)  # noqa: E731
    _, rule_hyper = tc.rule.split()
    return Hyper(num(tc.learning_rate), num(tc.lr_floor), num(tc.adam_eps), num(tc.tol_ms), num(tc.margin_mv),
                 num(tc.hold_ms), num(tc.aim_gap_ms), num(tc.aim_lag_ms), num(tc.end_guard_ms), num(tc.weight_noise),
                 num(tc.window_ms), jax.tree_util.tree_map(num, rule_hyper))


def make_optimizer(static: Static, hyper: Hyper) -> optax.GradientTransformation:
    """The optax transformation applied to the negated rule change (``optax.sgd(1.0)``: the plain rule). Its state's
    structure depends on ``static`` only, so the state made with one ``hyper`` serves every other."""
    lr = hyper.learning_rate
    if static.lr_decay_epochs:
        lr = optax.exponential_decay(hyper.learning_rate, transition_steps=static.lr_decay_epochs,
                                     decay_rate=math.exp(-1.0), end_value=hyper.lr_floor * hyper.learning_rate)
    return optax.sgd(lr) if static.optimizer == "sgd" else optax.adam(lr, eps=hyper.adam_eps)


def motor_rest(m: int, dtype, variants: int, b: int | None = None):
    """Motor state at rest for a pool of ``m``: ``(m,)`` fields, ``(variants, m)`` with a margin, and a leading
    batch axis ``b`` if given."""
    st = motor_mod.motor_init(m, dtype)
    shape = ((b,) if b is not None else ()) + ((variants,) if variants > 1 else ())
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, shape + x.shape), st)


def init_target(static: Static, hyper: Hyper, W0) -> TargetState:
    """The state of one target starting from weights ``W0`` ``(n_pfn, M)``."""
    W = jnp.asarray(W0, static.dtype)
    M = W.shape[1]
    return TargetState(W, make_optimizer(static, hyper).init(W), motor_rest(M, static.dtype, static.variants),
                       jnp.zeros((), jnp.int32), jnp.zeros((), bool), jnp.full((), -1, jnp.int32),
                       jnp.zeros(M, jnp.int32), jnp.zeros(M, bool))


def aim_times(desired, ev_time, ev_ok, cycle_ms, gap, lag, guard):
    """The times the rule aims at ``(M, D)``: a desired time whose last arrival (``ev_time``, ``(E,)`` sorted,
    ``ev_ok`` marks real ones) lies more than ``gap`` ms before it moves to the first arrival after it plus
    ``lag`` (None: no move); with ``guard``, no aim lies later than ``cycle_ms - guard``."""
    t = desired
    if gap is not None:
        et = jnp.where(ev_ok, ev_time, jnp.inf)  # padding events sort last already; inf keeps them out
        E = et.shape[0]
        j = jnp.searchsorted(et, t, side="right")  # arrivals at or before t: e < j
        last = jnp.where(j > 0, et[jnp.maximum(j - 1, 0)], -jnp.inf)
        nxt = et[jnp.minimum(j, E - 1)]
        move = (t - last > gap) & jnp.isfinite(nxt) & (j < E)
        t = jnp.where(move, nxt + lag, t)
    if guard is not None:
        t = jnp.minimum(t, cycle_ms - guard)
    return t


def _max_dev(desired, dok, act, aok):
    """Per neuron ``(M,)``: the largest |desired - actual| over the slot-matched pairs (in time order: the
    optimal matching in 1-D when the counts agree)."""
    D = desired.shape[1]
    return jnp.max(jnp.where(dok & aok[:, :D], jnp.abs(desired - act[:, :D]), 0.0), axis=1)


class _Change(NamedTuple):
    dw: jnp.ndarray  # (n_pfn, M) the rule's change (the mean over the margin's runs); (K, M) on a target's support
    motor: Any  # the motor state at the span's end
    right: jnp.ndarray  # (M,) right count (in both runs with a margin)
    diff: jnp.ndarray  # (M,) actual - desired count (raised run's misses, lowered run's extras)
    max_dev: jnp.ndarray  # (M,) largest |aim - actual| of the right neurons' pairs
    act: jnp.ndarray  # (M, L) actual times (the raised run's with a margin)
    aok: jnp.ndarray


def simulate_and_change(static: Static, hyper: Hyper, W, motor, span: Span, target: Target, key) -> _Change:
    """Simulate the span (twice, threshold raised and lowered, with a margin) and the rule's change."""
    dtype = W.dtype
    h = static.h
    desired = target.desired * span.time_scale  # the pattern scaled to this span's period (1 at the first rate)
    dok, mask = target.ok, target.mask
    ev_time = span.ev_time.astype(dtype)
    aim = static.aim or static.guard
    goal = desired if not aim else aim_times(
        desired, ev_time, span.ev_rows < static.n_pfn, (span.n_steps * h).astype(dtype),
        hyper.aim_gap_ms if static.aim else None, hyper.aim_lag_ms, hyper.end_guard_ms if static.guard else None)
    Ws = W * (1.0 + hyper.weight_noise * jax.random.normal(key, W.shape, dtype)) if static.noise else W
    merged = dtype != jnp.float64  # float32: one merged synaptic channel (1.6x faster); float64: the engine's
    tonic_w = motor_tonic_weights(static.tonic_gain, Ws)
    prop = motor_mod.motor_propagators(h, dtype)
    window = hyper.window_ms * span.time_scale if static.window else None

    def run(theta, s):
        return motor_mod.run_span(prop._replace(theta=theta), Ws, s, span.rows, span.offs, span.n_steps,
                                  chunk=static.chunk, sub=static.sub, max_spikes=static.max_spikes, merged=merged,
                                  tonic_w=tonic_w)

    n_d = jnp.sum(dok, axis=1)

    def posts(rec):  # the actual spike times and the aims of one run
        act = (rec.steps * h).astype(dtype)  # span step j: j h ms from time 0 (cpgjax.learn.upstream)
        aok = rec.steps >= 0
        g = goal
        if window is not None:  # on time in its window: aim at the actual spike (stamps in (w W, (w + 1) W])
            a = act[:, : desired.shape[1]]
            win = lambda t: jnp.floor((t - 0.5 * h) / window)  # noqa: E731
            same = (rec.count == n_d)[:, None] & dok & aok[:, : desired.shape[1]] & (win(desired) == win(a))
            g = jnp.where(same, a, goal)
        return act, aok, g

    def rule_change(g, dk, act, aok, count):  # the mean change over the runs stacked on the leading axis
        args = (static.rule_static, hyper.rule, ev_time, span.ev_rows)
        if target.support is None:
            return mean_change(static.rule, *args, static.n_pfn, span.pfn_sign, g, dk, act, aok, count,
                               delay_ms=static.delay_ms, plan=span.ev_plan)
        if span.row_ev is None:
            raise ValueError("a target with a support needs its span's row_ev (cpgjax.learn.resume.row_events)")
        return support_change(static.rule, *args, span.row_ev, target.support, static.n_pfn, span.pfn_sign, g, dk, act,
                              aok, count, delay_ms=static.delay_ms, plan=span.ev_plan)

    if static.variants == 2:
        thetas = prop.theta + jnp.stack([hyper.margin_mv, -hyper.margin_mv]).astype(dtype)
        st_end, rec = jax.vmap(run)(thetas, motor)
        act, aok, g = jax.vmap(posts)(rec)
        dw = rule_change(g, jnp.broadcast_to(dok, g.shape), act, aok, rec.count)
        right = jnp.all((n_d[None] == rec.count) & mask[None], axis=0)
        diff_v = jnp.where(mask[None], rec.count - n_d[None], 0)
        diff = jnp.where(diff_v[0] < 0, diff_v[0], jnp.maximum(diff_v[1], 0))  # raised misses, lowered adds
        max_dev = jnp.max(jax.vmap(lambda gg, a, k: _max_dev(gg, dok, a, k))(g, act, aok), axis=0)
        act, aok = act[0], aok[0]  # the shift is reported from the raised-threshold run
    else:
        st_end, rec = run(prop.theta, motor)
        act, aok, g = posts(rec)
        dw = rule_change(g[None], dok[None], act[None], aok[None], rec.count[None])
        right = (n_d == rec.count) & mask
        diff = jnp.where(mask, rec.count - n_d, 0)
        max_dev = _max_dev(g, dok, act, aok)
    return _Change(dw * mask[None, :], st_end, right, diff, max_dev, act, aok)


def epoch_stats(hyper: Hyper, target: Target, ch: _Change, time_scale) -> EpochStats:
    """The epoch's figures of one target, measured against the desired times themselves (not the aims)."""
    desired = target.desired * time_scale
    dok, mask, right, act = target.ok, target.mask, ch.right, ch.act
    both = dok & ch.aok[:, : dok.shape[1]] & right[:, None]  # equal counts: time order is the optimal matching
    shift = jnp.where(both, jnp.abs(desired - act[:, : desired.shape[1]]), 0.0)  # L >= D
    ssum = jnp.sum(shift)
    pairs = jnp.sum(both)
    n = jnp.sum(mask)
    nr = jnp.sum(right)
    ok = (nr == n) & (ssum <= hyper.tol_ms * jnp.maximum(pairs, 1))
    neuron_ok = right & (jnp.sum(shift, axis=1) <= hyper.tol_ms * jnp.maximum(jnp.sum(both, axis=1), 1))
    return EpochStats(nr, neuron_ok, n, ssum, pairs, jnp.sum(jnp.maximum(-ch.diff, 0)),
                      jnp.sum(jnp.maximum(ch.diff, 0)), ok)


class Gates(NamedTuple):
    held: jnp.ndarray  # (M,) right and within hold_ms of the aims: no change this epoch
    frozen: jnp.ndarray  # (M,) no change: target done or padding, or the neuron frozen before this epoch
    streak: jnp.ndarray
    newly: jnp.ndarray  # () the target stops now
    n_streak: jnp.ndarray
    n_frozen: jnp.ndarray  # (M,) frozen after this epoch
    keep: jnp.ndarray  # (M,) columns that keep the weights they had (stopped or frozen now: right with them)


def gates(static: Static, hyper: Hyper, state: TargetState, target: Target, ch: _Change, stats: EpochStats) -> Gates:
    """Every mask that keeps a weight from changing, in one place: hold, freeze, stop, padding."""
    held = jnp.zeros_like(ch.right) if not static.hold else ch.right & (ch.max_dev <= hyper.hold_ms)
    frozen = (state.done | target.pad) | state.n_frozen
    streak = jnp.where(stats.ok, state.streak + 1, 0)
    newly = (~state.done) & (streak >= static.stop_epochs) & ~target.pad
    n_streak = jnp.where(stats.neuron_ok, state.n_streak + 1, 0)
    n_frozen = state.n_frozen
    if static.neuron_freeze is not None:
        # permanent: releasing a frozen neuron that goes wrong again was tried and made training churn
        # (small test CPG: 60% right at the end instead of 80%)
        n_frozen = n_frozen | (n_streak >= static.neuron_freeze)
    keep = newly | (n_frozen & ~state.n_frozen)
    return Gates(held, frozen, streak, newly, n_streak, n_frozen, keep)


def step(static: Static, hyper: Hyper, state: TargetState, span: Span, target: Target, key, epoch):
    """One epoch of one target: simulate the span, the rule's change through the gates and the optimiser, the
    stopping. Returns ``(state, stats)``."""
    motor = state.motor if static.carry else motor_rest(target.mask.shape[0], state.W.dtype, static.variants)
    ch = simulate_and_change(static, hyper, state.W, motor, span, target, key)
    stats = epoch_stats(hyper, target, ch, span.time_scale)
    g = gates(static, hyper, state, target, ch, stats)
    if target.support is None:
        W, opt_state = _update(static, hyper, state.W, state.opt_state, ch.dw, g, span.pfn_sign, static.support_only)
    else:  # the same update on the support's K synapses per neuron: gathered, updated, put back
        sup = target.support
        cols = jnp.arange(state.W.shape[1])[None, :]
        put = lambda full, part: full.at[sup, cols].set(part, mode="drop")  # noqa: E731  (padding rows dropped)
        dense = lambda x: hasattr(x, "shape") and x.shape == state.W.shape  # noqa: E731  (the optimiser's per-weight state)
        opt_k = jax.tree_util.tree_map(lambda x: gather_support(x, sup) if dense(x) else x, state.opt_state)
        W_k, opt_k = _update(static, hyper, gather_support(state.W, sup), opt_k, ch.dw, g, support_sign(span.pfn_sign, sup),
                             static.support_only)
        W = put(state.W, W_k)
        opt_state = jax.tree_util.tree_map(lambda x, y: put(x, y) if dense(x) else y, state.opt_state, opt_k)
    new = TargetState(W, opt_state, ch.motor, g.streak, state.done | g.newly, jnp.where(g.newly, epoch, state.done_epoch),
                      g.n_streak, g.n_frozen)
    return new, stats


def _update(static: Static, hyper: Hyper, W, opt_state, dw, g: Gates, pfn_sign, support_only: bool):
    """The rule's change ``dw`` through the gates, the optimiser and the rule's projection: ``(W, opt_state)``.
    ``W`` and ``dw`` are ``(n_pfn, M)`` (``pfn_sign`` ``(n_pfn,)``) or a support's ``(K, M)`` (``pfn_sign`` the same
    shape); with ``support_only`` a weight that is 0 neither changes nor leaves 0."""
    dw = jnp.where(g.held[None, :], 0.0, dw)
    dw = jnp.where(g.frozen[None, :], 0.0, dw)
    if support_only:
        dw = jnp.where(W != 0, dw, 0.0)
    updates, opt_state = make_optimizer(static, hyper).update(as_gradient(dw), opt_state, W)
    new = jnp.where(g.frozen[None, :], W, optax.apply_updates(W, updates))
    if support_only:
        new = jnp.where(W != 0, new, 0.0)
    new = static.rule.project(static.rule_static, new, pfn_sign)
    new = jnp.where(g.keep[None, :], W, new)  # a target or neuron that stops now keeps the weights it was right with
    return new, opt_state


__all__ = ["Static", "Hyper", "TargetState", "Span", "Target", "EpochStats", "Gates", "Rule", "make_static",
           "make_hyper", "make_optimizer", "init_target", "motor_rest", "aim_times", "simulate_and_change",
           "epoch_stats", "gates", "step"]
