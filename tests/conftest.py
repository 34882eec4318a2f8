import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering in the tests (before MuJoCo is imported)

import numpy as np
import pytest


def random_network(seed: int, n: int):
    """A random NEST-shaped network: the paper's PFN parameter ranges mixed with NEST defaults, both weight
    signs, delays 0.1-3 ms, autapses and multapses, three spike generators."""
    rng = np.random.default_rng(seed)
    pfn = rng.random(n) < 0.5
    neurons = {
        "C_m": np.where(pfn, rng.uniform(100, 300, n), 250.0),
        "E_L": np.where(pfn, rng.uniform(-90, -70, n), -70.0),
        "tau_m": np.where(pfn, rng.uniform(9, 30, n), 10.0),
        "V_th": np.where(pfn, rng.uniform(-50, -30, n), -55.0),
        "I_e": np.where(pfn, rng.uniform(0, 150, n), 0.0),
        "t_ref": rng.choice([0.5, 1.0, 2.0], n),
        "tau_syn_ex": rng.choice([2.0, 0.5, 3.0], n),
        "tau_syn_in": rng.choice([2.0, 1.0, 5.0], n),
    }
    neurons["V_reset"] = np.minimum(np.where(pfn, rng.uniform(-90, -60, n), -70.0), neurons["V_th"] - 1)
    neurons["V_m"] = neurons["E_L"] + rng.uniform(0, 10, n)
    s = int(n * rng.uniform(3, 10))
    pre, post = rng.integers(0, n, s), rng.integers(0, n, s)
    pre[:3], post[:3] = np.arange(3) % n, np.arange(3) % n  # autapses
    pre[3:5], post[3:5] = 1 % n, 2 % n  # a multapse
    conns = {"pre": pre, "post": post, "weight": rng.uniform(-400, 700, s),
             "delay": rng.integers(1, 31, s) * 0.1}
    g = 3
    m = int(n * 1.5)
    gens = {"spike_times": [np.unique(rng.integers(1, 10000, 150)) * 0.1 for _ in range(g)],
            "source": rng.integers(0, g, m), "target": rng.integers(0, n, m),
            "weight": rng.uniform(300, 1500, m), "delay": rng.integers(1, 31, m) * 0.1}
    return neurons, conns, gens


#: ``CPGJAX_REQUIRE_NEST=1`` (set by ``.ci/run``): every test that compares against the real NEST simulator
#: must run. A missing or broken ``nest`` then fails those tests instead of skipping them, so a CI run cannot
#: pass with the exactness suite silently skipped.
REQUIRE_NEST = os.environ.get("CPGJAX_REQUIRE_NEST", "") not in ("", "0")


def require_nest():
    """The ``nest`` module, for a test that compares against NEST: skipped when NEST cannot be imported,
    unless ``CPGJAX_REQUIRE_NEST=1``, where the import error fails the test."""
    if REQUIRE_NEST:
        try:
            import nest
        except Exception as e:  # ImportError, or NEST's own start-up failing
            pytest.fail(f"CPGJAX_REQUIRE_NEST is set but NEST cannot be imported: {type(e).__name__}: {e}",
                        pytrace=False)
        return nest
    return pytest.importorskip("nest")


@pytest.fixture(scope="session")
def nest_available():
    return require_nest()


def _is_nest_skip(report) -> bool:
    lr = report.longrepr
    reason = lr[2] if isinstance(lr, tuple) and len(lr) == 3 else str(lr)
    return "nest" in reason.lower()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under ``CPGJAX_REQUIRE_NEST=1`` a skip whose reason names NEST (a stray ``importorskip("nest")``, a
    skip written later) is reported as a failure."""
    outcome = yield
    rep = outcome.get_result()
    if REQUIRE_NEST and rep.skipped and _is_nest_skip(rep):
        rep.outcome = "failed"
        rep.longrepr = f"CPGJAX_REQUIRE_NEST is set, but this test skipped: {rep.longrepr}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """The same for a whole module skipped at import (module-level ``importorskip("nest")``)."""
    outcome = yield
    rep = outcome.get_result()
    if REQUIRE_NEST and rep.skipped and _is_nest_skip(rep):
        rep.outcome = "failed"
        rep.longrepr = f"CPGJAX_REQUIRE_NEST is set, but this module skipped: {rep.longrepr}"
