"""Errors between desired and actual spike trains (host NumPy; times in ms).

Spike shift: desired and actual spikes of one neuron are matched one to one; the shift of a pair is
``|t_actual - t_desired|``. Unmatched desired spikes are *missed*, unmatched actual spikes *extra*.

* ``matching="optimal"`` (default): the matching of ``min(n_d, n_a)`` pairs with the smallest summed shift
  (scipy's ``linear_sum_assignment``; with equal counts it is the time-ordered matching).
* ``matching="greedy"``: the authors' rule: each desired spike, in time order, takes the nearest actual
  spike not used yet.

The *mean spike shift* of a neuron, target or batch is the mean over its matched pairs (missed and extra
spikes are reported as counts, not folded into the shift; :func:`shift_error` adds the authors' penalty
when asked). Also the authors' *performance index* (sum over 2 ms steps of the L2 norm over neurons of the
difference of the exponentially filtered, tau = 3 ms, actual and desired trains) and the van Rossum
distance (``D^2 = (1/tau) int (f_a - f_d)^2 dt`` with the causal exponential kernel, closed form).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment


class NeuronMatch(NamedTuple):
    shifts: np.ndarray  # (pairs,) |t_a - t_d| of the matched pairs
    missed: int
    extra: int


def match(desired, actual, matching: str = "optimal") -> NeuronMatch:
    """Match the spikes of one neuron (1-D arrays of times)."""
    d = np.sort(np.asarray(desired, np.float64))
    a = np.sort(np.asarray(actual, np.float64))
    if matching not in ("optimal", "greedy"):
        raise ValueError(f"matching = {matching!r}; expected 'optimal' or 'greedy'")
    if d.size == 0 or a.size == 0:
        return NeuronMatch(np.zeros(0), int(d.size), int(a.size))
    if matching == "optimal":
        if d.size == a.size:
            sh = np.abs(a - d)
        else:
            r, c = linear_sum_assignment(np.abs(d[:, None] - a[None, :]))
            sh = np.abs(d[r] - a[c])
    else:
        used = np.zeros(a.size, bool)
        sh = []
        for t in d:
            free = np.nonzero(~used)[0]
            if not free.size:
                break
            j = free[np.argmin(np.abs(a[free] - t))]
            used[j] = True
            sh.append(abs(a[j] - t))
        sh = np.asarray(sh)
    n = sh.size
    return NeuronMatch(sh, int(d.size - n), int(a.size - n))


class PoolErrors(NamedTuple):
    """Errors of one target (one pool, one cycle)."""

    n_neurons: int
    right: int  # neurons with the desired spike count
    shifts: np.ndarray  # all matched shifts (ms)
    missed: int
    extra: int
    n_desired: int

    @property
    def mean_shift_ms(self) -> float:
        return float(self.shifts.mean()) if self.shifts.size else 0.0

    def learned(self, tol_ms: float = 3.0) -> bool:
        return self.right == self.n_neurons and self.mean_shift_ms <= tol_ms


def pool_errors(desired: list, actual: list, matching: str = "optimal") -> PoolErrors:
    """``desired``, ``actual``: per neuron, arrays of spike times."""
    if len(desired) != len(actual):
        raise ValueError(f"{len(desired)} desired trains but {len(actual)} actual ones")
    sh, mi, ex, right, nd = [], 0, 0, 0, 0
    for d, a in zip(desired, actual):
        m = match(d, a, matching)
        sh.append(m.shifts)
        mi += m.missed
        ex += m.extra
        right += int(len(d) == len(a))
        nd += len(d)
    return PoolErrors(len(desired), right, np.concatenate(sh) if sh else np.zeros(0), mi, ex, nd)


def shift_error(e: PoolErrors, penalty_ms: float | None = None) -> float:
    """Mean shift over matched pairs; with ``penalty_ms``, every missed or extra spike counts as a pair of
    that shift (the authors penalised unmatched spikes)."""
    if penalty_ms is None:
        return e.mean_shift_ms
    n = e.shifts.size + e.missed + e.extra
    return float((e.shifts.sum() + penalty_ms * (e.missed + e.extra)) / max(n, 1))


def _filtered(times, t_grid, tau):
    t = np.asarray(times, np.float64)
    if t.size == 0:
        return np.zeros_like(t_grid)
    dt = t_grid[:, None] - t[None, :]
    return np.where(dt >= 0, np.exp(-np.clip(dt, 0, None) / tau), 0.0).sum(1)


def performance_index(desired: list, actual: list, cycle_ms: float, *, step_ms: float = 2.0, tau: float = 3.0) -> float:
    """The authors' index: sum over steps of ``step_ms`` of the L2 norm (over neurons) of the difference of the
    filtered actual and desired trains."""
    grid = np.arange(0.0, cycle_ms + 1e-9, step_ms)
    diff = np.stack([_filtered(a, grid, tau) - _filtered(d, grid, tau) for d, a in zip(desired, actual)])
    return float(np.linalg.norm(diff, axis=0).sum())


def van_rossum(desired, actual, tau: float = 3.0) -> float:
    """Van Rossum distance of two spike trains (closed form; 0 for identical trains)."""
    d = np.asarray(desired, np.float64)
    a = np.asarray(actual, np.float64)
    k = lambda x, y: np.exp(-np.abs(x[:, None] - y[None, :]) / tau).sum() if x.size and y.size else 0.0  # noqa: E731
    v = 0.5 * (k(d, d) + k(a, a) - 2.0 * k(d, a))
    return float(np.sqrt(max(v, 0.0)))


def aggregate(errors: list) -> dict:
    """Batch figures over a list of :class:`PoolErrors` (one per target, or per target and cycle)."""
    shifts = np.concatenate([e.shifts for e in errors]) if errors else np.zeros(0)
    n = sum(e.n_neurons for e in errors)
    nd = sum(e.n_desired for e in errors)
    return {
        "mean_shift_ms": float(shifts.mean()) if shifts.size else None,
        "median_shift_ms": float(np.median(shifts)) if shifts.size else None,
        "share_neurons_right": sum(e.right for e in errors) / max(n, 1),
        "share_spikes_within_1ms": float(np.sum(shifts <= 1.0 + 1e-9)) / max(nd, 1),
        "missed_rate": sum(e.missed for e in errors) / max(nd, 1),
        "extra_rate": sum(e.extra for e in errors) / max(nd, 1),
    }
