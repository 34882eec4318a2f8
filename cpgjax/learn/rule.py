"""What a learning rule provides to the trainer (:class:`Rule`), and the rule-agnostic pieces (the optax
convention, the sign clip).

A rule is a frozen dataclass of its settings that splits itself into a hashable *structure* (options that
shape the program: which kernel, clipping, discretisation) and a pytree of *numbers* (its constants, traced by
the jitted epoch so that a sweep over them compiles once), and two static functions the trainer calls on one
target: the weight change of one cycle, and the projection applied after each update. ReSuMe
(:class:`cpgjax.learn.resume.ReSuMe`) and PSD (:class:`cpgjax.learn.psd.PSD`) implement it; a new rule is one
module with one such class (``tests/test_rules.py`` trains with each).
"""
from __future__ import annotations

import inspect
from typing import Any, Hashable, Protocol, runtime_checkable

import jax
import jax.numpy as jnp


@runtime_checkable
class Rule(Protocol):
    """The learning-rule protocol.

    ``split()`` -> ``(static, hyper)``: ``static`` hashable (a static argument of ``jax.jit``), ``hyper`` a pytree
    of floats (traced).

    ``change(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok, n_actual,
    *, delay_ms, plan=None)`` -> ``(n_pfn, M)``: the weight change of one cycle for one target. ``ev_time`` ``(E,)`` arrival
    times at the motor pool (ms from the cycle's time 0, sorted; padding a large time) and ``ev_rows`` ``(E,)``
    their weight rows (``n_pfn``: padding); ``pfn_sign`` ``(n_pfn,)`` +1 / -1; ``desired``/``desired_ok``
    ``(M, D)``; ``actual``/``actual_ok`` ``(M, L)``; ``n_actual`` ``(M,)`` every actual spike (may exceed ``L``).

    ``plan`` (optional: a rule whose ``change`` has no such parameter is called without it): None or
    :func:`cpgjax.learn.resume.block_plan` of ``ev_rows`` (a rule built on :func:`~cpgjax.learn.resume.pair_sums`
    passes it on; it changes no number).

    ``project(static, W, pfn_sign)`` -> ``W``: applied after every update, elementwise (identity, or a clip);
    ``pfn_sign`` is ``(n_pfn,)`` per row of ``W``, or of ``W``'s own shape (a support's synapses: the trainer
    projects only those), and a weight 0 stays 0.

    Optional: ``change_mean(...)``, the same arguments with a leading axis ``V`` on ``desired`` ... ``n_actual``,
    returns the mean of ``change`` over the ``V`` runs (the threshold margin's raised and lowered runs) in one
    pass; without it :func:`mean_change` vmaps ``change``. ``change_support_mean(static, hyper, ev_time, row_ev,
    support, n_pfn, pfn_sign, desired, ..., n_actual, *, delay_ms)`` -> ``(K, M)``: that mean at the synapses of a
    support only (:func:`support_change`); without it the dense change is gathered there.
    """

    def split(self) -> tuple[Hashable, Any]: ...

    @staticmethod
    def change(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok, n_actual,
               *, delay_ms, plan=None): ...

    @staticmethod
    def project(static, W, pfn_sign): ...


def mean_change(rule, static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok,
                n_actual, *, delay_ms, plan=None):
    """The mean weight change ``(n_pfn, M)`` of ``V`` runs of one cycle (spike arguments stacked on a leading axis
    ``V``): the rule class's ``change_mean`` where it has one, else ``change`` vmapped and averaged."""
    kw = {"plan": plan} if "plan" in inspect.signature(rule.change).parameters else {}  # a rule may not take one
    if hasattr(rule, "change_mean"):
        return rule.change_mean(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual,
                                actual_ok, n_actual, delay_ms=delay_ms, **kw)
    one = lambda d, dk, a, ak, n: rule.change(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, d, dk, a, ak, n,  # noqa: E731
                                              delay_ms=delay_ms, **kw)
    return jnp.mean(jax.vmap(one)(desired, desired_ok, actual, actual_ok, n_actual), axis=0)


def support_change(rule, static, hyper, ev_time, ev_rows, row_ev, support, n_pfn, pfn_sign, desired, desired_ok,
                   actual, actual_ok, n_actual, *, delay_ms, plan=None):
    """:func:`mean_change` at the synapses of ``support`` ``(K, M)`` only (each neuron's weight rows, padding
    ``n_pfn``: 0 there): ``(K, M)``. ``row_ev`` is :func:`cpgjax.learn.resume.row_events` of ``ev_rows``. The rule
    class's ``change_support_mean`` where it has one (work on the support's rows alone), else the dense change
    gathered at the support (the same numbers, the dense cost)."""
    if hasattr(rule, "change_support_mean"):
        return rule.change_support_mean(static, hyper, ev_time, row_ev, support, n_pfn, pfn_sign, desired, desired_ok,
                                        actual, actual_ok, n_actual, delay_ms=delay_ms)
    dw = mean_change(rule, static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok,
                     n_actual, delay_ms=delay_ms, plan=plan)
    return gather_support(dw, support)


def gather_support(W, support):
    """``W`` ``(n_pfn, M)`` at ``support`` ``(K, M)`` (rows per column; padding ``n_pfn`` reads 0): ``(K, M)``."""
    return W.at[support, jnp.arange(W.shape[1])[None, :]].get(mode="fill", fill_value=0)


def support_sign(pfn_sign, support):
    """``pfn_sign`` ``(n_pfn,)`` at ``support`` ``(K, M)`` (padding ``n_pfn`` reads +1): ``(K, M)``."""
    return jnp.concatenate([pfn_sign, jnp.ones((1,), pfn_sign.dtype)])[support]


def keep_sign(W, pfn_sign):
    """Every weight clipped to its synapse's initial sign (``pfn_sign`` +1 / -1, ``(n_pfn,)`` per row of ``W``
    ``(n_pfn, M)``, or of ``W``'s shape): the authors' rule that no synapse changes sign, for a rule's ``project``."""
    s = pfn_sign if pfn_sign.ndim == W.ndim else pfn_sign[:, None]
    return jnp.where(s > 0, jnp.maximum(W, 0.0), jnp.minimum(W, 0.0))


def as_gradient(dw):
    """The "gradient" whose descent step is the rule's change: ``-dw`` (so ``optax.sgd(1.0)`` applies the rule)."""
    return -dw
