"""TrainConfig split by concern: the groups check their own fields, a field is given, read and replaced by its
name or through its group, and the stored form is one flat dict that older files also have."""
import dataclasses

import pytest

from cpgjax.learn.config import (FIELD_GROUP, GROUPS, Layout, Optimiser, Schedule, Stopping, TrainConfig,
                                 Transforms, train_config_from_dict)
from cpgjax.learn.config_io import config_to_dict
from cpgjax.learn.psd import PSD
from cpgjax.learn.resume import ReSuMe


def test_every_field_is_in_exactly_one_group():
    names = [f.name for cls in GROUPS.values() for f in dataclasses.fields(cls)]
    assert len(names) == len(set(names)) == len(FIELD_GROUP) == 29  # and the rule (25 fields when split; support_only, then the Init group's 3, since)
    assert {f.name for f in dataclasses.fields(TrainConfig)} == {"rule", *GROUPS}


def test_flat_and_grouped_construction_are_the_same_config():
    flat = TrainConfig(rule=PSD(), optimizer="adam", learning_rate=0.5, epochs=40, tonic_hz=(250.0, 500.0),
                       tol_ms=2.0, neuron_freeze=6, margin_mv=0.2, hold_ms=1.5, bucket_size=16, x64=True)
    grouped = TrainConfig(rule=PSD(), optimiser=Optimiser(optimizer="adam", learning_rate=0.5),
                          schedule=Schedule(epochs=40, tonic_hz=(250.0, 500.0)),
                          stopping=Stopping(tol_ms=2.0, neuron_freeze=6),
                          transforms=Transforms(margin_mv=0.2, hold_ms=1.5), layout=Layout(bucket_size=16, x64=True))
    assert flat == grouped and hash(flat) == hash(grouped)
    assert flat.learning_rate == 0.5 and flat.optimiser.learning_rate == 0.5 and flat.margin_mv == 0.2
    assert flat.variants == 2 and flat.stop_epochs == 2 * 8
    # a group given and a field of it given by name: the name wins inside that group
    t = TrainConfig(schedule=Schedule(epochs=5, train_cycles=2), epochs=7)
    assert (t.epochs, t.train_cycles) == (7, 2)


def test_replace_by_name_or_by_group():
    tc = TrainConfig(margin_mv=0.2, hold_ms=1.5, epochs=300)
    a = tc.replace(epochs=600)
    assert a.epochs == 600 and a.margin_mv == 0.2 and tc.epochs == 300  # the original unchanged
    b = tc.replace(transforms=Transforms(margin_mv=1.0))
    assert b.margin_mv == 1.0 and b.hold_ms is None and b.epochs == 300  # a whole group replaced
    assert tc.replace(rule=PSD()).rule == PSD()


@pytest.mark.parametrize("kw, field", [
    ({"optimizer": "rmsprop"}, "optimizer"), ({"learning_rate": 0.0}, "learning_rate"),
    ({"lr_floor": 2.0}, "lr_floor"), ({"epochs": 0}, "epochs"), ({"tonic_hz": (0.0,)}, "tonic_hz"),
    ({"tonic_hz": 250.0}, "tonic_hz"), ({"motor_state": "keep"}, "motor_state"), ({"tol_ms": float("nan")}, "tol_ms"),
    ({"neuron_freeze": 0}, "neuron_freeze"), ({"margin_mv": 5.0}, "margin_mv"), ({"hold_ms": -1.0}, "hold_ms"),
    ({"window_ms": 0.0}, "window_ms"), ({"aim_lag_ms": "1"}, "aim_lag_ms"), ({"bucket_size": 0}, "bucket_size"),
    ({"x64": "yes"}, "x64"), ({"seed": -1}, "seed"), ({"start": "random"}, "start"),
    ({"construct_hz": (250.0, 0.0)}, "construct_hz"), ({"construct_hz": 250.0}, "construct_hz"),
    ({"construct_residual": -0.5}, "construct_residual"),
])
def test_a_bad_field_is_refused_by_its_group_naming_it(kw, field):
    with pytest.raises(ValueError, match=rf"TrainConfig\.{field} = "):
        TrainConfig(**kw)


def test_unknown_fields_and_wrong_groups_are_refused():
    with pytest.raises(TypeError, match="unknown field"):
        TrainConfig(learning_rat=1.0)
    with pytest.raises(ValueError, match="expected a Schedule"):
        TrainConfig(schedule=Stopping())
    with pytest.raises(AttributeError, match="no field"):
        TrainConfig().not_a_field  # noqa: B018


def test_stored_flat_and_read_back():
    tc = TrainConfig(rule=ReSuMe(tau_d=8.0, tau_l=8.0), epochs=12, margin_mv=0.2, tonic_hz=(250.0, 500.0))
    d = config_to_dict(tc)
    assert set(d) == {"rule", *FIELD_GROUP}  # flat: the names of config files' [train] tables
    assert d["epochs"] == 12 and d["tonic_hz"] == [250.0, 500.0] and d["rule"]["kind"] == "resume"
    assert train_config_from_dict(d) == tc
    # a dict written before the groups (and before the tonic rate had one name) reads the same
    old = {k: v for k, v in d.items() if k != "tonic_hz"}
    old["tonic_rates"] = [250.0, 500.0]
    assert train_config_from_dict(old) == tc
