"""Checkpoints (orbax) and the weight export that other tools read.

A checkpoint of a training run is its :class:`~cpgjax.cpg.builder.CPGConfig`, :class:`~cpgjax.learn.config.TrainConfig`,
targets, trained state (weights, optimiser and motor state, stopping flags), history and the cpgjax
version. Orbax writes each step into a temporary folder and renames it when complete, so a process killed
at any moment leaves the previous checkpoint intact; an unfinished one is never picked up. Every array
saved is covered by a SHA-256 in the metadata: a corrupt, truncated or mismatched checkpoint raises
:class:`CheckpointError` naming the folder and what is wrong, never a silent wrong result.

Export (:func:`export_weights`): ``OUT/weights.npz`` with ``W`` float32 ``(B, n_pfn, max n_motor)`` (rows in
the order of ``build_cpg(cfg).motor_weights`` rows, column j = neuron j of the pool), ``n_motor`` ``(B,)`` and
``instance_seed`` ``(B,)`` (target b's network is ``cfg.replace(seed=instance_seed[b])``; all ``cfg.seed`` for one
shared instance), and ``OUT/cpg_config.json`` beside it. :func:`load_export` reads it back, checked.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from typing import NamedTuple

import numpy as np

import jax

from .. import __version__
from .config_io import CheckpointError, config_to_dict, cpg_config_from_dict  # noqa: F401 (re-exported)
from ..cpg.builder import CPGConfig
from .targets import Targets


def _digest(tree) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(tree):
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def targets_digest(t: Targets) -> str:
    return _digest([np.asarray(x) for x in t])


# ----------------------------------------------------------------------------------- training checkpoints
class Checkpointer:
    """Saves and restores training states in ``directory`` (keeps the newest ``keep``)."""

    def __init__(self, directory: str, keep: int = 2):
        import orbax.checkpoint as ocp

        self.directory = os.path.abspath(directory)
        os.makedirs(self.directory, exist_ok=True)
        self._ocp = ocp
        self.mngr = ocp.CheckpointManager(
            self.directory, options=ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=False))

    def latest_epoch(self) -> int | None:
        self.mngr.reload()
        return self.mngr.latest_step()

    def save(self, problem, state) -> None:
        """Write ``state`` (a :class:`~cpgjax.learn.train.TrainState`) of ``problem`` atomically."""
        ocp = self._ocp
        arrays = {"buckets": jax.tree_util.tree_map(np.asarray, state.buckets),
                  "targets": {k: np.asarray(v) for k, v in problem.targets._asdict().items()}}
        meta = {
            "cpgjax_version": __version__,
            "epoch": int(state.epoch),
            "cpg_config": config_to_dict(problem.cpg_config),
            "train_config": config_to_dict(problem.train_config),
            "targets_sha256": targets_digest(problem.targets),
            "instance_seeds": [int(x) for x in problem.instance_seeds],
            "arrays_sha256": _digest(arrays),
            "history": state.history,
        }
        self.mngr.save(int(state.epoch), args=ocp.args.Composite(arrays=ocp.args.StandardSave(arrays),
                                                                 meta=ocp.args.JsonSave(meta)), force=True)
        self.mngr.wait_until_finished()

    def read_meta(self, epoch: int | None = None) -> dict:
        ocp = self._ocp
        epoch = self.latest_epoch() if epoch is None else epoch
        if epoch is None:
            raise CheckpointError(f"{self.directory}: no checkpoint found")
        try:
            out = self.mngr.restore(epoch, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
        except Exception as e:  # orbax raises many kinds for damaged files
            raise CheckpointError(f"{self.directory}: checkpoint {epoch} cannot be read "
                                  f"({type(e).__name__}: {str(e)[:300]})") from None
        return dict(out["meta"])

    def restore(self, problem, fresh, epoch: int | None = None):
        """Restore the newest (or the given) checkpoint into a state for ``problem``, laid out as ``fresh()`` (a
        function returning a new :class:`~cpgjax.learn.train.TrainState` of the problem, e.g. ``lambda:
        cpgjax.learn.train.init_state(problem)``; called only once the checkpoint is known to belong to the same
        network, training settings and targets)."""
        ocp = self._ocp
        meta = self.read_meta(epoch)
        epoch = int(meta["epoch"])
        where = f"{self.directory} (epoch {epoch})"
        if meta.get("cpg_config") != config_to_dict(problem.cpg_config):
            diff = _diff(meta.get("cpg_config", {}), config_to_dict(problem.cpg_config))
            raise CheckpointError(f"{where}: it was trained on another network (CPGConfig differs: {diff})")
        if meta.get("train_config") != config_to_dict(problem.train_config):
            diff = _diff(meta.get("train_config", {}), config_to_dict(problem.train_config))
            raise CheckpointError(f"{where}: it used other training settings (TrainConfig differs: {diff})")
        if meta.get("targets_sha256") != targets_digest(problem.targets):
            raise CheckpointError(f"{where}: it was trained on other targets (their SHA-256 differs)")
        saved_seeds = meta.get("instance_seeds", [problem.cpg_config.seed] * problem.targets.n_targets)
        if list(saved_seeds) != [int(x) for x in problem.instance_seeds]:
            raise CheckpointError(f"{where}: it was trained on other network instances (instance seeds "
                                  f"{_short(saved_seeds)} saved vs {_short(problem.instance_seeds)} now)")
        fresh = fresh()
        abstract = {"buckets": jax.tree_util.tree_map(np.asarray, fresh.buckets),
                    "targets": {k: np.asarray(v) for k, v in problem.targets._asdict().items()}}
        try:
            out = self.mngr.restore(epoch, args=ocp.args.Composite(arrays=ocp.args.StandardRestore(abstract)))
        except Exception as e:
            raise CheckpointError(f"{where}: the arrays cannot be read ({type(e).__name__}: {str(e)[:300]})") from None
        arrays = jax.tree_util.tree_map(np.asarray, out["arrays"])
        if _digest(arrays) != meta.get("arrays_sha256"):
            raise CheckpointError(f"{where}: the arrays do not match their SHA-256 (the checkpoint is corrupt)")
        f_leaves, treedef = jax.tree_util.tree_flatten(fresh.buckets)
        r_leaves = jax.tree_util.tree_leaves(arrays["buckets"])
        if len(r_leaves) != len(f_leaves) or any(np.shape(a) != np.shape(f) for a, f in zip(r_leaves, f_leaves)):
            raise CheckpointError(f"{where}: the saved state does not have this problem's layout")
        with jax.enable_x64(problem.train_config.x64):  # float64 state stays float64
            shard = jax.tree_util.tree_unflatten(treedef, [jax.device_put(np.asarray(a).astype(np.asarray(f).dtype),
                                                                          f.sharding) for a, f in zip(r_leaves, f_leaves)])
        hist = {k: list(v) for k, v in meta.get("history", {}).items()}
        return type(fresh)(epoch, tuple(shard), hist)


def _short(seeds) -> str:
    s = [int(x) for x in seeds]
    return str(s) if len(s) <= 6 else f"[{', '.join(map(str, s[:6]))}, ...] ({len(s)})"


def _diff(a: dict, b: dict) -> str:
    keys = sorted(set(a) | set(b))
    d = [f"{k}: {a.get(k)!r} saved vs {b.get(k)!r} now" for k in keys if a.get(k) != b.get(k)]
    return "; ".join(d[:4]) + ("; ..." if len(d) > 4 else "")


# ----------------------------------------------------------------------------------- export
def _atomic_write(path: str, write) -> None:
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.splitext(path)[1])
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


class Export(NamedTuple):
    """A read export: the network, the weights ``(B, n_pfn, max n_motor)`` float32, the pool sizes ``(B,)`` and
    each target's network instance seed ``(B,)`` (``cpg_config.seed`` for every target when it was trained on
    one shared instance), and the whole ``cpg_config.json`` (``meta``: what else the export recorded)."""

    cpg_config: CPGConfig
    W: np.ndarray
    n_motor: np.ndarray
    instance_seed: np.ndarray
    meta: dict | None = None


def export_weights(out_dir: str, cpg_config: CPGConfig, W, n_motor, *, extra: dict | None = None,
                   instance_seeds=None) -> str:
    """Write ``out_dir/weights.npz`` (compressed; ``W`` float32 ``(B, n_pfn, max n_motor)``, ``n_motor`` ``(B,)``, and
    ``instance_seed`` ``(B,)``: target b's weights belong to ``build_cpg(cpg_config.replace(seed=instance_seed[b]))``)
    and ``out_dir/cpg_config.json``, each atomically. ``instance_seeds=None``: every target on ``cpg_config``'s
    own instance. Returns the npz path."""
    W = np.asarray(W, np.float32)
    n_motor = np.asarray(n_motor, np.int64)
    if W.ndim != 3 or W.shape[0] != n_motor.size or W.shape[2] < n_motor.max(initial=0):
        raise ValueError(f"W has shape {W.shape}; expected ({n_motor.size}, n_pfn, >= {n_motor.max(initial=0)})")
    seeds = (np.full(n_motor.size, cpg_config.seed, np.int64) if instance_seeds is None
             else np.asarray(instance_seeds, np.int64))
    if seeds.shape != n_motor.shape:
        raise ValueError(f"instance_seeds has shape {seeds.shape}; expected ({n_motor.size},)")
    path = os.path.join(out_dir, "weights.npz")
    # compressed: a constructed readout is mostly zeros (6000 x 200 float32 is 4.8 MB raw, ~0.1 MB so)
    _atomic_write(path, lambda p: np.savez_compressed(p, W=W, n_motor=n_motor, instance_seed=seeds))
    meta = {"cpg_config": config_to_dict(cpg_config), "cpgjax_version": __version__,
            "weights_sha256": _digest([W, n_motor, seeds])}
    meta.update(extra or {})
    _atomic_write(os.path.join(out_dir, "cpg_config.json"),
                  lambda p: open(p, "w").write(json.dumps(meta, indent=1)))
    return path


def load_export(out_dir: str) -> Export:
    """Read an export (:func:`export_weights`), checked against its digest; an export written before
    ``instance_seed`` existed reads as one shared instance."""
    path = os.path.join(out_dir, "weights.npz")
    cpath = os.path.join(out_dir, "cpg_config.json")
    for p in (path, cpath):
        if not os.path.isfile(p):
            raise CheckpointError(f"{p}: missing (an export holds weights.npz and cpg_config.json)")
    try:
        with np.load(path, allow_pickle=False) as z:
            W, n_motor = z["W"], z["n_motor"]
            seeds = z["instance_seed"] if "instance_seed" in z.files else None
    except Exception as e:
        raise CheckpointError(f"{path}: cannot be read ({type(e).__name__}: {e})") from None
    try:
        meta = json.load(open(cpath))
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{cpath}: not valid JSON ({e})") from None
    if "cpg_config" not in meta:
        raise CheckpointError(f"{cpath}: no 'cpg_config' entry")
    cfg = cpg_config_from_dict(meta["cpg_config"], where=cpath)
    parts = [W, n_motor] + ([seeds] if seeds is not None else [])
    if "weights_sha256" in meta and meta["weights_sha256"] != _digest(parts):
        raise CheckpointError(f"{path}: does not match the SHA-256 in {cpath} (corrupt or from another export)")
    if W.ndim != 3 or W.shape[0] != n_motor.size:
        raise CheckpointError(f"{path}: W has shape {W.shape} for {n_motor.size} pools")
    if seeds is None:
        seeds = np.full(n_motor.size, cfg.seed, np.int64)
    elif seeds.shape != n_motor.shape or not np.issubdtype(seeds.dtype, np.integer) or (seeds < 0).any():
        raise CheckpointError(f"{path}: instance_seed must hold {n_motor.size} integers >= 0, has {seeds.shape} "
                              f"of {seeds.dtype}")
    return Export(cfg, W, n_motor, seeds.astype(np.int64), meta)


def load_weights(out_dir: str):
    """Read an export: ``(cpg_config, W (B, n_pfn, max n_motor) float32, n_motor (B,))``, checked (the
    instance seeds: :func:`load_export`)."""
    e = load_export(out_dir)
    return e.cpg_config, e.W, e.n_motor
