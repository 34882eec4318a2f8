"""The paper's population rate code between motor spikes and joint angles.

``theta_i = n_i / N * pi``: in each window of ``window_ms`` the angle of joint i is the number ``n_i`` of
spikes of its ``N`` motor neurons (paper: N = 25, one spike per neuron at most when encoding), times
``pi / N``. Encoding a trajectory draws, in each window, ``n_i`` distinct neurons of the joint at random
(seeded) and gives each one spike at a random step of the window, as the paper describes.

The count ``n_i`` of each window comes from a quantizer:

* ``"nearest"``: ``n_i = round(theta_i N / pi)``. Round trip error <= pi / (2N) per window, but a slowly
  moving angle is held on one level for many windows: a staircase whose levels are biased (45 deg reads
  43.2 for as long as the angle stays near 45).
* ``"diffuse"``: error diffusion along the windows (first-order sigma-delta): each window rounds the angle
  plus the rounding error carried from the window before. Error <= pi / N per window, and the running sum
  of the decoded angles stays within pi / (2N) of the true running sum: any average over windows (the
  robot's moving average) has no bias. The walking CPG's targets use it (``benchmarks/README.md``: on the
  MuJoCo model the nearest-level staircase cost up to 36% of the walk's speed; the diffused code walks as
  fast as the gait).
* ``"leaky"``: the same, carrying only ``LEAKY_CARRY`` (3/4) of each window's rounding error to the next. Error
  <= (1 + LEAKY_CARRY) pi / (2N) per window. The full carry flips a count between two levels window by window
  wherever the angle rests between them; on the MuJoCo model that flicker walked 1.18x the gait's speed at
  the walking CPG's 250 Hz period and 1.13x at its 500 Hz one, so the code sped up less with the rate than the
  gait does; carrying 3/4 of it walks 1.06x and 1.13x (``benchmarks/README.md``). The shipped walking CPG's
  targets use it.

Conventions: time-major arrays; ``angles`` ``(n_windows, n_joints)`` in radians in [0, pi]. Spike times are
NEST stamps in ms; window w holds stamps in ``(t0 + w W, t0 + (w+1) W]``. Motor neuron j of joint i is
``i * N + j`` (the CPG's ``joint{i}`` populations, relative to the motor pool).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..util.values import is_finite, is_int

#: Time constant (in coding windows) of the moving average of decoded angles used to drive a robot: a new
#: window weighs 1 - exp(-ln 2) = 0.5. Raw per-window angles flicker by a spike or two (7.2 degrees each).
SMOOTHING_WINDOWS: float = 1.0 / np.log(2.0)
#: How a window's angle becomes a spike count (:meth:`PopulationCode.counts_of`).
QUANTIZERS: tuple[str, ...] = ("nearest", "diffuse", "leaky")
#: the share of a window's rounding error that ``quantizer="leaky"`` carries to the next window
LEAKY_CARRY: float = 0.75


@dataclass(frozen=True)
class PopulationCode:
    n_joints: int = 8
    neurons_per_joint: int = 25
    window_ms: float = 20.0
    resolution: float = 0.1

    def __post_init__(self):
        for name in ("n_joints", "neurons_per_joint"):
            v = getattr(self, name)
            if not is_int(v):
                raise ValueError(f"PopulationCode.{name} = {v!r}: expected an integer >= 1")
        for name in ("window_ms", "resolution"):
            v = getattr(self, name)
            if not is_finite(v):
                raise ValueError(f"PopulationCode.{name} = {v!r}: expected a finite time in ms")
        if self.n_joints < 1 or self.neurons_per_joint < 1:
            raise ValueError(f"PopulationCode: n_joints = {self.n_joints} and neurons_per_joint = "
                             f"{self.neurons_per_joint} must be >= 1")
        if not (self.resolution > 0 and self.window_ms >= self.resolution):
            raise ValueError(f"PopulationCode.window_ms = {self.window_ms} ms is shorter than the grid "
                             f"step {self.resolution} ms")
        steps = self.window_ms / self.resolution
        if abs(steps - round(steps)) > 1e-9 * steps:
            raise ValueError(f"PopulationCode.window_ms = {self.window_ms} ms is not a multiple of the grid "
                             f"step {self.resolution} ms")

    @classmethod
    def of(cls, cpg_config, **kw) -> "PopulationCode":
        """The code of a CPG's motor pool: its joints, neurons per joint and grid (``kw``: e.g. ``window_ms``)."""
        return cls(n_joints=cpg_config.n_joints, neurons_per_joint=cpg_config.neurons_per_joint,
                   resolution=cpg_config.resolution, **kw)

    @property
    def n_neurons(self) -> int:
        return self.n_joints * self.neurons_per_joint

    @property
    def window_steps(self) -> int:
        return int(round(self.window_ms / self.resolution))

    def counts_of(self, angles, quantizer: str = "nearest") -> np.ndarray:
        """Spike counts ``(n_windows, n_joints)`` encoding ``angles`` (validated), by ``quantizer``:
        ``"nearest"`` (each window rounded to the nearest count), ``"diffuse"`` (error diffusion along the
        windows, joint by joint; counts stay in ``[0, N]``) or ``"leaky"`` (the same, carrying ``LEAKY_CARRY``
        of each error)."""
        if quantizer not in QUANTIZERS:
            raise ValueError(f"quantizer = {quantizer!r}: expected one of {list(QUANTIZERS)}")
        a = np.asarray(angles, np.float64)
        if a.ndim != 2 or a.shape[1] != self.n_joints:
            raise ValueError(f"angles must have shape (n_windows, {self.n_joints}), got {a.shape}")
        bad = ~np.isfinite(a) | (a < 0) | (a > np.pi)
        if bad.any():
            w, j = np.argwhere(bad)[0]
            raise ValueError(f"angles[{w}, {j}] = {a[w, j]} rad is outside [0, pi]")
        x = a / np.pi * self.neurons_per_joint
        if quantizer == "nearest":
            return np.rint(x).astype(np.int64)
        carry = 1.0 if quantizer == "diffuse" else LEAKY_CARRY
        out = np.empty(x.shape, np.int64)
        err = np.zeros(self.n_joints)
        for w in range(x.shape[0]):  # the carried error is within +-1/2, so counts stay in [0, N]
            v = x[w] + err
            out[w] = np.clip(np.rint(v), 0, self.neurons_per_joint)
            err = carry * (v - out[w])
        return out

    def encode(self, angles, *, seed: int = 0, t0: float = 0.0, margin_ms: float = 0.0,
               placement: str = "random", quantizer: str = "nearest") -> tuple[np.ndarray, np.ndarray]:
        """Target spikes ``(neurons, times)`` for a trajectory ``(n_windows, n_joints)``, sorted by time.

        ``margin_ms``: the random step of each spike is drawn at least this far from both edges of its window
        (0: anywhere in it, as the paper). Decoding counts spikes per window, so a spike a little off its
        desired time still decodes the same unless it crosses an edge; with a margin, two spikes of one neuron
        in consecutive windows are also ``2 * margin_ms`` apart at least (past the refractory period).

        ``placement="even"``: instead, the ``n`` spikes of a window lie evenly spaced in it, inside its margins
        (the k-th at ``(k + 1/2) / n`` of the span from ``margin_ms`` to ``window_ms - margin_ms``, on the grid),
        and go to the joint's neurons in turn, in a seeded random order that carries on from window to window.
        Any span of one window's length then holds the angle's count to within about one spike (a decoder need
        not be aligned to the windows: the random placement's count in a span straddling two windows is a
        draw, frozen into the target and so repeated every cycle), and each neuron fires every ``N`` spikes of
        its joint.

        ``quantizer``: how each window's count is chosen (:meth:`counts_of`)."""
        if placement not in ("random", "even"):
            raise ValueError(f"placement = {placement!r}: expected 'random' or 'even'")
        counts = self.counts_of(angles, quantizer)
        if not (is_finite(margin_ms) and 0 <= 2 * margin_ms < self.window_ms):
            raise ValueError(f"margin_ms = {margin_ms!r}: expected 0 <= margin < window_ms / 2 = "
                             f"{self.window_ms / 2:g} ms")
        rng = np.random.default_rng(seed)
        N, S = self.neurons_per_joint, self.window_steps
        neurons, stamps = [], []
        lo = int(round(margin_ms / self.resolution))
        order = [rng.permutation(N) for _ in range(self.n_joints)] if placement == "even" else None
        nxt = np.zeros(self.n_joints, np.int64)  # "even": the next neuron in turn, per joint
        for w, row in enumerate(counts):
            for j, c in enumerate(row):
                if not c:
                    continue
                if placement == "even":
                    neurons.append(j * N + order[j][(nxt[j] + np.arange(c)) % N])
                    nxt[j] += c
                    span = S - 2 * lo
                    stamps.append(w * S + lo + np.clip(np.rint((np.arange(c) + 0.5) / c * span), 1, span).astype(np.int64))
                else:
                    neurons.append(j * N + rng.choice(N, size=c, replace=False))
                    stamps.append(w * S + 1 + lo + rng.integers(0, S - 2 * lo, size=c))
        if not neurons:
            return np.zeros(0, np.int64), np.zeros(0)
        nn, st = np.concatenate(neurons), np.concatenate(stamps)
        o = np.lexsort((nn, st))
        return nn[o], t0 + st[o] * self.resolution

    def window_of(self, times, t0: float = 0.0) -> np.ndarray:
        """Window index of each spike stamp."""
        steps = np.rint((np.asarray(times, np.float64) - t0) / self.resolution).astype(np.int64)
        return (steps - 1) // self.window_steps

    def decode(self, neurons, times, n_windows: int, *, t0: float = 0.0, smoothing: float | None = None):
        """Angles ``(n_windows, n_joints)`` from motor spikes (``neurons`` relative to the motor pool).

        Counts above N are clipped (an angle never exceeds pi). ``smoothing``: optional time constant in
        windows of an exponential moving average over windows (``None``: raw per-window angles).
        """
        neurons = np.asarray(neurons, np.int64)
        if ((neurons < 0) | (neurons >= self.n_neurons)).any():
            i = int(np.argmax((neurons < 0) | (neurons >= self.n_neurons)))
            raise ValueError(f"neurons[{i}] = {neurons[i]} is out of range [0, {self.n_neurons})")
        w = self.window_of(times, t0)
        m = (w >= 0) & (w < n_windows)
        counts = np.zeros((n_windows, self.n_joints), np.int64)
        np.add.at(counts, (w[m], neurons[m] // self.neurons_per_joint), 1)
        theta = self.angles_of(counts)
        return self.smooth(theta, smoothing)[0]

    def smooth(self, theta, smoothing: float | None, last=None):
        """The exponential moving average of angles over windows (time-major ``(n, n_joints)``), with time
        constant ``smoothing`` windows (None or 0: unchanged), starting from ``last`` (``(n_joints,)``; None: the
        first row). Returns ``(smoothed, last row)``: pass the last row to continue a stream chunk by chunk."""
        theta = np.array(theta, np.float64)
        alpha = self.smoothing_alpha(smoothing)
        if alpha is None or not len(theta):
            return theta, (theta[-1] if len(theta) else last)
        acc = theta[0] if last is None else np.asarray(last, np.float64)
        for k in range(len(theta)):
            acc = acc + alpha * (theta[k] - acc)
            theta[k] = acc
        return theta, acc

    def angles_of(self, counts) -> np.ndarray:
        """Angles (radians) of spike counts per joint (any shape): ``min(n, N) / N * pi``."""
        return np.minimum(np.asarray(counts), self.neurons_per_joint) / self.neurons_per_joint * np.pi

    def angles_in(self, neurons, times, t0: float, t1: float) -> np.ndarray:
        """Angles ``(n_joints,)`` (radians) of the spikes with stamps in ``(t0, t1]``: a window of any length
        (a decoder whose window follows the CPG's period)."""
        neurons, times = np.asarray(neurons, np.int64), np.asarray(times, np.float64)
        sel = (times > t0) & (times <= t1)
        return self.angles_of(np.bincount(neurons[sel] // self.neurons_per_joint, minlength=self.n_joints))

    @staticmethod
    def smoothing_alpha(smoothing: float | None) -> float | None:
        """Weight of a new window in the exponential moving average of time constant ``smoothing`` windows
        (None or 0: no smoothing)."""
        if not smoothing:
            return None
        if smoothing < 0:
            raise ValueError(f"smoothing = {smoothing} windows must be >= 0")
        return 1.0 - np.exp(-1.0 / smoothing)
