"""Generated bad values (NaN, inf, negative, zero, empty, wrong types, wrong files) for every
CLI subcommand's flags and for the public constructors give exit code 2 or a ValueError / TypeError naming
the argument; never another exception, never a traceback on the terminal, never a file left behind, and
never after the work began (each refusal comes within seconds)."""
import contextlib
import io
import os
import tempfile
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cpgjax.cli.main import main

BAD_NUM = ["nan", "inf", "-inf", "-1", "-5.5", "abc", ""]
BAD_POS = BAD_NUM + ["0"]  # where 0 is not allowed either
BAD_INT = ["2.5", "nan", "abc", "", "-3"]
BAD_INT_POS = BAD_INT + ["0"]

# (subcommand and the arguments that make the rest valid, flag, bad values)
CASES = [
    (["run"], "--t-sim", BAD_POS + ["10.05", "1e12"]), (["run"], "--tonic", BAD_POS + ["20000"]),
    (["run"], "--seed", BAD_INT), (["run"], "--preset", ["", "nest", "0"]),
    (["preview"], "--seconds", BAD_POS), (["preview"], "--period", BAD_POS), (["preview"], "--fps", BAD_INT_POS),
    (["preview"], "--width", BAD_INT_POS), (["preview"], "--height", BAD_INT_POS), (["preview"], "--gait", ["", "run"]),
    (["preview", "--switch-at", "1"], "--period2", BAD_POS), (["preview"], "--switch-at", BAD_NUM + ["99"]),
    (["preview"], "--spikes", ["FILE_EMPTY", "FILE_TEXT", "FILE_MISSING", "FILE_NPY"]),
    (["deploy", "walk", "--dry-run", "--no-keys"], "--seconds", BAD_POS),
    (["deploy", "walk", "--dry-run", "--no-keys"], "--rate", BAD_POS + ["1000"]),
    (["deploy", "walk", "--dry-run", "--no-keys"], "--period", BAD_POS + ["0.01", "100"]),
    (["deploy", "cpg", "--dry-run", "--no-keys"], "--tonic", BAD_POS),
    (["deploy", "cpg", "--dry-run", "--no-keys"], "--pfn-size", BAD_INT_POS),
    (["deploy", "--dry-run", "--no-keys"], "SOURCE", ["", "FILE_EMPTY", "FILE_TEXT", "FILE_MISSING", "FILE_NPY", "jog"]),
    (["train", "--random", "2"], "--epochs", BAD_INT_POS), (["train", "--random", "2"], "--lr", BAD_POS),
    (["train", "--random", "2"], "--pfn-size", BAD_INT_POS), (["train", "--random", "2"], "--seed", BAD_INT),
    (["train", "--random", "2"], "--checkpoint-every", BAD_INT_POS),
    (["train", "--random", "2"], "--config", ["FILE_MISSING", "FILE_TEXT", "FILE_NPY"]),
    (["train"], "--random", BAD_INT_POS), (["train"], "--targets", ["FILE_EMPTY", "FILE_TEXT", "FILE_MISSING"]),
    (["eval"], "DIR", ["FILE_MISSING", "FILE_TEXT", ""]), (["plot"], "DIR", ["FILE_MISSING", "FILE_TEXT", ""]),
    (["demo"], "--n-targets", BAD_INT_POS), (["demo"], "--epochs", BAD_INT_POS), (["demo"], "--seed", BAD_INT),
    (["demo"], "--min-pool", BAD_INT_POS + ["500"]), (["demo"], "--max-pool", BAD_INT_POS),
]


def _files(d):
    p = {"FILE_EMPTY": os.path.join(d, "empty.npz"), "FILE_TEXT": os.path.join(d, "text.npz"), "FILE_MISSING": os.path.join(d, "missing.npz"),
         "FILE_NPY": os.path.join(d, "a.npy")}
    open(p["FILE_EMPTY"], "w").close()
    with open(p["FILE_TEXT"], "w") as f:
        f.write("this is text\n")
    np.save(p["FILE_NPY"], np.zeros(3))
    return p


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])  # ~all 230 pairs
@given(st.sampled_from(CASES).flatmap(lambda c: st.tuples(st.just(c), st.sampled_from(c[2]))))
def test_every_subcommand_refuses_generated_bad_flags(case_value):
    (base, flag, _), value = case_value
    with tempfile.TemporaryDirectory() as d:
        files = _files(d)
        before = set(os.listdir(d))
        value = files.get(value, value)
        out = os.path.join(d, "out")
        if flag in ("SOURCE", "DIR"):
            args = base[:1] + [value] + base[1:]
        else:
            args = base + [flag, value]
        if base[0] in ("run", "preview", "deploy", "train", "demo"):
            args += ["--out", out]
        err, t0 = io.StringIO(), time.perf_counter()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                rc = main(args)
            except SystemExit as e:  # argparse: a value of the wrong type or choice
                rc = e.code
        text = err.getvalue()
        assert rc == 2, (args, rc, text[-800:])
        assert "Traceback" not in text, (args, text[-800:])
        assert time.perf_counter() - t0 < 20, (args, "refused only after the work began")
        assert set(os.listdir(d)) == before and not (os.path.isdir(out) and os.listdir(out)), (args, os.listdir(d))


def _constructors():
    from cpgjax import CPGConfig, PopulationCode, RateSchedule
    from cpgjax.learn.resume import ReSuMe
    from cpgjax.learn.train import TrainConfig

    cpg_fields = ["phase_durations", "chain_link_ms", "pfn_size", "n_joints", "neurons_per_joint", "seed",
                  "resolution", "w_chain", "delay", "d_chain", "t_start", "w_drive", "pfn_indegree",
                  "motor_inh_fraction", "w_motor_exc", "tonic"]
    train_fields = ["learning_rate", "epochs", "tol_ms", "margin_mv", "hold_ms", "train_cycles", "skip_cycles",
                    "tonic_hz", "max_spikes", "bucket_size", "weight_noise", "aim_gap_ms", "end_guard_ms",
                    "optimizer", "motor_state"]
    rule_fields = ["a_d", "a_l", "A_d", "A_l", "tau_d", "tau_l", "a_norm", "pre_time", "pre_shift_ms",
                   "discretise_ms"]
    from cpgjax import make_params
    from cpgjax.robot import RateLimiter
    from cpgjax.live.sources import GaitSource

    def named(f, name):
        f.__name__ = name
        return f

    return ([(CPGConfig, f) for f in cpg_fields] + [(TrainConfig, f) for f in train_fields]
            + [(ReSuMe, f) for f in rule_fields]
            + [(named(lambda **kw: RateSchedule(**kw), "RateSchedule"), "rates"),
               (named(lambda **kw: PopulationCode(**kw), "PopulationCode"), "window_ms"),
               (named(lambda **kw: make_params(3, **kw), "make_params"), "tau_m"),
               (named(lambda **kw: make_params(3, **kw), "make_params"), "t_ref"),
               (named(lambda n: make_params(n), "make_params"), "n"),
               (named(lambda max_deg_s: RateLimiter(max_deg_s), "RateLimiter"), "max_deg_s"),
               (named(lambda period_s: GaitSource("walk", period_s), "GaitSource"), "period_s"),
               (named(lambda kind: GaitSource(kind), "GaitSource"), "kind")])


BAD_VALUES = [float("nan"), float("inf"), -float("inf"), -1, -7.25, 0, "abc", "", None, (), (1.0,), [float("nan")] * 2,
              {"a": 1}]


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(_constructors()), st.sampled_from(BAD_VALUES))
def test_public_constructors_refuse_generated_bad_values(ctor_field, value):
    ctor, field = ctor_field
    try:
        ctor(**{field: value})
    except (ValueError, TypeError) as e:
        assert field in str(e) or field.replace("_", " ") in str(e), (field, value, str(e))
    else:
        # a value that is legal for this field (0 for seed, None for an optional one, ...): it must then be
        # usable, not silently wrong; the only legal values here are these
        legal = {("CPGConfig", "seed", 0), ("CPGConfig", "n_joints", 0), ("CPGConfig", "pfn_size", 0),
                 ("CPGConfig", "neurons_per_joint", 0), ("CPGConfig", "motor_inh_fraction", 0),
                 ("CPGConfig", "w_chain", 0), ("CPGConfig", "w_chain", -1), ("CPGConfig", "w_chain", -7.25),
                 ("ReSuMe", "a_d", 0), ("ReSuMe", "a_l", 0), ("ReSuMe", "A_d", 0), ("ReSuMe", "A_l", 0),
                 ("ReSuMe", "a_d", -1), ("ReSuMe", "a_l", -1), ("ReSuMe", "A_d", -1), ("ReSuMe", "A_l", -1),
                 ("ReSuMe", "a_d", -7.25), ("ReSuMe", "a_l", -7.25), ("ReSuMe", "A_d", -7.25), ("ReSuMe", "A_l", -7.25),
                 ("ReSuMe", "pre_shift_ms", 0), ("ReSuMe", "pre_shift_ms", -1), ("ReSuMe", "pre_shift_ms", -7.25),
                 ("ReSuMe", "discretise_ms", None), ("TrainConfig", "hold_ms", None), ("TrainConfig", "hold_ms", 0),
                 ("TrainConfig", "margin_mv", 0), ("TrainConfig", "skip_cycles", 0), ("TrainConfig", "weight_noise", 0),
                 ("TrainConfig", "aim_gap_ms", None), ("TrainConfig", "aim_gap_ms", 0), ("TrainConfig", "end_guard_ms", None),
                 ("TrainConfig", "end_guard_ms", 0), ("TrainConfig", "tonic_hz", (1.0,)), ("CPGConfig", "pfn_indegree", 0),
                 ("RateSchedule", "rates", (1.0,)), ("make_params", "t_ref", 0), ("make_params", "n", 0)}
        name = getattr(ctor, "__name__", "")
        assert (name, field, value) in legal, (name, field, value)
