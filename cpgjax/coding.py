"""The paper's population rate code between motor spikes and joint angles.

``theta_i = n_i / N * pi``: in each window of ``window_ms`` the angle of joint i is the number ``n_i`` of
spikes of its ``N`` motor neurons (paper: N = 25, one spike per neuron at most when encoding), times
``pi / N``. Encoding a trajectory draws, in each window, ``n_i = round(theta_i N / pi)`` distinct neurons of
the joint at random (seeded) and gives each one spike at a random step of the window, as the paper
describes. Round trip error <= pi / (2N) per window.

Conventions: time-major arrays; ``angles`` ``(n_windows, n_joints)`` in radians in [0, pi]. Spike times are
NEST stamps in ms; window w holds stamps in ``(t0 + w W, t0 + (w+1) W]``. Motor neuron j of joint i is
``i * N + j`` (the CPG's ``joint{i}`` populations, relative to the motor pool).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .values import is_finite, is_int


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

    @property
    def n_neurons(self) -> int:
        return self.n_joints * self.neurons_per_joint

    @property
    def window_steps(self) -> int:
        return int(round(self.window_ms / self.resolution))

    def counts_of(self, angles) -> np.ndarray:
        """Spike counts ``(n_windows, n_joints)`` encoding ``angles`` (validated, rounded to the nearest)."""
        a = np.asarray(angles, np.float64)
        if a.ndim != 2 or a.shape[1] != self.n_joints:
            raise ValueError(f"angles must have shape (n_windows, {self.n_joints}), got {a.shape}")
        bad = ~np.isfinite(a) | (a < 0) | (a > np.pi)
        if bad.any():
            w, j = np.argwhere(bad)[0]
            raise ValueError(f"angles[{w}, {j}] = {a[w, j]} rad is outside [0, pi]")
        return np.rint(a / np.pi * self.neurons_per_joint).astype(np.int64)

    def encode(self, angles, *, seed: int = 0, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Target spikes ``(neurons, times)`` for a trajectory ``(n_windows, n_joints)``, sorted by time."""
        counts = self.counts_of(angles)
        rng = np.random.default_rng(seed)
        N, S = self.neurons_per_joint, self.window_steps
        neurons, stamps = [], []
        for w, row in enumerate(counts):
            for j, c in enumerate(row):
                if c:
                    neurons.append(j * N + rng.choice(N, size=c, replace=False))
                    stamps.append(w * S + 1 + rng.integers(0, S, size=c))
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
        theta = np.minimum(counts, self.neurons_per_joint) / self.neurons_per_joint * np.pi
        alpha = self.smoothing_alpha(smoothing)
        if alpha is not None:
            out = np.empty_like(theta)
            acc = theta[0] if len(theta) else None
            for k in range(len(theta)):
                acc = acc + alpha * (theta[k] - acc)
                out[k] = acc
            theta = out
        return theta

    @staticmethod
    def smoothing_alpha(smoothing: float | None) -> float | None:
        """Weight of a new window in the exponential moving average of time constant ``smoothing`` windows
        (None or 0: no smoothing)."""
        if not smoothing:
            return None
        if smoothing < 0:
            raise ValueError(f"smoothing = {smoothing} windows must be >= 0")
        return 1.0 - np.exp(-1.0 / smoothing)
