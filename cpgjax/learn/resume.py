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

The sums over spike pairs are computed from blocks of arrivals in time order (:func:`pair_sums`): one matrix
product over the blocks' anchors and the pairs inside a block one by one; no ``(time x PFN x motor)`` array.

The rule composes with optax: :func:`as_gradient` turns the weight change into a "gradient" (its negation),
so ``optax.sgd(1.0)`` applies the plain rule and any optax chain (schedules, clipping, momentum, adam) can
scale it (``tests/test_resume.py``).
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
import jax
import jax.numpy as jnp
from jax import lax

from ..util.values import is_finite
from .rule import as_gradient, keep_sign, support_sign

__all__ = ["ReSuMe", "PRESETS", "ReSuMeStatic", "ReSuMeHyper", "pair_sums", "support_sums", "row_events", "delta",
           "project", "as_gradient"]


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
               *, delay_ms=1.0, plan=None):
        """Equation (1) integrated over one cycle (:func:`delta`), from the split settings."""
        return _change(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok,
                       n_actual, delay_ms=delay_ms, plan=plan)

    @staticmethod
    def change_mean(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok,
                    n_actual, *, delay_ms=1.0, plan=None):
        """The mean of :meth:`change` over runs stacked on a leading axis of the spike arguments (the threshold
        margin's two runs), in one pass (:meth:`cpgjax.learn.rule.Rule.change_mean`)."""
        return _change_mean(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired, desired_ok, actual, actual_ok,
                            n_actual, delay_ms=delay_ms, plan=plan)

    @staticmethod
    def change_support_mean(static, hyper, ev_time, row_ev, support, n_pfn, pfn_sign, desired, desired_ok, actual,
                            actual_ok, n_actual, *, delay_ms=1.0):
        """:meth:`change_mean` at the synapses of ``support`` ``(K, M)`` only (weight rows per neuron, padding
        ``n_pfn``), from ``row_ev`` (:func:`row_events` of the arrivals' rows): ``(K, M)``
        (:func:`cpgjax.learn.rule.support_change`)."""
        return _change_support_mean(static, hyper, ev_time, row_ev, support, n_pfn, pfn_sign, desired, desired_ok,
                                    actual, actual_ok, n_actual, delay_ms=delay_ms)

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


#: arrivals per block of :func:`pair_sums` (the blocks' count sets its product's size, their length its direct part)
BLOCK = 32
#: about the weight rows per group of :func:`block_plan` (:func:`group_size`)
GROUP = 128


def group_size(n_pfn: int) -> int:
    """Rows per group of :func:`block_plan`: the divisor of ``n_pfn`` nearest :data:`GROUP` within a factor 2 (the
    product's result is then the weights' array itself), else :data:`GROUP`."""
    near = [d for d in range(GROUP // 2, 2 * GROUP + 1) if n_pfn % d == 0]
    return min(near, key=lambda d: abs(d - GROUP)) if near else GROUP


def block_plan(ev_rows, n_pfn: int) -> np.ndarray:
    """Which blocks of :func:`pair_sums` hold arrivals of each group of :func:`group_size` weight rows (host, NumPy).

    ``ev_rows``: ``(..., E)`` arrival rows (padding ``n_pfn``), any leading axes (instances, spans). Returns int32
    ``(..., n_groups, n_active)``: per group the indices of its blocks, padded with ``n_blocks`` (no block), where
    ``n_active`` is the most any group needs. The PFN's rows fire in bursts of nearby rows, so a group meets a
    few of the cycle's blocks and :func:`pair_sums` multiplies only those."""
    ev_rows = np.asarray(ev_rows)
    lead, E = ev_rows.shape[:-1], ev_rows.shape[-1]
    flat = ev_rows.reshape(-1, E)
    block, group = BLOCK, group_size(n_pfn)
    nb, ng = -(-E // block), -(-n_pfn // group)
    pats = np.zeros((flat.shape[0], ng, nb), bool)
    blk = np.arange(E) // block
    for n, rows in enumerate(flat):
        real = rows < n_pfn
        pats[n, rows[real] // group, blk[real]] = True
    width = max(1, int(pats.sum(axis=2).max(initial=0)))
    out = np.full((flat.shape[0], ng, width), nb, np.int32)
    for n in range(flat.shape[0]):
        for g in range(ng):
            a = np.flatnonzero(pats[n, g])
            out[n, g, : a.size] = a
    return out.reshape(lead + (ng, width))


def _merge_same(post_time, post_w):
    """``post_w`` ``(M, P)`` with the post spikes of one neuron at one time entering once, their weights summed on the
    first (the others 0): a desired spike met exactly by an actual one then cancels to exactly 0, however a sum
    over pairs is ordered."""
    same = (post_time[:, :, None] == post_time[:, None, :]) & (post_w[:, None, :] != 0)  # (M, P, P)
    first = ~jnp.any(jnp.tril(same, -1) & (post_w[:, :, None] != 0), axis=2)
    w = jnp.where(first & (post_w != 0), jnp.sum(jnp.where(same, post_w[:, None, :], 0.0), axis=2), 0.0)
    return w.astype(post_w.dtype)


def row_events(ev_rows, n_pfn: int) -> np.ndarray:
    """Each weight row's arrivals (host, NumPy): ``ev_rows`` ``(..., E)`` (padding ``n_pfn``), any leading axes.
    Returns int32 ``(..., n_pfn + 1, S)``: per row the indices into ``E`` of its arrivals in time order, padded with
    ``E`` (no arrival); row ``n_pfn`` (padding, or the tonic's row) has none. ``S`` is the most any row has (a PFN
    neuron fires about once a cycle, so ``S`` is small): :func:`support_sums` reads a support's arrivals from it."""
    ev_rows = np.asarray(ev_rows)
    lead, E = ev_rows.shape[:-1], ev_rows.shape[-1]
    flat = ev_rows.reshape(-1, E)
    real = flat < n_pfn
    width = max(1, max((int(np.bincount(r[k], minlength=n_pfn).max(initial=0)) for r, k in zip(flat, real)), default=1))
    out = np.full((flat.shape[0], n_pfn + 1, width), E, np.int32)
    for n, (rows, ok) in enumerate(zip(flat, real)):
        idx = np.flatnonzero(ok)
        order = np.argsort(rows[idx], kind="stable")  # by row, each row's arrivals kept in time order
        r, i = rows[idx][order], idx[order]
        start = np.searchsorted(r, r, side="left")
        out[n, r, np.arange(r.size) - start] = i
    return out.reshape(lead + (n_pfn + 1, width))


def support_sums(ev_time, row_ev, support, post_time, post_w, tau: float):
    """:func:`pair_sums` on a support only: ``S[j, i] = sum over arrivals s of row support[j, i] and post spikes t of
    neuron i with t > s of post_w[i, p] exp(-(t - s) / tau)``.

    Args:
      ev_time: ``(E,)`` arrival times; row_ev: ``(n_pfn + 1, S)`` :func:`row_events` of their rows.
      support: ``(K, M)`` int32 weight rows per neuron (padding ``n_pfn``: its sums are 0).
      post_time, post_w: ``(M, P)`` as :func:`pair_sums`.
    Returns: ``(K, M)``. Work ``O(K M S P)``: no pass over the other rows.
    """
    E = ev_time.shape[0]
    post_w = _merge_same(post_time, post_w)
    idx = row_ev[support]  # (K, M, S)
    real = idx < E
    s = jnp.where(real, ev_time[jnp.minimum(idx, E - 1)], 0.0).astype(post_w.dtype)
    d = post_time[None, :, None, :] - s[..., None]  # (K, M, S, P)
    ok = real[..., None] & (post_w != 0)[None, :, None, :] & (d > 0)
    v = jnp.where(ok, post_w[None, :, None, :] * jnp.exp(-jnp.maximum(d, 0.0) / tau), 0.0)
    return jnp.sum(v, axis=(2, 3))


def pair_sums(ev_time, ev_rows, n_pfn: int, post_time, post_w, tau: float, plan=None):
    """``S[k, i] = sum over arrivals s of row k and post spikes t of neuron i with t > s of
    post_w[i, p] * exp(-(t - s) / tau)``.

    Args:
      ev_time: ``(E,)`` arrival times sorted ascending (padding: a large finite time), ev_rows ``(E,)``
        their weight rows (padding: ``n_pfn``).
      post_time, post_w: ``(M, P)`` post spike times and weights (weight 0 for unused slots).
      plan: None, or :func:`block_plan` of ``ev_rows`` ``(n_groups, n_active)``: the product then skips the
        blocks a group of rows has no arrival in (the same sums).
    Returns: ``(n_pfn, M)``.

    The arrivals are cut into blocks of :data:`BLOCK` in time order, each with an anchor ``c_b``, its latest
    arrival. A pair whose post spike lies after the anchor factorises, ``e^{-(t-s)/tau} = e^{-(c_b-s)/tau}
    e^{-(t-c_b)/tau}`` (both factors <= 1: nothing overflows), so those pairs are one matrix product
    ``A @ H``: ``A[k, b]`` sums the first factor over block b's arrivals of row k (shared by every target), ``H[b,
    i]`` the second over neuron i's post spikes after ``c_b`` (a backward recurrence over the blocks). The pairs of
    a post spike with the earlier arrivals of its own block (``c_{b-1} < t <= c_b``) are added one by one. Work
    ``O(n_pfn E M / BLOCK + M P BLOCK)`` (the first term divided by about the groups' sparsity with a plan);
    no ``(E, M)`` array.
    """
    E = ev_time.shape[0]
    M, P = post_time.shape
    dtype = post_w.dtype
    Q = BLOCK
    post_w = _merge_same(post_time, post_w)
    nb = -(-E // Q)
    pad = nb * Q - E
    et = jnp.concatenate([ev_time.astype(dtype), jnp.full((pad,), 1e9, dtype)])
    er = jnp.concatenate([ev_rows, jnp.full((pad,), n_pfn, ev_rows.dtype)])
    real = er < n_pfn
    tb, rb = et.reshape(nb, Q), er.reshape(nb, Q)
    c = lax.cummax(jnp.max(jnp.where(real.reshape(nb, Q), tb, -jnp.inf), axis=1))  # padding blocks: the last anchor
    c = jnp.where(jnp.isfinite(c), c, 0.0)
    a = jnp.where(real, jnp.exp(-(jnp.repeat(c, Q) - et) / tau), 0.0)
    used = post_w != 0
    b = jnp.searchsorted(c, post_time, side="left")  # (M, P): the block whose range holds the post spike
    # H[b] = sum of w e^{-(t - c_b)/tau} over post spikes after c_b: the spikes in (c_b, c_{b+1}] plus H[b + 1] decayed
    prev = jnp.clip(b - 1, 0, nb - 1)
    near = jnp.where(used & (b > 0), post_w * jnp.exp(-jnp.maximum(post_time - c[prev], 0.0) / tau), 0.0)
    C = jnp.zeros((nb + 1, M), dtype).at[jnp.where(used & (b > 0), b - 1, nb), jnp.arange(M)[:, None]].add(near)[:nb]
    g = jnp.exp(-(jnp.concatenate([c[1:], c[-1:]]) - c) / tau).astype(dtype)  # decay from c_{b+1} back to c_b

    def back(h, x):
        cb, gb = x
        h = cb + gb * h
        return h, h

    _, H = lax.scan(back, jnp.zeros((M,), dtype), (C[::-1], g[::-1]))
    H = H[::-1]  # (nb, M)
    if plan is None:
        A = jnp.zeros((n_pfn + 1, nb), dtype).at[er, jnp.repeat(jnp.arange(nb), Q)].add(a)[:n_pfn]
        out = A @ H
    else:
        ng, width = plan.shape
        G = group_size(n_pfn)
        if ng != -(-n_pfn // G):
            raise ValueError(f"plan has {ng} groups; {n_pfn} rows make {-(-n_pfn // G)} (block_plan of these arrivals)")
        Ag = jnp.zeros((ng * G + 1, nb + 1), dtype).at[jnp.minimum(er, ng * G), jnp.repeat(jnp.arange(nb), Q)].add(a)
        As = jnp.take_along_axis(Ag[: ng * G].reshape(ng, G, nb + 1), plan[:, None, :], axis=2)  # (ng, G, width)
        Hs = jnp.concatenate([H, jnp.zeros((1, M), dtype)])[plan]  # (ng, width, M)
        # As tied to the target's numbers: under vmap the product is then batched over (target, group) and comes out
        # in the weights' layout (a shared As makes XLA multiply all targets at once and transpose the result)
        As = As + jnp.zeros((), dtype) * post_w[0, 0]
        out = jnp.einsum("gkb,gbm->gkm", As, Hs).reshape(ng * G, M)
        out = out if ng * G == n_pfn else out[:n_pfn]
    bs = jnp.minimum(b, nb - 1)
    te, re = tb[bs], rb[bs]  # (M, P, Q)
    ok = (used & (b < nb))[..., None] & (te < post_time[..., None]) & (re < n_pfn)
    v = jnp.where(ok, post_w[..., None] * jnp.exp(-jnp.maximum(post_time[..., None] - te, 0.0) / tau), 0.0)
    flat = jnp.where(ok, re * M + jnp.arange(M)[:, None, None], n_pfn * M)
    return out.reshape(-1).at[flat.reshape(-1)].add(v.reshape(-1).astype(dtype), mode="drop").reshape(n_pfn, M)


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
            actual, actual_ok, n_actual, *, delay_ms: float = 1.0, plan=None):
    return _change_mean(static, hyper, ev_time, ev_rows, n_pfn, pfn_sign, desired[None], desired_ok[None], actual[None],
                        actual_ok[None], n_actual[None], delay_ms=delay_ms, plan=plan)


def _trains(static: ReSuMeStatic, hyper: ReSuMeHyper, ev_time, desired, desired_ok, actual, actual_ok, delay_ms):
    """The presynaptic times ``(E,)`` and the post trains of ``V`` runs as one: desired and actual times ``(M, V D)``,
    ``(M, V L)`` with their weights ``A_d / V`` and ``-A_l / V`` (0: unused slot)."""
    dtype = desired.dtype
    V, M = desired.shape[:2]
    flat = lambda x: jnp.moveaxis(x, 0, 1).reshape(M, -1)  # noqa: E731  (V, M, n) -> (M, V n)
    t_pre = ev_time - (delay_ms if static.pre_time == "emission" else 0.0) + hyper.pre_shift_ms
    t_pre = _bin(t_pre, static.discretise_ms)
    td = flat(_bin(desired, static.discretise_ms))
    tl = flat(_bin(actual, static.discretise_ms))
    wd = flat(jnp.where(desired_ok, hyper.A_d / V, 0.0).astype(dtype))
    wl = flat(jnp.where(actual_ok, -hyper.A_l / V, 0.0).astype(dtype))
    return t_pre, td, wd, tl, wl


def _hebb(static: ReSuMeStatic, hyper: ReSuMeHyper, sums, td, wd, tl, wl):
    """The learning windows' part from a pair-sum function ``sums(post_time, post_w, tau)``."""
    if static.symmetric:  # the symmetric form: one pass over both trains
        return sums(jnp.concatenate([td, tl], 1), jnp.concatenate([wd, wl], 1), hyper.tau_d)
    return sums(td, wd, hyper.tau_d) + sums(tl, wl, hyper.tau_l)


def _non_hebb(static: ReSuMeStatic, hyper: ReSuMeHyper, n_pfn: int, desired_ok, n_actual, dtype):
    """The non-Hebbian part ``(M,)``, the mean over the ``V`` runs."""
    n_d = jnp.sum(desired_ok, axis=2).astype(dtype)  # (V, M)
    n_l = n_actual.astype(dtype)
    scale = 1.0 / n_pfn if static.a_norm == "inputs" else 1.0
    non_hebb = (hyper.a_d * n_d - hyper.a_l * n_l) * scale
    if static.a_when == "count_wrong":
        non_hebb = jnp.where(n_d != n_l, non_hebb, 0.0)
    return jnp.mean(non_hebb, axis=0)


def _change_mean(static: ReSuMeStatic, hyper: ReSuMeHyper, ev_time, ev_rows, n_pfn: int, pfn_sign, desired, desired_ok,
                 actual, actual_ok, n_actual, *, delay_ms: float = 1.0, plan=None):
    """The mean change over ``V`` runs of one cycle (a leading axis ``V`` on the spike arguments): the rule is
    linear in the post spikes, so their pair sums are one pass over every run's spikes at weight ``1 / V``."""
    t_pre, td, wd, tl, wl = _trains(static, hyper, ev_time, desired, desired_ok, actual, actual_ok, delay_ms)
    hebb = _hebb(static, hyper, lambda t, w, tau: pair_sums(t_pre, ev_rows, n_pfn, t, w, tau, plan), td, wd, tl, wl)
    dw = hebb + _non_hebb(static, hyper, n_pfn, desired_ok, n_actual, desired.dtype)[None, :]
    if static.inhibitory == "signed":
        dw = dw * pfn_sign[:, None].astype(desired.dtype)
    return dw


def _change_support_mean(static: ReSuMeStatic, hyper: ReSuMeHyper, ev_time, row_ev, support, n_pfn: int, pfn_sign,
                         desired, desired_ok, actual, actual_ok, n_actual, *, delay_ms: float = 1.0):
    """:func:`_change_mean` at the synapses of ``support`` ``(K, M)`` only (rows, padding ``n_pfn``: 0 there), from
    each row's arrivals ``row_ev`` (:func:`row_events`): ``(K, M)``, the same numbers as the dense change gathered
    at the support (``tests/test_resume.py``)."""
    t_pre, td, wd, tl, wl = _trains(static, hyper, ev_time, desired, desired_ok, actual, actual_ok, delay_ms)
    hebb = _hebb(static, hyper, lambda t, w, tau: support_sums(t_pre, row_ev, support, t, w, tau), td, wd, tl, wl)
    dw = hebb + _non_hebb(static, hyper, n_pfn, desired_ok, n_actual, desired.dtype)[None, :]
    if static.inhibitory == "signed":
        dw = dw * support_sign(pfn_sign, support).astype(desired.dtype)
    return jnp.where(support < n_pfn, dw, 0.0)


def _project(static: ReSuMeStatic, W, pfn_sign):
    return keep_sign(W, pfn_sign) if static.sign_preserving else W


@functools.partial(jax.jit, static_argnames=("rule", "n_pfn", "delay_ms"))
def delta(rule: ReSuMe, ev_time, ev_rows, n_pfn: int, pfn_sign, desired, desired_ok, actual, actual_ok,
          n_actual, *, delay_ms: float = 1.0):
    """The weight change of one cycle for one target: ``(n_pfn, M)`` (jitted: one compilation per rule, sizes and
    delay).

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
