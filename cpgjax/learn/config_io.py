"""Configurations to and from JSON-able dicts (checkpoints, exports, results files), and the error a
configuration or checkpoint that cannot be used raises. The bottom of the training stack: it imports only
the network's configuration. ``TrainConfig`` reads itself (:func:`cpgjax.learn.config.train_config_from_dict`)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..cpg.builder import CPGConfig
from ..sim.inputs import RateSchedule


class CheckpointError(ValueError):
    """A checkpoint or export that cannot be used, with the reason."""


def _jsonable(x):
    if hasattr(x, "as_flat_dict"):  # a configuration in groups, stored flat (cpgjax.learn.config.TrainConfig)
        return {k: _jsonable(v) for k, v in x.as_flat_dict().items()}
    if dataclasses.is_dataclass(x):
        kind = {"kind": x.KIND} if isinstance(getattr(x, "KIND", None), str) else {}  # a learning rule's name
        return {**kind, **{f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}}
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else ("-inf" if x < 0 else "nan")
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def _num(v):
    return float(v) if isinstance(v, str) and v in ("inf", "-inf", "nan") else v


def config_to_dict(cfg) -> dict:
    return _jsonable(cfg)


def cpg_config_from_dict(d: dict, where: str = "cpg_config") -> CPGConfig:
    fields = {f.name: f for f in dataclasses.fields(CPGConfig)}
    unknown = set(d) - set(fields)
    if unknown:
        raise CheckpointError(f"{where}: unknown CPGConfig field(s) {sorted(unknown)}")
    tonic = lambda v: RateSchedule(tuple(float(x) for x in v["times"]), tuple(float(x) for x in v["rates"]))  # noqa: E731
    return dataclass_from_dict(CPGConfig, d, where, {"tonic": tonic})


def dataclass_from_dict(cls, d: dict, where: str, nested: dict | None = None):
    """``cls(**fields)`` from a dict :func:`config_to_dict` wrote: lists back to tuples, "inf"/"nan" back to
    floats, and the fields in ``nested`` (name -> function of the stored value) rebuilt by their function.
    CheckpointError naming ``where`` when the fields do not make a valid ``cls``."""
    nested = nested or {}
    kw = {}
    for k, v in d.items():
        if k in nested:
            kw[k] = nested[k](v)
        elif isinstance(v, list):
            kw[k] = tuple(_num(x) for x in v)
        else:
            kw[k] = _num(v)
    try:
        return cls(**kw)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{where}: not a valid {cls.__name__} ({e})") from None
