"""The leaky integrate-and-fire neuron with alpha-shaped currents, NEST ``iaf_psc_alpha`` semantics.

Everything here is exact integration on a fixed grid of step ``h`` (ms), written to reproduce NEST's
``models/iaf_psc_alpha.cpp`` and ``libnestutil/iaf_propagator.cpp`` update by update:

1. if not refractory: ``y3 = P30*(y0 + I_e) + P31e*dIe + P32e*Ie + P31i*dIi + P32i*Ii + expm1(-h/tau_m)*y3 + y3``,
   clamped below at ``V_min - E_L``; else the refractory counter is decremented (V stays at reset);
2. ``I = P21*dI + P22*I; dI *= P11; dI += e/tau_syn * (weights arriving this step)`` per channel;
3. ``y3 >= V_th - E_L``: spike, ``r = round(t_ref/h)``, ``y3 = V_reset - E_L``;
4. ``y0`` = current input arriving this step (used by the next step).

Propagators are computed on the host in float64 (NumPy) and only then cast to the simulation dtype, so
the float32 mode is "NEST's update carried out in float32", and the float64 mode is NEST's own arithmetic.
When ``tau_m`` is (nearly) equal to ``tau_syn`` NEST's limit forms are used, with NEST's own criterion.

Shapes: every array is ``(N,)`` (one entry per neuron). Time is never an axis here.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

import jax.numpy as jnp

from ..util.values import is_int

#: NEST 3.x defaults of ``iaf_psc_alpha`` (models/iaf_psc_alpha.cpp, Parameters_ and State_ constructors).
NEST_DEFAULTS: dict[str, float] = {
    "C_m": 250.0,  # pF
    "tau_m": 10.0,  # ms
    "t_ref": 2.0,  # ms
    "E_L": -70.0,  # mV
    "V_th": -55.0,  # mV
    "V_reset": -70.0,  # mV
    "I_e": 0.0,  # pA
    "tau_syn_ex": 2.0,  # ms
    "tau_syn_in": 2.0,  # ms
    "V_min": -math.inf,  # mV
    "V_m": -70.0,  # mV, initial membrane potential
}
PARAM_NAMES: tuple[str, ...] = tuple(NEST_DEFAULTS)

# libnestutil/iaf_propagator.h: the regular P31 form is used if h > 1e-7 * tau_m^2 / |tau_m - tau_syn|.
_NUMERICAL_STABILITY_FACTOR = 1e-7


class LIFParams(NamedTuple):
    """Per-neuron parameters in NEST's names and units (host-side float64 arrays, each ``(N,)``)."""

    C_m: np.ndarray  # (N,) pF, > 0
    tau_m: np.ndarray  # (N,) ms, > 0
    t_ref: np.ndarray  # (N,) ms, >= 0
    E_L: np.ndarray  # (N,) mV
    V_th: np.ndarray  # (N,) mV
    V_reset: np.ndarray  # (N,) mV
    I_e: np.ndarray  # (N,) pA
    tau_syn_ex: np.ndarray  # (N,) ms, > 0
    tau_syn_in: np.ndarray  # (N,) ms, > 0
    V_min: np.ndarray  # (N,) mV (may be -inf)
    V_m: np.ndarray  # (N,) mV, initial value

    @property
    def n(self) -> int:
        return int(self.C_m.shape[0])


def make_params(n: int, **overrides) -> LIFParams:
    """``n`` neurons with NEST defaults; any field may be overridden by a scalar or an ``(n,)`` array."""
    unknown = set(overrides) - set(PARAM_NAMES)
    if unknown:
        raise ValueError(f"unknown neuron parameter(s) {sorted(unknown)}; expected a subset of {PARAM_NAMES}")
    if not is_int(n) or n < 0:
        raise ValueError(f"make_params: n = {n!r}: expected an integer >= 0 (the number of neurons)")
    fields = {}
    for name in PARAM_NAMES:
        try:
            value = np.asarray(overrides.get(name, NEST_DEFAULTS[name]), dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"make_params: {name} = {overrides[name]!r}: expected a number or an ({n},) array of "
                             "numbers") from None
        fields[name] = np.broadcast_to(value, (n,)).copy() if value.ndim == 0 else value.copy()
    params = LIFParams(**fields)
    validate_params(params)
    return params


def concat_params(parts: list[LIFParams]) -> LIFParams:
    """Concatenate populations (in order) into one parameter set."""
    return LIFParams(*[np.concatenate([getattr(p, f) for p in parts]) for f in PARAM_NAMES])


def validate_params(params: LIFParams, where: str = "neurons") -> None:
    """Raise ``ValueError`` naming the field and first bad entry of malformed parameters."""
    n = None
    for name in PARAM_NAMES:
        arr = np.asarray(getattr(params, name))
        if arr.ndim != 1:
            raise ValueError(f"{where}[{name!r}] must be a 1-D array, got shape {arr.shape}")
        if n is None:
            n = arr.shape[0]
        elif arr.shape[0] != n:
            raise ValueError(
                f"{where}[{name!r}] has {arr.shape[0]} entries but {where}[{PARAM_NAMES[0]!r}] has {n}: "
                "all neuron arrays must have equal length"
            )
        allow_neg_inf = name == "V_min"
        bad = np.isnan(arr) | (np.isinf(arr) if not allow_neg_inf else np.isposinf(arr))
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{where}[{name!r}][{i}] = {arr[i]} is not a finite number")
    for name in ("C_m", "tau_m", "tau_syn_ex", "tau_syn_in"):
        arr = getattr(params, name)
        bad = ~(arr > 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{where}[{name!r}][{i}] = {arr[i]} must be > 0")
    bad = ~(params.t_ref >= 0)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{where}['t_ref'][{i}] = {params.t_ref[i]} must be >= 0")
    bad = ~(params.V_reset < params.V_th)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"{where}['V_reset'][{i}] = {params.V_reset[i]} must be below V_th = {params.V_th[i]} (NEST requires it)"
        )


class Propagators(NamedTuple):
    """Exact-integration constants per neuron; every field ``(N,)``. Float fields are cast to the sim dtype."""

    P30: np.ndarray
    expm1_tm: np.ndarray
    P11_ex: np.ndarray  # == P22_ex
    P21_ex: np.ndarray
    P31_ex: np.ndarray
    P32_ex: np.ndarray
    P11_in: np.ndarray
    P21_in: np.ndarray
    P31_in: np.ndarray
    P32_in: np.ndarray
    psc_ex: np.ndarray  # e / tau_syn_ex: a weight of w pA enters dI_ex as w * e / tau_syn_ex
    psc_in: np.ndarray
    I_e: np.ndarray
    theta: np.ndarray  # V_th - E_L
    v_reset: np.ndarray  # V_reset - E_L
    lower: np.ndarray  # V_min - E_L
    ref_steps: np.ndarray  # int32, round(t_ref / h)


def _alpha_p31_p32(tau_syn: np.ndarray, tau_m: np.ndarray, c_m: np.ndarray, h: float):
    """NEST's IAFPropagatorAlpha::evaluate, elementwise, in float64 (with its singular fallbacks)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        diff = tau_m - tau_syn
        beta = tau_syn * tau_m / diff
        gamma = beta / c_m
        inv_beta = diff / (tau_syn * tau_m)
        h_min_regular = _NUMERICAL_STABILITY_FACTOR * tau_m * tau_m / np.abs(diff)
        exp_h_tau_syn = np.exp(-h / tau_syn)
        expm1_h_tau = np.expm1(h * inv_beta)
        p32 = gamma * exp_h_tau_syn * expm1_h_tau
        exp_h_tau = np.exp(-h / tau_m)
        regular32 = np.isfinite(p32) & (p32 > 0) & (np.abs(p32) >= np.finfo(np.float64).tiny)
        p32 = np.where(regular32, p32, h / c_m * exp_h_tau)
        p31_regular = gamma * exp_h_tau_syn * (beta * expm1_h_tau - h)
        p31 = np.where(h > h_min_regular, p31_regular, 0.5 * h * h / c_m * exp_h_tau)
    return p31, p32


def ref_steps_of(t_ref: np.ndarray, h: float) -> np.ndarray:
    """NEST's ``Time(Time::ms(t_ref)).get_steps()``: the refractory time in whole steps (round half up)."""
    return np.floor(np.asarray(t_ref) / h + 0.5 + 1e-9).astype(np.int32)


def propagators(params: LIFParams, h: float) -> Propagators:
    """Host-side float64 propagators of NEST's ``iaf_psc_alpha::pre_run_hook`` for step ``h`` (ms)."""
    p = params
    p11_ex = np.exp(-h / p.tau_syn_ex)
    p11_in = np.exp(-h / p.tau_syn_in)
    expm1_tm = np.expm1(-h / p.tau_m)
    p30 = -p.tau_m / p.C_m * expm1_tm
    p31_ex, p32_ex = _alpha_p31_p32(p.tau_syn_ex, p.tau_m, p.C_m, h)
    p31_in, p32_in = _alpha_p31_p32(p.tau_syn_in, p.tau_m, p.C_m, h)
    return Propagators(
        P30=p30,
        expm1_tm=expm1_tm,
        P11_ex=p11_ex,
        P21_ex=h * p11_ex,
        P31_ex=p31_ex,
        P32_ex=p32_ex,
        P11_in=p11_in,
        P21_in=h * p11_in,
        P31_in=p31_in,
        P32_in=p32_in,
        psc_ex=math.e / p.tau_syn_ex,
        psc_in=math.e / p.tau_syn_in,
        I_e=p.I_e.copy(),
        theta=p.V_th - p.E_L,
        v_reset=p.V_reset - p.E_L,
        lower=p.V_min - p.E_L,
        ref_steps=ref_steps_of(p.t_ref, h),
    )


def cast_propagators(prop: Propagators, dtype) -> Propagators:
    """Device arrays of the propagators: floats in ``dtype``, the refractory counts as int32.

    A field that is the same for every neuron becomes a scalar: the update then reads 7 state arrays
    instead of 24 arrays per step (most networks are mostly NEST-default neurons). Values are unchanged.
    """
    out = []
    for k, v in prop._asdict().items():
        v = np.asarray(v)
        if v.size and (v == v.flat[0]).all():
            v = v.flat[0]
        out.append(jnp.asarray(v, dtype=jnp.int32 if k == "ref_steps" else dtype))
    return Propagators(*out)


class LIFState(NamedTuple):
    """Dynamic state of N neurons; every field ``(N,)``."""

    y3: jnp.ndarray  # V_m - E_L (mV)
    y0: jnp.ndarray  # current input (pA) arrived in the previous step
    dI_ex: jnp.ndarray
    I_ex: jnp.ndarray  # pA
    dI_in: jnp.ndarray
    I_in: jnp.ndarray  # pA
    r: jnp.ndarray  # int32 refractory steps left


def lif_init(params: LIFParams, dtype) -> LIFState:
    """Initial state: ``V_m`` as given, currents zero, not refractory."""
    zeros = jnp.zeros(params.n, dtype)
    return LIFState(
        y3=jnp.asarray(params.V_m - params.E_L, dtype),
        y0=zeros,
        dI_ex=zeros,
        I_ex=zeros,
        dI_in=zeros,
        I_in=zeros,
        r=jnp.zeros(params.n, jnp.int32),
    )


def lif_step(prop: Propagators, state: LIFState, w_ex, w_in, i0) -> tuple[LIFState, jnp.ndarray]:
    """One NEST ``iaf_psc_alpha`` update.

    Args:
      prop: propagators (device arrays, ``(N,)``).
      state: state before the step.
      w_ex, w_in: ``(N,)`` summed excitatory (>0) and inhibitory (<=0) weights (pA) arriving this step.
      i0: ``(N,)`` current (pA) arriving this step; it acts from the next step on.
    Returns:
      ``(new_state, spiked)`` with ``spiked`` a bool ``(N,)``.
    """
    s = state
    y3_free = (
        prop.P30 * (s.y0 + prop.I_e)
        + prop.P31_ex * s.dI_ex
        + prop.P32_ex * s.I_ex
        + prop.P31_in * s.dI_in
        + prop.P32_in * s.I_in
        + prop.expm1_tm * s.y3
        + s.y3
    )
    I_ex = prop.P21_ex * s.dI_ex + prop.P11_ex * s.I_ex
    dI_ex = s.dI_ex * prop.P11_ex + prop.psc_ex * w_ex
    I_in = prop.P21_in * s.dI_in + prop.P11_in * s.I_in
    dI_in = s.dI_in * prop.P11_in + prop.psc_in * w_in
    y3, r, spiked = threshold(prop, s, y3_free)
    return LIFState(y3=y3, y0=i0, dI_ex=dI_ex, I_ex=I_ex, dI_in=dI_in, I_in=I_in, r=r), spiked


def lif_step_merged(prop: Propagators, state: LIFState, w, i0) -> tuple[LIFState, jnp.ndarray]:
    """:func:`lif_step` with the two synaptic channels merged, for neurons with ``tau_syn_ex == tau_syn_in``
    (then every ex propagator equals its in twin): ``w`` ``(N,)`` all weights arriving this step (pA, either
    sign); ``dI = dI_ex + dI_in`` and ``I = I_ex + I_in`` are kept in the ex fields, the in fields stay 0.
    The same equations summed in another order: the engine's float32 speed mode, not NEST's arithmetic."""
    s = state
    y3_free = prop.P30 * (s.y0 + prop.I_e) + prop.P31_ex * s.dI_ex + prop.P32_ex * s.I_ex + prop.expm1_tm * s.y3 + s.y3
    I_ex = prop.P21_ex * s.dI_ex + prop.P11_ex * s.I_ex
    dI_ex = s.dI_ex * prop.P11_ex + prop.psc_ex * w
    y3, r, spiked = threshold(prop, s, y3_free)
    return s._replace(y3=y3, y0=i0, dI_ex=dI_ex, I_ex=I_ex, r=r), spiked


def threshold(prop: Propagators, s: LIFState, y3_free):
    """Steps 1 (clamp, refractory hold) and 3 (spike, reset) of the update around a free membrane value:
    returns ``(y3, r, spiked)``."""
    y3_free = jnp.where(y3_free < prop.lower, prop.lower, y3_free)
    free = s.r == 0
    y3 = jnp.where(free, y3_free, s.y3)
    r = jnp.where(free, s.r, s.r - 1)
    spiked = y3 >= prop.theta
    r = jnp.where(spiked, prop.ref_steps, r)
    y3 = jnp.where(spiked, prop.v_reset, y3)
    return y3, r, spiked
