"""ReSuMe, the Remote Supervised Method (Ponulak 2005), as the paper's equation (1):

    dw_ki/dt = S^d_i(t) [a^d + int_0^inf W^d(s) S^in_k(t - s) ds] + S^l_i(t) [a^l + int_0^inf W^l(s) S^in_k(t - s) ds]

with W^d(s) = +A^d exp(-s / tau^d), W^l(s) = -A^l exp(-s / tau^l) for s > 0 (0 otherwise), and the paper's
symmetric form (its eq. 4) when a^d = -a^l = a, A^d = A^l, tau^d = tau^l. Integrated over one cycle the
weight change of synapse k -> i is (written with a_l = -a^l >= 0 as a magnitude, as the paper's presets)

    dw_ki = sum_{desired t of i} [a_d + A_d sum_{pre s of k, s < t} e^{-(t-s)/tau_d}]
          - sum_{actual t of i}  [a_l + A_l sum_{pre s of k, s < t} e^{-(t-s)/tau_l}]

computed from exact spike times on the grid. Presynaptic times are the arrival times at the motor pool
(emission + delay; ``pre_time="emission"`` uses the emission stamps instead).

Inhibitory synapses (``inhibitory``): the paper makes a and A negative for inhibitory synapses, and says
what that means: a desired spike *weakens* inhibitory synapses, an actual one *strengthens* them. ReSuMe
states that for the synaptic efficacy |w|; on NEST's signed weights (inhibitory < 0) it is the same
increment as for an excitatory synapse. That is ``inhibitory="paper"`` (default). ``"signed"`` applies the
negated constants to the signed pA weight literally (inhibition grows where a spike is wanted); it is kept
for comparison only. ``sign_preserving=True`` is the authors' rule that no synapse changes sign.

The sums are computed in time order: for arrivals sorted by time ``ta_0 <= ta_1 <= ...`` the backward trace
``Y_e = sum_{post t > ta_e} w_t e^{-(t - ta_e)/tau}`` obeys ``Y_e = C_e + e^{-(ta_{e+1} - ta_e)/tau} Y_{e+1}``
(``C_e``: the post spikes in ``(ta_e, ta_{e+1}]``), a linear recurrence solved by ``lax.associative_scan``
on the reversed sequence: work ``O(E M)`` per target, no ``(time x PFN x motor)`` array.

The rule composes with optax: :func:`as_gradient` turns the weight change into a "gradient" (its negation),
so ``optax.sgd(1.0)`` applies the plain rule and any optax chain (schedules, clipping, momentum, adam) can
scale it (``tests/test_resume.py``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp
from jax import lax

from ..util.values import is_finite
from .rule import as_gradient, keep_sign

__all__ = ["ReSuMe", "PRESETS", "ReSuMeStatic", "ReSuMeHyper", "pair_sums", "delta", "project", "as_gradient"]


@dataclass(frozen=True)
class ReSuMe:
    """Constants of equation (1) (times in ms, weights in pA), and the options.

    a_d, a_l: non-Hebbian terms per desired / actual spike (a_l as a magnitude: the rule subtracts it).
    A_d, A_l: amplitudes of the learning windows; tau_d, tau_l: their time constants.
    a_norm: ``"none"`` (the paper) or ``"inputs"``: a_d and a_l divided by the number of PFN inputs, so that
      the non-Hebbian term moves a neuron's summed input by a, not by ``n_pfn * a``.
    a_when: ``"always"`` (the paper) or ``"count_wrong"``: the non-Hebbian term acts only on neurons whose spike
      count in the cycle is wrong (it then only ever corrects the count).
    inhibitory: ``"paper"`` or ``"signed"`` (module docstring). sign_preserving: clip so no synapse changes sign.
    pre_time: ``"arrival"`` (default) or ``"emission"``.
    pre_shift_ms: added to every presynaptic time after that choice (ms): > 0 pairs a spike only with inputs
      that arrived at least that long before it, the ones whose PSPs have risen by then (the motor PSP peaks
      ~4 ms after its arrival; the window itself peaks at 0). Default 0 (the paper).
    discretise_ms: None (exact grid times) or a bin width: every spike time is moved to the start of its bin
      first (the authors computed the rule on 2 ms steps).
    """

    KIND: ClassVar[str] = "resume"  # its name in a stored configuration

    a_d: float = 3.0
    a_l: float = 3.0
    A_d: float = 6.0
    A_l: float = 6.0
    tau_d: float = 2.0
    tau_l: float = 2.0
    a_norm: str = "none"
    a_when: str = "always"
    inhibitory: str = "paper"
    sign_preserving: bool = False
    pre_time: str = "arrival"
    pre_shift_ms: float = 0.0
    discretise_ms: float | None = None

    def __post_init__(self):
        for name in ("a_d", "a_l", "A_d", "A_l", "tau_d", "tau_l"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or v != v or abs(v) == float("inf"):
                raise ValueError(f"ReSuMe.{name} = {v!r} must be a finite number")
        for name in ("tau_d", "tau_l"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ReSuMe.{name} = {getattr(self, name)} ms must be > 0")
        for name, allowed in (("a_norm", ("none", "inputs")), ("a_when", ("always", "count_wrong")),
                              ("inhibitory", ("paper", "signed")), ("pre_time", ("arrival", "emission"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"ReSuMe.{name} = {getattr(self, name)!r}; expected one of {allowed}")
        v = self.pre_shift_ms
        if not (isinstance(v, (int, float)) and v == v and abs(v) < 50):
            raise ValueError(f"ReSuMe.pre_shift_ms = {v!r} must be a finite number of ms in (-50, 50)")
        d = self.discretise_ms
        if d is not None and not (is_finite(d) and 0 < d < 1e3):
            raise ValueError(f"ReSuMe.discretise_ms = {self.discretise_ms} must be > 0 ms or None")

    def replace(self, **kw) -> "ReSuMe":
        return dataclasses.replace(self, **kw)

    # the learning-rule protocol (cpgjax.learn.rule.Rule)
    def split(self) -> tuple["ReSuMeStatic", "ReSuMeHyper"]:
        """``(options, constants)``: the options shape the program, the constants are traced."""
        return _split(self)

    @staticmethod
    def change(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok, n_actual,
               *, delay_ms=1.0):
        """Equation (1) integrated over one cycle (:func:`delta`), from the split settings."""
        return _change(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok,
                       n_actual, delay_ms=delay_ms)

    @staticmethod
    def project(static, W, pfn_sign):
        """With ``sign_preserving``, clip every weight to its synapse's initial sign."""
        return _project(static, W, pfn_sign)

    @classmethod
    def preset(cls, name: str, **kw) -> "ReSuMe":
        """``"paper"``: a = 3, A = 6, tau = 2 ms as the paper reports. ``"authors"``: tau = 3 ms and no sign
        change, as the authors' code ran."""
        if name not in PRESETS:
            raise ValueError(f"unknown ReSuMe preset {name!r}; known: {sorted(PRESETS)}")
        return dataclasses.replace(PRESETS[name], **kw)


PRESETS = {
    "paper": ReSuMe(),
    "authors": ReSuMe(tau_d=3.0, tau_l=3.0, sign_preserving=True),
}


def _bin(t, width):
    return t if width is None else jnp.floor(t / width + 1e-9) * width


def pair_sums(ev_time, ev_rows, n_pfn: int, post_time, post_w, tau: float):
    """``S[k, i] = sum over arrivals s of row k and post spikes t of neuron i with t > s of
    post_w[i, p] * exp(-(t - s) / tau)``.

    Args:
      ev_time: ``(E,)`` arrival times sorted ascending (padding: a large finite time), ev_rows ``(E,)``
        their weight rows (padding: ``n_pfn``).
      post_time, post_w: ``(M, P)`` post spike times and weights (weight 0 for unused slots).
    Returns: ``(n_pfn, M)``.
    """
    E = ev_time.shape[0]
    M = post_time.shape[0]
    dtype = post_w.dtype
    j = jnp.searchsorted(ev_time, post_time, side="left")  # first arrival at or after t: pairs are e < j
    e = j - 1
    ok = (e >= 0) & (post_w != 0)
    e_safe = jnp.where(ok, e, 0)
    val = jnp.where(ok, post_w * jnp.exp(-(post_time - ev_time[e_safe]) / tau), 0.0).astype(dtype)
    cols = jnp.broadcast_to(jnp.arange(M)[:, None], post_time.shape)
    C = jnp.zeros((E, M), dtype).at[e_safe, cols].add(val)
    g = jnp.exp(-(ev_time[1:] - ev_time[:-1]) / tau).astype(dtype)  # (E-1,) decay from e+1 back to e
    g = jnp.concatenate([g, jnp.zeros((1,), dtype)])
    # y_e = C_e + g_e y_{e+1}: a forward linear recurrence on the reversed sequence.
    a, cr = g[::-1], C[::-1]  # reversed: y'_n = C'_n + a_n y'_{n-1}, with a_0 = g_{E-1} = 0

    def combine(x, y):  # x earlier, y later: y -> a2 (a1 y + b1) + b2
        a1, b1 = x
        a2, b2 = y
        return a1 * a2, a2[..., None] * b1 + b2

    _, Y = lax.associative_scan(combine, (a, cr))
    Y = Y[::-1]
    return jnp.zeros((n_pfn + 1, M), dtype).at[ev_rows].add(Y)[:n_pfn]


class ReSuMeStatic(NamedTuple):
    """ReSuMe's options (the structure of its program)."""

    a_norm: str
    a_when: str
    inhibitory: str
    sign_preserving: bool
    pre_time: str
    discretise_ms: float | None
    symmetric: bool  # tau_d == tau_l: one pass over both trains


class ReSuMeHyper(NamedTuple):
    """ReSuMe's constants (traced)."""

    a_d: Any
    a_l: Any
    A_d: Any
    A_l: Any
    tau_d: Any
    tau_l: Any
    pre_shift_ms: Any


def _split(rule: ReSuMe):
    return (ReSuMeStatic(rule.a_norm, rule.a_when, rule.inhibitory, bool(rule.sign_preserving), rule.pre_time,
                         rule.discretise_ms, rule.tau_d == rule.tau_l),
            ReSuMeHyper(float(rule.a_d), float(rule.a_l), float(rule.A_d), float(rule.A_l), float(rule.tau_d),
                        float(rule.tau_l), float(rule.pre_shift_ms)))


def _change(static: ReSuMeStatic, hyper: ReSuMeHyper, ev_time, ev_rows, n_pfn: int, pfn_sign, desired, desired_ok,
            actual, actual_ok, n_actual, *, delay_ms: float = 1.0):
    dtype = desired.dtype
    t_pre = ev_time - (delay_ms if static.pre_time == "emission" else 0.0) + hyper.pre_shift_ms
    t_pre = _bin(t_pre, static.discretise_ms)
    td = _bin(desired, static.discretise_ms)
    tl = _bin(actual, static.discretise_ms)
    wd = jnp.where(desired_ok, hyper.A_d, 0.0).astype(dtype)
    wl = jnp.where(actual_ok, -hyper.A_l, 0.0).astype(dtype)
    if static.symmetric:  # the symmetric form: one pass over both trains
        hebb = pair_sums(t_pre, ev_rows, n_pfn, jnp.concatenate([td, tl], 1), jnp.concatenate([wd, wl], 1),
                         hyper.tau_d)
    else:
        hebb = pair_sums(t_pre, ev_rows, n_pfn, td, wd, hyper.tau_d) + pair_sums(t_pre, ev_rows, n_pfn, tl, wl,
                                                                                 hyper.tau_l)
    n_d = jnp.sum(desired_ok, axis=1).astype(dtype)
    n_l = n_actual.astype(dtype)
    scale = 1.0 / n_pfn if static.a_norm == "inputs" else 1.0
    non_hebb = (hyper.a_d * n_d - hyper.a_l * n_l) * scale
    if static.a_when == "count_wrong":
        non_hebb = jnp.where(n_d != n_l, non_hebb, 0.0)
    dw = hebb + non_hebb[None, :]
    if static.inhibitory == "signed":
        dw = dw * pfn_sign[:, None].astype(dtype)
    return dw


def _project(static: ReSuMeStatic, W, pfn_sign):
    return keep_sign(W, pfn_sign) if static.sign_preserving else W


def delta(rule: ReSuMe, ev_time, ev_rows, n_pfn: int, pfn_sign, desired, desired_ok, actual, actual_ok,
          n_actual, *, delay_ms: float = 1.0):
    """The weight change of one cycle for one target: ``(n_pfn, M)``.

    Args:
      ev_time, ev_rows: the cycle's arrivals (:class:`~cpgjax.learn.upstream.CycleInputs`, one cycle).
      pfn_sign: ``(n_pfn,)`` +1 for a synapse that started excitatory, -1 inhibitory.
      desired, desired_ok: ``(M, D)`` desired spike times (ms from time 0) and which slots are used.
      actual, actual_ok: ``(M, L)`` actual spike times and which slots are used.
      n_actual: ``(M,)`` all actual spikes (may exceed L: the count term always uses every spike).
    """
    return _change(*_split(rule), ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok,
                   n_actual, delay_ms=delay_ms)


def project(rule: ReSuMe, W, pfn_sign):
    """After an update: with ``sign_preserving``, clip every weight to its synapse's initial sign."""
    return _project(_split(rule)[0], W, pfn_sign)
