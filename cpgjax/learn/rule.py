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

    ``project(static, W, pfn_sign)`` -> ``W``: applied after every update (identity, or a clip).

    Optional: ``change_mean(...)``, the same arguments with a leading axis ``V`` on ``desired`` ... ``n_actual``,
    returns the mean of ``change`` over the ``V`` runs (the threshold margin's raised and lowered runs) in one
    pass; without it :func:`mean_change` vmaps ``change``.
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


def keep_sign(W, pfn_sign):
    """Every weight ``(n_pfn, M)`` clipped to its synapse's initial sign (``pfn_sign`` ``(n_pfn,)`` +1 / -1): the
    authors' rule that no synapse changes sign, for a rule's ``project``."""
    s = pfn_sign[:, None]
    return jnp.where(s > 0, jnp.maximum(W, 0.0), jnp.minimum(W, 0.0))


def as_gradient(dw):
    """The "gradient" whose descent step is the rule's change: ``-dw`` (so ``optax.sgd(1.0)`` applies the rule)."""
    return -dw
