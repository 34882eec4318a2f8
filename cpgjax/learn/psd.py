"""PSD, the precise-spike-driven rule (Yu, Tang, Tan and Li 2013, PLoS ONE 8(11): e78318), as a second learning
rule behind the same protocol as ReSuMe (:class:`cpgjax.learn.rule.Rule`).

PSD changes a synapse by the error between the desired and the actual output train, each spike weighted by the
presynaptic trace filtered through a postsynaptic-current kernel instead of ReSuMe's one-sided exponential:

    dw_ki = A sum_{desired t of i} sum_{pre s of k, s < t} K(t - s) - A sum_{actual t of i} sum_{pre s, s < t} K(t - s)

    K(x) = V0 (exp(-x / tau_s) - exp(-x / tau_f)),   V0 normalising the peak of K to 1,

with no non-Hebbian term (a neuron with no input in reach of a desired spike is not pushed). Both exponentials
are ReSuMe's pair sums (:func:`cpgjax.learn.resume.pair_sums`), so the rule costs two of ReSuMe's passes. The
defaults are the paper's (tau_s = 10 ms, tau_f = 2.5 ms). Signed weights as ReSuMe's ``inhibitory="paper"``: the
same increment for an excitatory and an inhibitory synapse; ``sign_preserving`` clips as ReSuMe's.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp

from ..util.values import is_finite
from .resume import pair_sums
from .rule import keep_sign


class PSDStatic(NamedTuple):
    sign_preserving: bool
    pre_time: str


class PSDHyper(NamedTuple):
    A: Any
    tau_s: Any
    tau_f: Any


@dataclass(frozen=True)
class PSD:
    """Constants (ms, pA) and options of the PSD rule."""

    KIND: ClassVar[str] = "psd"

    A: float = 6.0  # the kernel's peak change per spike pair (pA)
    tau_s: float = 10.0
    tau_f: float = 2.5
    sign_preserving: bool = False
    pre_time: str = "arrival"  # or "emission" (the arrival minus the delay)

    def __post_init__(self):
        if not (is_finite(self.A) and self.A > 0):
            raise ValueError(f"PSD.A = {self.A!r} must be a finite number > 0")
        if not (is_finite(self.tau_s) and is_finite(self.tau_f) and self.tau_s > self.tau_f > 0):
            raise ValueError(f"PSD.tau_s = {self.tau_s!r}, tau_f = {self.tau_f!r}: need tau_s > tau_f > 0 ms")
        if self.pre_time not in ("arrival", "emission"):
            raise ValueError(f"PSD.pre_time = {self.pre_time!r}; expected 'arrival' or 'emission'")

    def replace(self, **kw) -> "PSD":
        return dataclasses.replace(self, **kw)

    def split(self) -> tuple[PSDStatic, PSDHyper]:
        return PSDStatic(bool(self.sign_preserving), self.pre_time), PSDHyper(float(self.A), float(self.tau_s),
                                                                               float(self.tau_f))

    @staticmethod
    def change(static: PSDStatic, hyper: PSDHyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual,
               actual_ok, n_actual, *, delay_ms=1.0, plan=None):
        """The weight change of one cycle for one target ``(n_pfn, M)`` (arguments as
        :meth:`cpgjax.learn.rule.Rule.change`)."""
        dtype = desired.dtype
        t_pre = ev_time - (delay_ms if static.pre_time == "emission" else 0.0)
        ts, tf = hyper.tau_s, hyper.tau_f
        peak = ts * tf / (ts - tf) * jnp.log(ts / tf)  # where K peaks
        v0 = 1.0 / (jnp.exp(-peak / ts) - jnp.exp(-peak / tf))
        post = jnp.concatenate([desired, actual], 1)
        w = jnp.concatenate([jnp.where(desired_ok, 1.0, 0.0), jnp.where(actual_ok, -1.0, 0.0)], 1).astype(dtype)
        w = w * (hyper.A * v0).astype(dtype)
        return pair_sums(t_pre, ev_rows, n_pfn, post, w, ts, plan) - pair_sums(t_pre, ev_rows, n_pfn, post, w, tf, plan)

    @staticmethod
    def project(static: PSDStatic, W, pfn_sign):
        return keep_sign(W, pfn_sign) if static.sign_preserving else W
