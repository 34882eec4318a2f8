"""Static network description: neurons, synapses (with integer delays), named populations.

A :class:`Network` is plain host-side data (NumPy): it is what the CPG builder produces, what
``interop`` reads from NEST-shaped dictionaries, and what :mod:`cpgjax.sim.engine` compiles into
event-driven device tables. Delays are stored in whole steps of ``resolution`` ms.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .neuron import LIFParams, validate_params


def to_grid(values_ms, resolution: float, *, where: str, noun: str, offgrid: str, round_offgrid: bool = False):
    """Times or delays in ms -> whole steps (float array), rejecting non-finite and off-grid values.

    ``noun`` names the kind in the non-finite message; ``offgrid`` is the off-grid phrase (after "... ms")."""
    v = np.atleast_1d(np.asarray(values_ms, dtype=np.float64))
    if (~np.isfinite(v)).any():
        i = int(np.argmax(~np.isfinite(v)))
        raise ValueError(f"{where}[{i}] = {v[i]} is not a finite {noun}")
    s = v / resolution
    r = np.rint(s)
    if not round_offgrid:
        off = np.abs(s - r) > 1e-6 * np.maximum(1.0, np.abs(s))
        if off.any():
            i = int(np.argmax(off))
            raise ValueError(f"{where}[{i}] = {v[i]} ms {offgrid}")
    return r


def delay_to_steps(delay_ms, resolution: float, *, where: str = "connections['delay']", round_offgrid: bool = False):
    """Convert delays in ms to whole steps; reject values below one step or off the grid (unless rounding)."""
    d = np.atleast_1d(np.asarray(delay_ms, dtype=np.float64))
    steps = to_grid(d, resolution, where=where, noun="delay", round_offgrid=round_offgrid,
                    offgrid=f"is not a multiple of the resolution {resolution} ms" + (
                        "" if where.startswith("CPGConfig") else " (pass round_offgrid=True to round to the grid)"))
    small = steps < 1
    if small.any():
        i = int(np.argmax(small))
        raise ValueError(f"{where}[{i}] = {d[i]} ms is below one step ({resolution} ms); delays must be >= one step")
    return steps.astype(np.int32)


@dataclass
class Network:
    """Neurons and synapses. Synapse arrays are ``(S,)``; ``pre``/``post`` index neurons ``[0, N)``.

    Attributes:
      params: per-neuron parameters ``(N,)`` each.
      pre, post: int32 ``(S,)``. weight: float64 ``(S,)`` pA (> 0 excitatory, <= 0 inhibitory, as NEST).
      delay: int32 ``(S,)`` in steps (>= 1).
      resolution: step ``h`` in ms.
      populations: name -> (start, stop) half-open index range, for addressing and plotting.
    """

    params: LIFParams
    pre: np.ndarray
    post: np.ndarray
    weight: np.ndarray
    delay: np.ndarray
    resolution: float = 0.1
    populations: dict[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.params.n

    @property
    def n_synapses(self) -> int:
        return int(self.pre.shape[0])

    def indices(self, population: str) -> np.ndarray:
        """Neuron indices of a named population."""
        if population not in self.populations:
            raise KeyError(f"unknown population {population!r}; known: {sorted(self.populations)}")
        a, b = self.populations[population]
        return np.arange(a, b)

    def validate(self) -> None:
        validate_params(self.params)
        check_connections(self.pre, self.post, self.weight, self.delay, n_pre=self.n, n_post=self.n)


def check_connections(pre, post, weight, delay, *, n_pre: int, n_post: int, where: str = "connections",
                      pre_name: str = "pre", post_name: str = "post") -> None:
    """Validate synapse arrays: equal lengths, indices in range, finite weights, integer delays >= 1."""
    arrays = {pre_name: pre, post_name: post, "weight": weight, "delay": delay}
    lengths = {k: np.shape(v)[0] if np.ndim(v) == 1 else None for k, v in arrays.items()}
    for k, v in arrays.items():
        if np.ndim(v) != 1:
            raise ValueError(f"{where}[{k!r}] must be a 1-D array, got shape {np.shape(v)}")
    if len(set(lengths.values())) > 1:
        raise ValueError(f"{where}: arrays of unequal length {lengths}")
    for k, n in ((pre_name, n_pre), (post_name, n_post)):
        a = np.asarray(arrays[k])
        if a.size and (not np.issubdtype(a.dtype, np.integer)):
            nonint = a != np.floor(a)
            if nonint.any():
                i = int(np.argmax(nonint))
                raise ValueError(f"{where}[{k!r}][{i}] = {a[i]} is not an integer index")
        bad = (a < 0) | (a >= n)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{where}[{k!r}][{i}] = {a[i]} is out of range [0, {n})")
    w = np.asarray(weight, dtype=np.float64)
    if (~np.isfinite(w)).any():
        i = int(np.argmax(~np.isfinite(w)))
        raise ValueError(f"{where}['weight'][{i}] = {w[i]} is not finite")
    d = np.asarray(delay)
    if (d < 1).any():
        i = int(np.argmax(d < 1))
        raise ValueError(f"{where}['delay'][{i}] = {d[i]} steps; delays must be >= 1 step")


class NetworkBuilder:
    """Accumulates populations and connections, then produces a :class:`Network`."""

    def __init__(self, resolution: float = 0.1):
        self.resolution = float(resolution)
        self._params: list[LIFParams] = []
        self._n = 0
        self.populations: dict[str, tuple[int, int]] = {}
        self._pre: list[np.ndarray] = []
        self._post: list[np.ndarray] = []
        self._w: list[np.ndarray] = []
        self._d: list[np.ndarray] = []

    def add(self, name: str, params: LIFParams) -> np.ndarray:
        """Add a population; returns its global indices."""
        if name in self.populations:
            raise ValueError(f"population {name!r} already exists")
        idx = np.arange(self._n, self._n + params.n)
        self.populations[name] = (self._n, self._n + params.n)
        self._params.append(params)
        self._n += params.n
        return idx

    def connect(self, pre, post, weight, delay_ms) -> None:
        """Add synapses ``pre[i] -> post[i]`` (arrays broadcast against each other); delay in ms."""
        pre, post, weight, delay_ms = np.broadcast_arrays(
            np.asarray(pre), np.asarray(post), np.asarray(weight, np.float64), np.asarray(delay_ms, np.float64)
        )
        self._pre.append(pre.ravel().astype(np.int32))
        self._post.append(post.ravel().astype(np.int32))
        self._w.append(weight.ravel().astype(np.float64))
        self._d.append(delay_to_steps(delay_ms.ravel(), self.resolution))

    def all_to_all(self, pre, post, weight, delay_ms) -> None:
        """Every ``pre`` to every ``post``; ``weight`` a scalar or a ``(len(pre), len(post))`` array."""
        p, q = np.meshgrid(np.asarray(pre), np.asarray(post), indexing="ij")
        self.connect(p, q, np.broadcast_to(weight, p.shape), delay_ms)

    def build(self) -> Network:
        from .neuron import concat_params

        cat = lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)  # noqa: E731
        net = Network(
            params=concat_params(self._params),
            pre=cat(self._pre, np.int32),
            post=cat(self._post, np.int32),
            weight=cat(self._w, np.float64),
            delay=cat(self._d, np.int32),
            resolution=self.resolution,
            populations=dict(self.populations),
        )
        net.validate()
        return net
