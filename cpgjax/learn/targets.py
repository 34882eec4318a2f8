"""Desired motor spike patterns: random targets in the paper's sense, user targets from arrays or files.

A batch of ``B`` targets is a flat event list (:class:`Targets`), the format ``cpgjax train --targets``
reads and other tools write:

* ``n_motor`` int ``(B,)``: pool size of each target;
* ``target``, ``neuron`` int ``(E,)``: which target, and the neuron's index within that target's pool;
* ``time_ms`` float ``(E,)``: desired spike time, ms from the cycle's time 0 (the stamp of the cycle's
  first H0 spike), on the 0.1 ms grid (rounded to it on loading).

Files: ``.npz`` with those four arrays; ``.json`` with the same four keys (lists); ``.csv`` with columns
``target,neuron,time_ms`` and one ``# n_motor: 5 12 ...`` comment line (or ``n_motor`` taken as the largest
neuron index + 1 of each target when absent).
"""
from __future__ import annotations

import csv
import json
import os
from typing import NamedTuple

import numpy as np

REFRACTORY_MS = 2.0  # the motor neurons' t_ref (NEST default): two desired spikes must be further apart


class Targets(NamedTuple):
    """A batch of desired spike patterns (host NumPy): see the module docstring."""

    n_motor: np.ndarray  # (B,) int64
    target: np.ndarray  # (E,) int64
    neuron: np.ndarray  # (E,) int64
    time_ms: np.ndarray  # (E,) float64

    @property
    def n_targets(self) -> int:
        return int(self.n_motor.size)

    def of(self, b: int) -> list[np.ndarray]:
        """Desired times of each neuron of target ``b`` (a list of sorted arrays, one per neuron)."""
        m = self.target == b
        nn, tt = self.neuron[m], self.time_ms[m]
        return [np.sort(tt[nn == i]) for i in range(int(self.n_motor[b]))]

    def select(self, idx) -> "Targets":
        """The targets ``idx`` (renumbered 0..len(idx)-1)."""
        idx = np.asarray(idx, np.int64)
        pos = np.full(self.n_targets, -1)
        pos[idx] = np.arange(idx.size)
        m = pos[self.target] >= 0
        return Targets(self.n_motor[idx].copy(), pos[self.target[m]], self.neuron[m].copy(), self.time_ms[m].copy())


def random_targets(n_targets: int, cycle_ms: float, *, seed: int, pool_sizes=(5, 250), spikes_per_neuron=(1, 3),
                   min_gap_ms: float = 5.0, start_ms: float = 0.0, resolution: float = 0.1) -> Targets:
    """Random targets as the paper's: per motor neuron a number of desired spikes drawn uniformly from
    ``spikes_per_neuron`` (inclusive), at times uniform over the cycle ``(start_ms, cycle_ms]`` on the grid,
    with at least ``min_gap_ms`` between two spikes of a neuron (>= the refractory period). Pool sizes:
    a tuple ``(low, high)`` draws uniform integers in that range (inclusive), whatever ``n_targets`` is; a list or
    array gives one size per target (length ``n_targets``) and an integer one size for all."""
    if n_targets < 1:
        raise ValueError(f"n_targets = {n_targets} must be >= 1")
    if not (np.isfinite(cycle_ms) and cycle_ms > start_ms >= 0):
        raise ValueError(f"cycle_ms = {cycle_ms} must be finite and > start_ms = {start_ms} >= 0")
    if min_gap_ms < REFRACTORY_MS:
        raise ValueError(f"min_gap_ms = {min_gap_ms} is below the refractory period {REFRACTORY_MS} ms")
    lo, hi = int(spikes_per_neuron[0]), int(spikes_per_neuron[-1])
    if not 0 <= lo <= hi:
        raise ValueError(f"spikes_per_neuron = {spikes_per_neuron}: expected 0 <= low <= high")
    if hi * min_gap_ms >= cycle_ms - start_ms:
        raise ValueError(f"{hi} spikes {min_gap_ms} ms apart do not fit in a {cycle_ms - start_ms} ms cycle")
    rng = np.random.default_rng(seed)
    ps = np.asarray(pool_sizes, np.int64)
    if isinstance(pool_sizes, tuple):
        if ps.size != 2 or ps[0] > ps[1]:
            raise ValueError(f"pool_sizes = {pool_sizes}: a tuple is a range (low, high) with low <= high; pass a "
                             "list for one size per target")
        sizes = rng.integers(ps[0], ps[1] + 1, n_targets)
    else:
        sizes = np.broadcast_to(ps, (n_targets,)).copy() if ps.size in (1, n_targets) and ps.ndim <= 1 else None
        if sizes is None:
            raise ValueError(f"pool_sizes = {pool_sizes}: expected a range tuple (low, high), or a list of one size "
                             f"per target ({n_targets})")
    if (sizes < 1).any():
        raise ValueError(f"pool sizes must be >= 1; got {sizes.min()}")
    g0, g1 = int(np.floor(start_ms / resolution)) + 1, int(np.floor(cycle_ms / resolution + 1e-9))
    gap = int(np.ceil(min_gap_ms / resolution - 1e-9))
    tgt, neu, tim = [], [], []
    for b, M in enumerate(sizes):
        for i in range(int(M)):
            k = int(rng.integers(lo, hi + 1))
            while k:  # rejection: uniform over the cycle, conditioned on the gaps
                st = np.sort(rng.integers(g0, g1 + 1, k))
                if k == 1 or np.diff(st).min() >= gap:
                    break
            if k:
                tgt.append(np.full(k, b))
                neu.append(np.full(k, i))
                tim.append(st * resolution)
    cat = lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)  # noqa: E731
    return Targets(sizes.astype(np.int64), cat(tgt, np.int64), cat(neu, np.int64), np.round(cat(tim, np.float64), 10))


def validate(t: Targets, *, cycle_ms: float | None = None, refractory_ms: float = REFRACTORY_MS,
             where: str = "targets", max_pool: int | None = None) -> Targets:
    """Check a batch; raise ``ValueError`` naming the first offending entry. Returns the batch with times on
    the grid and arrays as int64/float64."""
    n_motor = np.asarray(t.n_motor)
    arrs = {"target": np.asarray(t.target), "neuron": np.asarray(t.neuron), "time_ms": np.asarray(t.time_ms)}
    if n_motor.ndim != 1 or n_motor.size == 0:
        raise ValueError(f"{where}: 'n_motor' must be a non-empty 1-D array (one pool size per target), got shape "
                         f"{n_motor.shape}")
    for k, v in arrs.items():
        if v.ndim != 1:
            raise ValueError(f"{where}: {k!r} must be a 1-D array, got shape {v.shape}")
    lens = {k: v.size for k, v in arrs.items()}
    if len(set(lens.values())) > 1:
        raise ValueError(f"{where}: 'target', 'neuron' and 'time_ms' must have equal lengths, got {lens}")
    for k in ("target", "neuron"):
        v = arrs[k]
        if v.size and not np.issubdtype(v.dtype, np.integer):
            bad = ~np.isfinite(v.astype(np.float64)) | (v != np.round(v))
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"{where}: {k}[{i}] = {v[i]} is not an integer")
    if not np.issubdtype(n_motor.dtype, np.integer):
        bad = ~np.isfinite(n_motor.astype(np.float64)) | (n_motor != np.round(n_motor))
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{where}: n_motor[{i}] = {n_motor[i]} is not an integer")
    n_motor = n_motor.astype(np.int64)
    bad = n_motor < 1
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{where}: n_motor[{i}] = {n_motor[i]}: target {i} has an empty pool (need >= 1 neuron)")
    if max_pool is not None and (n_motor > max_pool).any():
        i = int(np.argmax(n_motor > max_pool))
        raise ValueError(f"{where}: n_motor[{i}] = {n_motor[i]} exceeds the largest pool supported ({max_pool})")
    tg, nn = arrs["target"].astype(np.int64), arrs["neuron"].astype(np.int64)
    tm = arrs["time_ms"].astype(np.float64)
    bad = (tg < 0) | (tg >= n_motor.size)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{where}: target[{i}] = {tg[i]} is outside [0, {n_motor.size}) (there are "
                         f"{n_motor.size} targets)")
    bad = (nn < 0) | (nn >= n_motor[tg])
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{where}: entry {i}: neuron {nn[i]} is outside target {tg[i]}'s pool [0, {n_motor[tg[i]]})")
    bad = ~np.isfinite(tm)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{where}: time_ms[{i}] = {tm[i]} is not a finite time")
    hi = np.inf if cycle_ms is None else cycle_ms
    bad = (tm <= 0) | (tm > hi)
    if bad.any():
        i = int(np.argmax(bad))
        rng_txt = f"(0, {cycle_ms:g}] ms (the cycle)" if cycle_ms is not None else "> 0 ms"
        raise ValueError(f"{where}: time_ms[{i}] = {tm[i]} (target {tg[i]}, neuron {nn[i]}) is outside {rng_txt}")
    tm = np.round(tm / 0.1) * 0.1
    o = np.lexsort((tm, nn, tg))
    same = (tg[o][1:] == tg[o][:-1]) & (nn[o][1:] == nn[o][:-1])
    close = same & (np.diff(tm[o]) <= refractory_ms + 1e-9)
    if close.any():
        j = int(np.argmax(close))
        i0, i1 = int(o[j]), int(o[j + 1])
        raise ValueError(f"{where}: entries {i0} and {i1} (target {tg[i0]}, neuron {nn[i0]}) at {tm[i0]:g} and "
                         f"{tm[i1]:g} ms are closer than the refractory period {refractory_ms} ms")
    return Targets(n_motor, tg, nn, np.round(tm, 10))


def save(path: str, t: Targets) -> None:
    """Write ``.npz``, ``.json`` or ``.csv`` (by the file's extension)."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npz":
        np.savez(path, n_motor=t.n_motor, target=t.target, neuron=t.neuron, time_ms=t.time_ms)
    elif ext == ".json":
        with open(path, "w") as f:
            json.dump({k: np.asarray(v).tolist() for k, v in t._asdict().items()}, f)
    elif ext == ".csv":
        with open(path, "w", newline="") as f:
            f.write("# n_motor: " + " ".join(str(int(x)) for x in t.n_motor) + "\n")
            w = csv.writer(f)
            w.writerow(["target", "neuron", "time_ms"])
            for row in zip(t.target, t.neuron, t.time_ms):
                w.writerow([int(row[0]), int(row[1]), f"{row[2]:.1f}"])
    else:
        raise ValueError(f"{path}: unknown target file type {ext!r}; expected .npz, .json or .csv")


def load(path: str, *, cycle_ms: float | None = None) -> Targets:
    """Read and validate a target file (errors name the file and the entry)."""
    ext = os.path.splitext(path)[1].lower()
    if not os.path.isfile(path):
        raise ValueError(f"{path}: no such target file")
    if os.path.getsize(path) == 0:
        raise ValueError(f"{path}: the file is empty")
    fields = ("n_motor", "target", "neuron", "time_ms")
    try:
        if ext == ".npz":
            import zipfile

            if not zipfile.is_zipfile(path):
                raise ValueError(f"{path}: not a valid .npz target file (not a zip archive as numpy.savez writes)")
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in fields if k not in z.files]
                if missing:
                    raise ValueError(f"{path}: missing array(s) {missing}; an .npz target file holds {list(fields)}")
                d = {k: z[k] for k in fields}
        elif ext == ".json":
            with open(path) as f:
                raw = json.load(f)
            if not isinstance(raw, dict):
                raise ValueError(f"{path}: expected a JSON object with keys {list(fields)}")
            missing = [k for k in fields if k not in raw]
            if missing:
                raise ValueError(f"{path}: missing key(s) {missing}; a JSON target file holds {list(fields)}")
            d = {k: np.asarray(raw[k], np.float64 if k == "time_ms" else None) for k in fields}
        elif ext == ".csv":
            d = _read_csv(path)
        else:
            raise ValueError(f"{path}: unknown target file type {ext!r}; expected .npz, .json or .csv")
    except ValueError:
        raise
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not a readable {ext} target file ({type(e).__name__}: {e})") from None
    except Exception as e:  # zipfile.BadZipFile and the like: a file that is not what its name says
        raise ValueError(f"{path}: not a valid {ext} target file ({type(e).__name__}: {e})") from None
    return validate(Targets(**d), cycle_ms=cycle_ms, where=path)


def _read_csv(path: str) -> dict:
    n_motor = None
    rows = []
    with open(path, newline="") as f:
        lines = f.read().splitlines()
    body = []
    for ln in lines:
        if ln.startswith("#"):
            if "n_motor:" in ln:
                try:
                    n_motor = np.array([int(x) for x in ln.split("n_motor:", 1)[1].split()], np.int64)
                except ValueError:
                    raise ValueError(f"{path}: the '# n_motor:' line must list integers") from None
        elif ln.strip():
            body.append(ln)
    reader = csv.DictReader(body)
    need = ("target", "neuron", "time_ms")
    if reader.fieldnames is None or any(k not in reader.fieldnames for k in need):
        raise ValueError(f"{path}: expected a header with columns {list(need)}, got {reader.fieldnames}")
    for r, row in enumerate(reader, start=2):
        try:
            rows.append((int(row["target"]), int(row["neuron"]), float(row["time_ms"])))
        except (TypeError, ValueError):
            raise ValueError(f"{path}: row {r}: {row} is not (int target, int neuron, float time_ms)") from None
    a = np.asarray(rows, np.float64).reshape(-1, 3)
    tg, nn = a[:, 0].astype(np.int64), a[:, 1].astype(np.int64)
    if n_motor is None:
        if not tg.size:
            raise ValueError(f"{path}: no rows and no '# n_motor:' line")
        n_motor = np.zeros(tg.max() + 1, np.int64)
        np.maximum.at(n_motor, tg, nn + 1)
    return {"n_motor": n_motor, "target": tg, "neuron": nn, "time_ms": a[:, 2]}


def padded(t: Targets, m_pad: int, d_pad: int | None = None, dtype=np.float64):
    """Per-target padded desired times: ``times`` ``(B, m_pad, D)`` (ms; unused slots 0), ``ok`` bool
    ``(B, m_pad, D)``, ``n_desired`` ``(B, m_pad)``."""
    B = t.n_targets
    counts = np.zeros((B, m_pad), np.int64)
    np.add.at(counts, (t.target, t.neuron), 1)
    D = d_pad or max(1, int(counts.max(initial=0)))
    if counts.max(initial=0) > D:
        raise ValueError(f"a neuron has {counts.max()} desired spikes; d_pad = {D}")
    o = np.lexsort((t.time_ms, t.neuron, t.target))
    tg, nn, tm = t.target[o], t.neuron[o], t.time_ms[o]
    key = tg * m_pad + nn
    rank = np.arange(key.size) - np.searchsorted(key, key, side="left")
    times = np.zeros((B, m_pad, D), dtype)
    ok = np.zeros((B, m_pad, D), bool)
    times[tg, nn, rank] = tm
    ok[tg, nn, rank] = True
    return times, ok, counts
