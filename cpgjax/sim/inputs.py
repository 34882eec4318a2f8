"""External inputs: spike generators, regular (tonic) drives with rate schedules, Poisson drives, DC.

All inputs are host-side descriptions; :mod:`cpgjax.sim.engine` turns them into per-chunk arrays.
Times are in ms on the simulation grid. A spike generator's spike at time ``t`` carries NEST's stamp
``t / h`` and behaves like a neuron spike emitted in step ``t/h - 1``: over a delay of ``d`` steps it
enters the target's ``dI`` in step ``t/h - 1 + d``. As in NEST, spike times ``<= 0`` are never emitted.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .network import delay_to_steps, to_grid
from ..util.values import is_real


def times_to_stamps(times_ms, resolution: float, *, round_offgrid: bool = False, where: str = "spike_times"):
    """Spike times (ms) -> integer stamps (steps). Off-grid times are an error unless ``round_offgrid``."""
    t = np.atleast_1d(np.asarray(times_ms, dtype=np.float64))
    if t.size == 0:
        return np.zeros(0, np.int64)
    if (~np.isfinite(t)).any():
        i = int(np.argmax(~np.isfinite(t)))
        raise ValueError(f"{where}[{i}] = {t[i]} is not a finite time")
    if (np.diff(t) < 0).any():
        i = int(np.argmax(np.diff(t) < 0)) + 1
        raise ValueError(f"{where}[{i}] = {t[i]} ms: spike times must be sorted in non-descending order")
    r = to_grid(t, resolution, where=where, noun="time", round_offgrid=round_offgrid,
                offgrid=f"is not on the {resolution} ms grid (pass round_offgrid=True to round)")
    return r.astype(np.int64)


@dataclass
class RateSchedule:
    """Piecewise-constant rate (Hz): ``rates[i]`` holds from ``times[i]`` ms (``times[0]`` must be 0)."""

    times: tuple[float, ...] = (0.0,)
    rates: tuple[float, ...] = (250.0,)

    def __post_init__(self):
        for name in ("times", "rates"):
            v = getattr(self, name)
            if not isinstance(v, (tuple, list, np.ndarray)) or not all(is_real(x) for x in v):
                raise ValueError(f"RateSchedule.{name} = {v!r}: expected a list of numbers (for a constant rate: "
                                 "RateSchedule.constant(250.0))")
        t = np.asarray(self.times, np.float64)
        r = np.asarray(self.rates, np.float64)
        if t.shape != r.shape or t.ndim != 1 or t.size == 0:
            raise ValueError(f"RateSchedule: times {self.times} and rates {self.rates} must be equal-length lists")
        if t[0] != 0 or (np.diff(t) <= 0).any():
            raise ValueError(f"RateSchedule.times {self.times} must start at 0 and increase strictly")
        if (~np.isfinite(r)).any() or (r < 0).any():
            raise ValueError(f"RateSchedule.rates {self.rates} must be finite and >= 0 Hz")

    @classmethod
    def constant(cls, rate: float) -> "RateSchedule":
        return cls((0.0,), (float(rate),))

    def per_step(self, n_steps: int, resolution: float, start_step: int = 0) -> np.ndarray:
        """Rate (Hz) in force during each step ``start_step .. start_step + n_steps - 1``, float64 ``(n_steps,)``."""
        t = (np.arange(start_step, start_step + n_steps) + 0.5) * resolution
        i = np.searchsorted(np.asarray(self.times), t, side="right") - 1
        return np.asarray(self.rates, np.float64)[i]


def regular_spike_times(schedule: RateSchedule, t_sim: float, resolution: float, *, jitter: float = 0.0,
                        seed=0) -> np.ndarray:
    """Regular spike train whose instantaneous rate follows ``schedule``: a phase accumulator.

    The phase grows by ``rate * h`` per step; a spike is stamped at the end of each step in which it
    crosses an integer. At a constant rate ``f`` this gives spikes at ``1/f, 2/f, ...`` (rounded up to
    the grid); a rate change acts from the next step on, also in the middle of an inter-spike interval.
    ``jitter`` j in [0, MAX_JITTER]: the crossings are instead the running sum of intervals ``1 + U(-j, j)``
    (in periods), drawn in order from ``seed``: the same mean rate, each interval up to j of a period longer or
    shorter (:class:`RegularDrive` draws the same train chunk by chunk).
    Returns spike times in ms (on the grid), float64.
    """
    n = int(round(t_sim / resolution))
    rate = schedule.per_step(n, resolution)
    if (rate * resolution / 1000.0 > 1.0).any():
        raise ValueError(f"regular drive rate {rate.max()} Hz exceeds one spike per step (1/{resolution} ms)")
    steps, _ = _Crossings(jitter, seed).steps(0, rate * resolution / 1000.0)
    return (steps + 1) * resolution


#: The largest interval jitter of a regular drive (a share of its period): below half a period, intervals stay
#: longer than half a period, so that no two spikes fall in one step at up to half a spike per step.
MAX_JITTER: float = 0.45


class _Crossings:
    """Where a regular drive's phase accumulator spikes: at every integer (``jitter`` 0), or at the running sum
    of intervals ``1 + U(-jitter, jitter)`` drawn in order from ``seed`` (one draw per spike, so a chunked drive
    draws the same train)."""

    def __init__(self, jitter: float = 0.0, seed=0):
        j = float(jitter)
        if not (np.isfinite(j) and 0.0 <= j <= MAX_JITTER):
            raise ValueError(f"regular drive jitter {jitter!r}: expected a share of the period in [0, {MAX_JITTER}]")
        self.j = j
        self.rng = np.random.default_rng(seed) if j else None
        self.next = self._interval() if j else None  # the phase of the next spike (PHASE_UNITS)

    def _interval(self) -> int:
        return int(round((1.0 + float(self.rng.uniform(-self.j, self.j))) * PHASE_UNITS))

    def steps(self, phase0: int, inc: np.ndarray) -> tuple[np.ndarray, int]:
        """From ``phase0`` (an integer, :data:`PHASE_UNITS` per period), add ``inc[k]`` (a share of a period) in
        step k; returns the steps in which a spike falls, and the final phase."""
        phase = int(phase0) + np.cumsum(phase_increments(inc))
        end = int(phase[-1]) if inc.size else int(phase0)
        if not self.j:
            count = np.concatenate([[int(phase0)], phase]) // PHASE_UNITS
            return np.nonzero(np.diff(count) > 0)[0], end
        at = []
        while self.next <= end:
            at.append(self.next)
            self.next += self._interval()
        idx = np.searchsorted(phase, np.asarray(at, np.int64), side="left")
        return np.unique(idx).astype(np.int64), end


#: The regular drive's phase is counted in integers, this many per period: exact sums, so that a train drawn
#: in one piece and one drawn chunk by chunk (live) cross at the same steps however long they run (a float
#: running sum drifted by a step after a few seconds at rates whose period is a whole number of steps). A
#: rate's per-step increment is rounded to 1 / PHASE_UNITS of a period (at most 5e-10 of a period per step).
PHASE_UNITS: int = 10 ** 9


def phase_increments(inc) -> np.ndarray:
    """Per-step phase increments (a share of a period each) in :data:`PHASE_UNITS`, int64."""
    return np.rint(np.asarray(inc, np.float64) * PHASE_UNITS).astype(np.int64)


class RegularDrive:
    """The phase accumulator of :func:`regular_spike_times`, advanced chunk by chunk so that the rate can
    change live: ``advance(n)`` returns the spike times (ms) of the next ``n`` steps at the current ``rate``
    (Hz); a new rate acts from the first step of the next ``advance``. ``jitter``, ``seed``: as
    :func:`regular_spike_times` (the same train at a constant rate)."""

    def __init__(self, rate_hz: float, resolution: float, *, jitter: float = 0.0, seed=0):
        self.h = float(resolution)
        self.rate = rate_hz
        self.step = 0
        self.phase = 0  # PHASE_UNITS per period
        self._crossings = _Crossings(jitter, seed)

    @property
    def rate(self) -> float:
        return self._rate

    @rate.setter
    def rate(self, r: float):
        r = float(r)
        if not (np.isfinite(r) and 0 <= r * self.h / 1000.0 <= 1.0):
            raise ValueError(f"regular drive rate {r} Hz must be in [0, {1000.0 / self.h:g}] (one spike per step)")
        self._rate = r

    def advance(self, n_steps: int) -> np.ndarray:
        idx, self.phase = self._crossings.steps(self.phase, np.full(n_steps, self._rate * self.h / 1000.0))
        times = (self.step + idx + 1) * self.h
        self.step += n_steps
        return times


@dataclass
class SpikeGenerator:
    """NEST ``spike_generator``: spike stamps (steps), connected to ``targets`` with weights and delays."""

    stamps: np.ndarray  # int64 (n_spikes,), each >= 1
    targets: np.ndarray  # int32 (n_conn,)
    weights: np.ndarray  # float64 (n_conn,)
    delays: np.ndarray  # int32 steps (n_conn,)


@dataclass
class PoissonDrive:
    """NEST ``poisson_generator``: an independent Poisson count per target and step, with a rate schedule."""

    schedule: RateSchedule
    targets: np.ndarray  # int32 (n_conn,)
    weights: np.ndarray  # float64 (n_conn,)
    delays: np.ndarray  # int32 steps (n_conn,)


@dataclass
class DCInput:
    """Constant current ``amplitude`` pA into ``targets`` arriving from step ``start/h`` to ``stop/h`` (delay 1 step)."""

    amplitude: float
    targets: np.ndarray
    start: float = 0.0
    stop: float = np.inf


@dataclass
class Inputs:
    """All external inputs of a run."""

    spike_generators: list[SpikeGenerator] = field(default_factory=list)
    poisson: list[PoissonDrive] = field(default_factory=list)
    dc: list[DCInput] = field(default_factory=list)
    horizon_ms: float | None = None  # regular drives were built up to this time (a longer run warns)

    def add_spike_generator(self, times_ms, targets, weight, delay_ms, resolution: float, *,
                            round_offgrid: bool = False) -> None:
        targets = np.atleast_1d(np.asarray(targets, np.int32))
        w = np.broadcast_to(np.asarray(weight, np.float64), targets.shape).copy()
        d = delay_to_steps(np.broadcast_to(np.asarray(delay_ms, np.float64), targets.shape), resolution,
                           where="spike generator delay")
        self.spike_generators.append(
            SpikeGenerator(times_to_stamps(times_ms, resolution, round_offgrid=round_offgrid), targets, w, d)
        )

    def add_regular(self, schedule: RateSchedule, t_sim: float, targets, weight, delay_ms, resolution: float, *,
                    jitter: float = 0.0, seed=0) -> None:
        """A regular drive (one generator) following ``schedule`` for ``t_sim`` ms (``jitter``, ``seed``: see
        :func:`regular_spike_times`)."""
        self.horizon_ms = float(t_sim) if self.horizon_ms is None else max(self.horizon_ms, float(t_sim))
        self.add_spike_generator(regular_spike_times(schedule, t_sim, resolution, jitter=jitter, seed=seed), targets,
                                 weight, delay_ms, resolution)

    def add_poisson(self, schedule: RateSchedule, targets, weight, delay_ms, resolution: float) -> None:
        targets = np.atleast_1d(np.asarray(targets, np.int32))
        w = np.broadcast_to(np.asarray(weight, np.float64), targets.shape).copy()
        d = delay_to_steps(np.broadcast_to(np.asarray(delay_ms, np.float64), targets.shape), resolution,
                           where="poisson delay")
        self.poisson.append(PoissonDrive(schedule, targets, w, d))

    def add_dc(self, amplitude: float, targets, start: float = 0.0, stop: float = np.inf) -> None:
        self.dc.append(DCInput(float(amplitude), np.atleast_1d(np.asarray(targets, np.int32)), start, stop))
