"""The training configuration: :class:`TrainConfig` (everything about training except the network and the
targets), the learning rules a configuration may name, and reading a configuration back from its dict.

Its fields, by concern: the rule and the optimiser (``rule``, ``optimizer``, ``learning_rate``, ``adam_eps``,
``lr_decay_epochs``, ``lr_floor``); the schedule (``epochs``, ``tonic_hz``, ``train_cycles``, ``skip_cycles``,
``motor_state``); stopping (``tol_ms``, ``learned_epochs``, ``neuron_freeze``); the transforms of the change
(``hold_ms``, ``weight_noise``, ``margin_mv``, ``aim_gap_ms``, ``aim_lag_ms``, ``end_guard_ms``, ``window_ms``);
the layout and precision (``max_spikes``, ``chunk_subs``, ``bucket_size``, ``x64``, ``seed``). The numbers a sweep
varies are traced by the jitted epoch (:class:`cpgjax.learn.step.Hyper`); the rest shapes the program
(:class:`cpgjax.learn.step.Static`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from . import resume as resume_mod
from .psd import PSD
from .rule import Rule
from ..util.values import MAX_RATE_HZ, is_rate


#: the learning rules a configuration may name (:class:`cpgjax.learn.rule.Rule`), by their ``KIND``
RULES = {r.KIND: r for r in (resume_mod.ReSuMe, PSD)}


@dataclass(frozen=True)
class TrainConfig:
    """Everything about training except the network (:class:`~cpgjax.cpg.builder.CPGConfig`) and the targets."""

    rule: Rule = field(default_factory=resume_mod.ReSuMe)  # ReSuMe (the paper's) or any Rule (e.g. PSD)
    optimizer: str = "sgd"  # "sgd" (the plain rule) or "adam" (per-synapse adaptive scaling)
    learning_rate: float = 1.0
    adam_eps: float = 1e-8  # adam's epsilon (pA): >= ~1 keeps the learning window's vanishing tails from being
    # normalised up into full-size steps on every synapse
    lr_decay_epochs: float | None = None  # exponential decay of the learning rate: e-fold every N epochs
    lr_floor: float = 0.0  # the decayed rate never falls below this fraction of learning_rate
    epochs: int = 300
    motor_state: str = "reset"  # or "carry"
    tonic_hz: tuple = (250.0,)  # Hz; several: the epochs alternate between them, and the targets (given in
    # the first rate's cycle) are scaled to each rate's period (Problem.time_scale), as the pattern should be
    train_cycles: int = 8  # cycles of the upstream run trained on (after the first, the start-up cycle)
    skip_cycles: int = 1
    tol_ms: float = 3.0  # the authors' stopping tolerance
    learned_epochs: int | None = None  # consecutive right epochs to stop a target (None: one full rotation of
    # the training cycles and rates, so that every training cycle was right with the final weights)
    neuron_freeze: int | None = None  # freeze a neuron after this many consecutive right epochs (None: never)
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
    max_spikes: int = 8  # actual spike times kept per neuron and cycle (the count is always exact)
    chunk_subs: int = 24  # sub-windows (of refractory + 1 steps) per input chunk
    bucket_size: int = 64  # targets per bucket (sorted by pool size)
    x64: bool = False
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.rule, Rule):
            raise ValueError(f"TrainConfig.rule = {self.rule!r}: expected a learning rule (split, change, project; "
                             f"cpgjax.learn.rule.Rule), e.g. ReSuMe() or PSD()")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"TrainConfig.optimizer = {self.optimizer!r}; expected 'sgd' or 'adam'")
        if self.motor_state not in ("reset", "carry"):
            raise ValueError(f"TrainConfig.motor_state = {self.motor_state!r}; expected 'reset' or 'carry'")
        for name in ("learning_rate", "tol_ms"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"TrainConfig.{name} = {v!r} must be a finite number > 0")
        if self.learned_epochs is not None and not (isinstance(self.learned_epochs, (int, np.integer))
                                                    and self.learned_epochs >= 1):
            raise ValueError(f"TrainConfig.learned_epochs = {self.learned_epochs!r} must be an integer >= 1 or None")
        for name in ("epochs", "train_cycles", "max_spikes", "chunk_subs", "bucket_size"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 1):
                raise ValueError(f"TrainConfig.{name} = {v!r} must be an integer >= 1")
        if not (isinstance(self.skip_cycles, (int, np.integer)) and self.skip_cycles >= 0):
            raise ValueError(f"TrainConfig.skip_cycles = {self.skip_cycles!r} must be an integer >= 0")
        if not isinstance(self.tonic_hz, (tuple, list)):
            raise ValueError(f"TrainConfig.tonic_hz = {self.tonic_hz!r}: expected a tuple of rates in Hz")
        rates = tuple(self.tonic_hz)
        if not rates or any(not is_rate(r) for r in rates):
            raise ValueError(f"TrainConfig.tonic_hz = {self.tonic_hz!r}: each must be in (0, {MAX_RATE_HZ:g}] Hz")
        if self.neuron_freeze is not None and not (isinstance(self.neuron_freeze, (int, np.integer)) and
                                                   self.neuron_freeze >= 1):
            raise ValueError(f"TrainConfig.neuron_freeze = {self.neuron_freeze!r} must be an integer >= 1 or None")
        if not (isinstance(self.weight_noise, (int, float)) and 0 <= self.weight_noise < 1):
            raise ValueError(f"TrainConfig.weight_noise = {self.weight_noise!r} must be in [0, 1)")
        if not (isinstance(self.margin_mv, (int, float)) and math.isfinite(self.margin_mv) and
                0 <= self.margin_mv < 5):
            raise ValueError(f"TrainConfig.margin_mv = {self.margin_mv!r} must be in [0, 5) mV")
        if self.hold_ms is not None and not (isinstance(self.hold_ms, (int, float)) and 0 <= self.hold_ms < 100):
            raise ValueError(f"TrainConfig.hold_ms = {self.hold_ms!r} must be in [0, 100) ms or None")
        for name in ("aim_gap_ms", "end_guard_ms"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v < 100):
                raise ValueError(f"TrainConfig.{name} = {v!r} must be in [0, 100) ms or None")
        if not (isinstance(self.aim_lag_ms, (int, float)) and math.isfinite(self.aim_lag_ms) and
                0 <= self.aim_lag_ms < 20):
            raise ValueError(f"TrainConfig.aim_lag_ms = {self.aim_lag_ms!r} must be in [0, 20) ms")
        if self.window_ms is not None and not (isinstance(self.window_ms, (int, float)) and
                                               math.isfinite(self.window_ms) and 0 < self.window_ms <= 1000):
            raise ValueError(f"TrainConfig.window_ms = {self.window_ms!r} must be in (0, 1000] ms or None")
        if self.lr_decay_epochs is not None and not self.lr_decay_epochs > 0:
            raise ValueError(f"TrainConfig.lr_decay_epochs = {self.lr_decay_epochs} must be > 0 or None")

    def replace(self, **kw) -> "TrainConfig":
        return dataclasses.replace(self, **kw)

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
