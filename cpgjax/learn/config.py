"""The training configuration: :class:`TrainConfig` (everything about training except the network and the
targets), split by concern into six groups, the learning rules a configuration may name, and reading a
configuration back from its dict.

The groups: :class:`Optimiser` (``optimizer``, ``learning_rate``, ``adam_eps``, ``lr_decay_epochs``,
``lr_floor``); :class:`Schedule` (``epochs``, ``tonic_hz``, ``train_cycles``, ``skip_cycles``, ``motor_state``);
:class:`Stopping` (``tol_ms``, ``learned_epochs``, ``neuron_freeze``); :class:`Transforms`, what acts on the rule's
change (``hold_ms``, ``weight_noise``, ``margin_mv``, ``aim_gap_ms``, ``aim_lag_ms``, ``end_guard_ms``,
``window_ms``, ``support_only``); :class:`Init`, where the weights start (``start``, ``construct_hz``,
``construct_residual``); :class:`Layout`, the batch layout and precision (``max_spikes``, ``chunk_subs``,
``bucket_size``, ``x64``, ``seed``). Each group checks its own fields. ``TrainConfig(rule, optimiser, schedule,
stopping, transforms, init, layout)`` holds one of each; a field is also read, given and replaced by its own name
(``tc.margin_mv``, ``TrainConfig(margin_mv=0.2)``, ``tc.replace(epochs=600)``), and a configuration is stored as
one flat dict of those names (config files' ``[train]`` tables, checkpoints and results files alike). The numbers
a sweep varies are traced by the jitted epoch (:class:`cpgjax.learn.step.Hyper`); the rest shapes the program
(:class:`cpgjax.learn.step.Static`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from . import resume as resume_mod
from .psd import PSD
from .rule import Rule
from ..util.values import MAX_RATE_HZ, is_rate


#: the learning rules a configuration may name (:class:`cpgjax.learn.rule.Rule`), by their ``KIND``
RULES = {r.KIND: r for r in (resume_mod.ReSuMe, PSD)}


def _real(v, lo, hi, *, lo_open=False, hi_open=True) -> bool:
    if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, bool) or not math.isfinite(v):
        return False
    return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)


def _count(v, least: int) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= least


def _bad(name, v, expected):
    raise ValueError(f"TrainConfig.{name} = {v!r}: expected {expected}")


@dataclass(frozen=True)
class Optimiser:
    """How a rule's change becomes a weight update (optax)."""

    optimizer: str = "sgd"  # "sgd" (the plain rule) or "adam" (per-synapse adaptive scaling)
    learning_rate: float = 1.0
    adam_eps: float = 1e-8  # adam's epsilon (pA): >= ~1 keeps the learning window's vanishing tails from being
    # normalised up into full-size steps on every synapse
    lr_decay_epochs: float | None = None  # exponential decay of the learning rate: e-fold every N epochs
    lr_floor: float = 0.0  # the decayed rate never falls below this fraction of learning_rate

    def __post_init__(self):
        if self.optimizer not in ("sgd", "adam"):
            _bad("optimizer", self.optimizer, "'sgd' or 'adam'")
        if not _real(self.learning_rate, 0, math.inf, lo_open=True):
            _bad("learning_rate", self.learning_rate, "a finite number > 0")
        if not _real(self.adam_eps, 0, math.inf, lo_open=True):
            _bad("adam_eps", self.adam_eps, "a finite number > 0")
        if self.lr_decay_epochs is not None and not _real(self.lr_decay_epochs, 0, math.inf, lo_open=True):
            _bad("lr_decay_epochs", self.lr_decay_epochs, "a number of epochs > 0, or None")
        if not _real(self.lr_floor, 0, 1, hi_open=False):
            _bad("lr_floor", self.lr_floor, "a fraction in [0, 1]")


@dataclass(frozen=True)
class Schedule:
    """What each epoch trains on: how many epochs, which tonic rates and cycles, the motor state between them."""

    epochs: int = 300
    tonic_hz: tuple = (250.0,)  # Hz; several: the epochs alternate between them, and the targets (given in
    # the first rate's cycle) are scaled to each rate's period (Problem.time_scale), as the pattern should be
    train_cycles: int = 8  # cycles of the upstream run trained on (after the first, the start-up cycle)
    skip_cycles: int = 1
    motor_state: str = "reset"  # or "carry"

    def __post_init__(self):
        for name in ("epochs", "train_cycles"):
            if not _count(getattr(self, name), 1):
                _bad(name, getattr(self, name), "an integer >= 1")
        if not _count(self.skip_cycles, 0):
            _bad("skip_cycles", self.skip_cycles, "an integer >= 0")
        if self.motor_state not in ("reset", "carry"):
            _bad("motor_state", self.motor_state, "'reset' or 'carry'")
        if not isinstance(self.tonic_hz, (tuple, list)):
            _bad("tonic_hz", self.tonic_hz, "a tuple of rates in Hz")
        rates = tuple(self.tonic_hz)
        if not rates or any(not is_rate(r) for r in rates):
            _bad("tonic_hz", self.tonic_hz, f"rates each in (0, {MAX_RATE_HZ:g}] Hz")


@dataclass(frozen=True)
class Stopping:
    """When a target or a neuron is done."""

    tol_ms: float = 3.0  # the authors' stopping tolerance
    learned_epochs: int | None = None  # consecutive right epochs to stop a target (None: one full rotation of
    # the training cycles and rates, so that every training cycle was right with the final weights)
    neuron_freeze: int | None = None  # freeze a neuron after this many consecutive right epochs (None: never)

    def __post_init__(self):
        if not _real(self.tol_ms, 0, math.inf, lo_open=True):
            _bad("tol_ms", self.tol_ms, "a finite number > 0 (ms)")
        for name in ("learned_epochs", "neuron_freeze"):
            v = getattr(self, name)
            if v is not None and not _count(v, 1):
                _bad(name, v, "an integer >= 1, or None")


@dataclass(frozen=True)
class Transforms:
    """What acts on the rule's change or on the run it is computed from (each off by default)."""

    hold_ms: float | None = None  # a neuron with the right count whose every spike lies within hold_ms of its
    # desired one gets no change that epoch (None: the rule always acts). Without it the window term keeps
    # pulling a spike toward a desired time that no PFN arrival can reach (a gap in the PFN's activity) until
    # the spike vanishes, and the neuron oscillates between 0 and 1 spikes
    weight_noise: float = 0.0  # each epoch simulates with W * (1 + weight_noise * N(0, 1)) (seeded per epoch):
    # the rule then keeps correcting spikes that a small perturbation would lose (robustness margin)
    margin_mv: float = 0.0  # > 0: each epoch simulates every pool twice, with the firing threshold raised and
    # lowered by this much (mV); the change is the mean of the two runs' ReSuMe changes and a neuron counts as
    # right only when it is right in both (a desired spike must survive a higher threshold, a spurious one
    # must stay away under a lower one: neurons no longer sit exactly at their threshold)
    aim_gap_ms: float | None = None  # a desired spike whose last PFN arrival lies more than this before it
    # (a gap in the PFN's activity: no arrival can make a spike there) is aimed at, by the rule and by hold, the
    # first arrival after it plus aim_lag_ms, the earliest time a spike can follow it. The errors and the
    # stopping are still measured against the desired time itself (None: the rule aims at the desired times)
    aim_lag_ms: float = 0.5
    end_guard_ms: float | None = None  # aim no later than this before the cycle's end: a spike that comes out a
    # little late there belongs to the next cycle (wrong count in both). None: no guard
    window_ms: float | None = None  # the targets are a rate code in windows of this length from the cycle's
    # time 0 (:class:`~cpgjax.cpg.coding.PopulationCode`: only the count per window is decoded). A neuron with the
    # right count whose actual spike lies in the same window as its desired one is on time there for the rule
    # and for hold (the rule aims at the actual spike, a zero change); the errors, the stopping and the judge
    # still measure against the desired times. Scaled with the period at other tonic rates. None: off
    support_only: bool = False  # only the weights that start nonzero change (a constructed start, one synapse per
    # desired spike, keeps that support and the rule tunes those weights; a weight driven to 0 stays 0)

    def __post_init__(self):
        if not isinstance(self.support_only, (bool, np.bool_)):
            _bad("support_only", self.support_only, "True or False")
        if self.hold_ms is not None and not _real(self.hold_ms, 0, 100):
            _bad("hold_ms", self.hold_ms, "a time in [0, 100) ms, or None")
        if not _real(self.weight_noise, 0, 1):
            _bad("weight_noise", self.weight_noise, "a fraction in [0, 1)")
        if not _real(self.margin_mv, 0, 5):
            _bad("margin_mv", self.margin_mv, "a threshold margin in [0, 5) mV")
        for name in ("aim_gap_ms", "end_guard_ms"):
            v = getattr(self, name)
            if v is not None and not _real(v, 0, 100):
                _bad(name, v, "a time in [0, 100) ms, or None")
        if not _real(self.aim_lag_ms, 0, 20):
            _bad("aim_lag_ms", self.aim_lag_ms, "a time in [0, 20) ms")
        if self.window_ms is not None and not _real(self.window_ms, 0, 1000, lo_open=True, hi_open=False):
            _bad("window_ms", self.window_ms, "a window in (0, 1000] ms, or None")


#: where each target's weights start (:class:`Init`): drawn as the network builder draws them, or a constructed
#: readout (:func:`cpgjax.learn.readout.constructed_start`)
STARTS = ("drawn", "constructed")


@dataclass(frozen=True)
class Init:
    """Where each target's PFN->motor weights start. ``drawn``: the network builder's random weights, which the
    rule then learns from (the paper's way). ``constructed``: one strong synapse per desired spike
    (:func:`cpgjax.learn.readout.constructed_start`), its PFN neuron chosen for timing that holds at the
    calibration rates ``construct_hz`` (weighed by ``construct_residual``) and its weight set so its motor spike
    lands on the desired time; the rule then tunes only those synapses (``support_only``), in the targets whose
    training cycles are not yet right. Needs one network instance for every target."""

    start: str = "drawn"
    construct_hz: tuple = (200.0, 300.0, 400.0, 500.0, 600.0)  # Hz: where the chosen PFN neurons' timing is measured
    construct_residual: float = 0.75  # ms of aim traded per ms of the timing's move across the calibration rates

    def __post_init__(self):
        if self.start not in STARTS:
            _bad("start", self.start, f"one of {STARTS}")
        if not isinstance(self.construct_hz, (tuple, list)) or any(not is_rate(r) for r in self.construct_hz):
            _bad("construct_hz", self.construct_hz, f"a tuple of tonic rates each in (0, {MAX_RATE_HZ:g}] Hz")
        if not _real(self.construct_residual, 0, 100):
            _bad("construct_residual", self.construct_residual, "a weight in [0, 100)")


@dataclass(frozen=True)
class Layout:
    """The batch layout and the precision (no effect on what is learned, but for float64 against float32)."""

    max_spikes: int = 8  # actual spike times kept per neuron and cycle (the count is always exact)
    chunk_subs: int = 24  # sub-windows (of refractory + 1 steps) per input chunk
    bucket_size: int = 64  # targets per bucket (sorted by pool size)
    x64: bool = False
    seed: int = 0

    def __post_init__(self):
        for name in ("max_spikes", "chunk_subs", "bucket_size"):
            if not _count(getattr(self, name), 1):
                _bad(name, getattr(self, name), "an integer >= 1")
        if not isinstance(self.x64, (bool, np.bool_)):
            _bad("x64", self.x64, "True or False")
        if not _count(self.seed, 0):
            _bad("seed", self.seed, "an integer >= 0")


#: the groups of :class:`TrainConfig`, by their field name in it
GROUPS = {"optimiser": Optimiser, "schedule": Schedule, "stopping": Stopping, "transforms": Transforms,
          "init": Init, "layout": Layout}
#: every field's name -> the group that holds it
FIELD_GROUP = {f.name: g for g, cls in GROUPS.items() for f in dataclasses.fields(cls)}


@dataclass(frozen=True, init=False)
class TrainConfig:
    """Everything about training except the network (:class:`~cpgjax.cpg.builder.CPGConfig`) and the targets: the
    learning rule and one group per concern. Give the groups, or any field by its own name (it goes to its
    group); read a field by its name too (``tc.learning_rate`` is ``tc.optimiser.learning_rate``)."""

    rule: Rule
    optimiser: Optimiser
    schedule: Schedule
    stopping: Stopping
    transforms: Transforms
    init: Init
    layout: Layout

    def __init__(self, rule: Rule | None = None, optimiser: Optimiser | None = None, schedule: Schedule | None = None,
                 stopping: Stopping | None = None, transforms: Transforms | None = None, init: Init | None = None,
                 layout: Layout | None = None, **fields):
        rule = resume_mod.ReSuMe() if rule is None else rule
        if not isinstance(rule, Rule):
            raise ValueError(f"TrainConfig.rule = {rule!r}: expected a learning rule (split, change, project; "
                             f"cpgjax.learn.rule.Rule), e.g. ReSuMe() or PSD()")
        given = {"optimiser": optimiser, "schedule": schedule, "stopping": stopping, "transforms": transforms,
                 "init": init, "layout": layout}
        unknown = sorted(set(fields) - set(FIELD_GROUP))
        if unknown:
            raise TypeError(f"TrainConfig: unknown field(s) {unknown}; known: rule, {', '.join(GROUPS)} and "
                            f"{', '.join(sorted(FIELD_GROUP))}")
        object.__setattr__(self, "rule", rule)
        for name, cls in GROUPS.items():
            g = given[name]
            if g is not None and not isinstance(g, cls):
                raise ValueError(f"TrainConfig.{name} = {g!r}: expected a {cls.__name__}")
            mine = {k: v for k, v in fields.items() if FIELD_GROUP[k] == name}
            g = g or cls()
            object.__setattr__(self, name, dataclasses.replace(g, **mine) if mine else g)

    def __getattr__(self, name):  # only for names that are not attributes: a group's field
        group = FIELD_GROUP.get(name)
        if group is None:
            raise AttributeError(f"TrainConfig has no field {name!r}")
        return getattr(object.__getattribute__(self, group), name)

    def replace(self, **kw) -> "TrainConfig":
        """A copy with these fields (by their own names) or groups changed."""
        cur = {"rule": self.rule, **{g: getattr(self, g) for g in GROUPS}}
        cur.update({k: kw.pop(k) for k in list(kw) if k == "rule" or k in GROUPS})
        return TrainConfig(**cur, **kw)

    def as_flat_dict(self) -> dict:
        """``{"rule": rule, field: value, ...}``: every field by its own name (the stored form)."""
        return {"rule": self.rule, **{f.name: getattr(getattr(self, g), f.name)
                                      for g, cls in GROUPS.items() for f in dataclasses.fields(cls)}}

    @property
    def variants(self) -> int:
        """Motor runs per target and epoch: 2 with a threshold margin (raised, lowered), else 1."""
        return 2 if self.margin_mv > 0 else 1

    @property
    def stop_epochs(self) -> int:
        """Consecutive right epochs that stop a target (``learned_epochs``, default one full rotation)."""
        return self.learned_epochs or len(tuple(self.tonic_hz)) * self.train_cycles


def train_config_from_dict(d: dict, where: str = "train_config") -> "TrainConfig":
    """A :class:`TrainConfig` from its dict (``config_io.config_to_dict``); CheckpointError naming ``where``
    for a field that does not fit."""
    from .config_io import CheckpointError, dataclass_from_dict

    def rule(v):
        v = dict(v)
        kind = v.pop("kind", "resume")  # configurations written before the rule was named are ReSuMe's
        if kind not in RULES:
            raise CheckpointError(f"{where}.rule: unknown kind {kind!r}; known: {sorted(RULES)}")
        return dataclass_from_dict(RULES[kind], v, f"{where}.rule")

    if "tonic_rates" in d:  # the field's name before the tonic rate had one name across the API
        d = {("tonic_hz" if k == "tonic_rates" else k): v for k, v in d.items()}
    return dataclass_from_dict(TrainConfig, d, where, {"rule": rule})
