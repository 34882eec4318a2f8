"""The trainer's per-target step and its traced hyperparameters: a sweep over the numbers compiles the epoch
once; the numbers given to the Trainer directly equal the same numbers in the TrainConfig; a transform that is
off reads no number."""
import numpy as np
import pytest

import jax

from cpgjax.learn.step import make_hyper, make_static
from cpgjax.learn.train import Trainer, prepare, static_of
from tests.test_train import TEST_CPG, TEST_TRAIN

#: every hyperparameter a lever sweep varies, three values each (the base has every transform on)
SWEEP = {
    "learning_rate": (0.5, 1.0, 2.0),
    "tau": (2.0, 4.0, 8.0),
    "margin_mv": (0.5, 1.0, 2.0),
    "hold_ms": (0.5, 1.0, 1.5),
    "aim_gap_ms": (2.0, 3.0, 4.0),
    "weight_noise": (0.01, 0.02, 0.05),
}
EPOCHS = 4  # in the first epochs every motor neuron is silent at both thresholds: the margin acts from epoch 3
BASE = TEST_TRAIN.replace(margin_mv=1.0, hold_ms=1.0, aim_gap_ms=3.0, weight_noise=0.02, epochs=3)


class Compiles:
    """Counts XLA backend compilations while active."""

    def __enter__(self):
        self.n = 0
        self._on = True

        def listen(name, *_a, **_k):
            if self._on and name == "/jax/core/compile/backend_compile_duration":
                self.n += 1

        jax.monitoring.register_event_duration_secs_listener(listen)
        return self

    def __exit__(self, *exc):
        self._on = False


def _configs():
    for name, values in SWEEP.items():
        for v in values:
            if name == "tau":
                yield name, v, BASE.replace(rule=BASE.rule.replace(tau_d=v, tau_l=v))
            else:
                yield name, v, BASE.replace(**{name: v})


@pytest.fixture(scope="module")
def problem():
    return prepare(TEST_CPG, BASE, n_random=3, pool_sizes=[4, 7, 10], target_seed=2)


def test_a_sweep_over_the_hyperparameters_compiles_the_epoch_once(problem):
    base = Trainer(problem)
    for _ in range(EPOCHS):
        base.step()  # the first compilation (and every small helper's)
    w_base = float(np.abs(base.weights(np.float64)).sum())
    figures = {}
    with Compiles() as c:
        for name, v, tc in _configs():
            p = problem._replace(train_config=tc)
            assert static_of(p) == static_of(problem)
            tr = Trainer(p)
            for _ in range(EPOCHS):
                tr.step()
            figures[name, v] = float(np.abs(tr.weights(np.float64)).sum())
    print(f"\n{len(figures)} configurations, {c.n} compilations")
    assert len(figures) == 18
    assert c.n == 0
    # the numbers reach the program: the learning rate, the rule's constants and the margin change the weights, and
    # the configurations equal to the base give its weights exactly
    for name in ("learning_rate", "tau", "margin_mv"):
        assert len({figures[name, v] for v in SWEEP[name]}) == 3, name
    same = [k for k, (name, v, tc) in zip(figures, _configs()) if tc == BASE]
    assert len(same) >= 4 and all(figures[k] == w_base for k in same)


def test_the_count_sees_a_structural_change(problem):
    """The control: turning a transform off is another program, and the counter sees it compile."""
    with Compiles() as c:
        Trainer(problem._replace(train_config=BASE.replace(hold_ms=None))).step()
    assert c.n >= 1


def test_hyper_given_to_the_trainer_equals_the_config(problem):
    tc = BASE.replace(learning_rate=0.7, margin_mv=1.5, rule=BASE.rule.replace(tau_d=5.0, tau_l=5.0))
    a = Trainer(problem._replace(train_config=tc))
    with jax.enable_x64(tc.x64):
        b = Trainer(problem, hyper=make_hyper(tc))
    for _ in range(3):
        ra, rb = a.step(), b.step()
        assert ra == rb
    np.testing.assert_array_equal(a.weights(), b.weights())


def test_a_transform_that_is_off_reads_no_number():
    off = TEST_TRAIN.replace(hold_ms=None, aim_gap_ms=None, end_guard_ms=None, margin_mv=0.0, weight_noise=0.0)
    s = make_static(off, TEST_CPG, 10, 8)
    assert not (s.hold or s.aim or s.guard or s.noise or s.window) and s.variants == 1
    h = make_hyper(off)
    assert float(h.hold_ms) == 0.0 and float(h.margin_mv) == 0.0
