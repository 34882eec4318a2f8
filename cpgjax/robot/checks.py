"""Guards before anything moves: servo commands that are not what a user meant are refused with a clear error
before a frame is streamed or a preview rendered ("nothing moves a servo that the user did not ask
for").

* :func:`plausible_commands`: degrees, not radians; not every joint parked at a range end; with
  ``need_motion``, some joint must move (a source with no rhythm, e.g. no motor spikes, decodes to a robot
  frozen at 0 degrees, which is a range end, not neutral 45).
* :func:`load_spikes`: a motor-spike file (``.npz`` with ``neurons`` and ``times`` in ms), checked.
"""
from __future__ import annotations

import os
import zipfile

import numpy as np

from . import allbot


def plausible_commands(cmd, where: str, *, need_motion: bool = False) -> np.ndarray:
    """``cmd`` ``(T, 8)`` degrees, checked; returns it as float64. Raises ValueError naming ``where``."""
    c = np.asarray(cmd, np.float64)
    if c.ndim != 2 or c.shape[1] != 8 or c.shape[0] < 1:
        raise ValueError(f"{where}: servo commands must have shape (T >= 1, 8), got {c.shape}")
    if (~np.isfinite(c)).any():
        r, j = np.argwhere(~np.isfinite(c))[0]
        raise ValueError(f"{where}: row {r}, servo {j} ({allbot.SERVO_NAMES[j]}) = {c[r, j]} is not finite")
    lo, hi = allbot.SERVO_RANGE_DEG
    peak = float(np.abs(c).max())
    if 0 < peak <= 2 * np.pi + 1e-9:
        raise ValueError(f"{where}: every angle lies within +-{peak:.3g}; these look like radians. Servo commands "
                         f"are degrees in [{lo:g}, {hi:g}] (neutral {allbot.NEUTRAL_DEG:g})")
    at_end = (c <= lo + 0.5) | (c >= hi - 0.5)
    if at_end.mean() > 0.75:
        raise ValueError(f"{where}: {100 * at_end.mean():.0f}% of the commands put a joint at the end of its range "
                         f"({lo:g} or {hi:g} degrees; neutral is {allbot.NEUTRAL_DEG:g}): refusing to drive the servos "
                         "there")
    if need_motion and float(np.ptp(c, axis=0).max()) < 1.0:
        raise ValueError(f"{where}: no joint moves by as much as 1 degree over {c.shape[0]} ticks (no rhythm): "
                         "nothing to play")
    return c


def load_spikes(path: str, n_neurons: int, t_end_ms: float | None = None):
    """``(neurons int64 (S,), times float64 (S,) ms)`` from an ``.npz`` with arrays ``neurons`` (index within
    the motor pool) and ``times`` (ms). Every way the file can be wrong is a ValueError naming it."""
    what = f"spike file {path!r}"
    expect = "an .npz with 1-D arrays 'neurons' (motor neuron index) and 'times' (ms) of equal length"
    if not os.path.isfile(path):
        raise ValueError(f"{what}: no such file (expected {expect})")
    if os.path.splitext(path)[1].lower() != ".npz":
        raise ValueError(f"{what}: expected {expect}; got a {os.path.splitext(path)[1] or 'suffix-less'} file")
    if os.path.getsize(path) == 0:
        raise ValueError(f"{what}: the file is empty (0 bytes); expected {expect}")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{what}: not an .npz archive (an .npz is a zip of .npy arrays); expected {expect}")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("neurons", "times") if k not in z.files]
            if missing:
                raise ValueError(f"{what}: no array {missing[0]!r} (has {z.files}); expected {expect}")
            neurons, times = np.asarray(z["neurons"]), np.asarray(z["times"])
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise ValueError(f"{what}: cannot be read ({type(e).__name__}: {e})") from None
    if neurons.ndim != 1 or times.ndim != 1 or neurons.shape != times.shape:
        raise ValueError(f"{what}: 'neurons' {neurons.shape} and 'times' {times.shape} must be 1-D and equally long")
    if neurons.size == 0:
        raise ValueError(f"{what}: holds no spikes: nothing to play")
    if not np.issubdtype(neurons.dtype, np.integer):
        if not (np.issubdtype(neurons.dtype, np.floating) and np.all(neurons == np.round(neurons))):
            raise ValueError(f"{what}: 'neurons' must be integer indices, got {neurons.dtype}")
    neurons = neurons.astype(np.int64)
    bad = (neurons < 0) | (neurons >= n_neurons)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{what}: neurons[{i}] = {neurons[i]} is outside the motor pool [0, {n_neurons})")
    if not np.issubdtype(times.dtype, np.number):
        raise ValueError(f"{what}: 'times' must be numbers (ms), got {times.dtype}")
    times = times.astype(np.float64)
    bad = ~np.isfinite(times) | (times < 0)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{what}: times[{i}] = {times[i]} ms; expected finite times >= 0 ms")
    if t_end_ms is not None and t_end_ms >= 1000 and times.max() < 0.01 * t_end_ms:
        raise ValueError(f"{what}: every spike lies before {times.max():.3g} ms of a {t_end_ms:g} ms preview; "
                         "times must be in ms (are these seconds?)")
    return neurons, times
