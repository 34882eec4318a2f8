"""``CPGJAX_REQUIRE_NEST=1`` (set by ``.ci/run``) turns every NEST skip into a failure: the exactness suite
cannot pass by being skipped. Checked in child pytest runs where ``import nest`` fails."""
import os
import shutil
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
STRAY = "import pytest\n\n\ndef test_stray_importorskip():\n    pytest.importorskip('nest')\n"


def _child(tmp_path, require: str, rootdir: str, *tests):
    fake = tmp_path / "fake"
    fake.mkdir(exist_ok=True)
    (fake / "nest.py").write_text("raise ModuleNotFoundError(\"No module named 'nest' (hidden on purpose)\")\n")
    env = dict(os.environ, CPGJAX_REQUIRE_NEST=require,
               PYTHONPATH=os.pathsep.join([str(fake), HERE, os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", rootdir,
                        *tests], cwd=rootdir, env=env, capture_output=True, text=True, timeout=600)
    out = r.stdout + r.stderr
    return r.returncode, out, out.strip().splitlines()[-1]


@pytest.mark.parametrize("require", ["1", ""])
def test_nest_skips_fail_only_when_required(tmp_path, require):
    # the suite's own gates: module level (the exactness suite) and inside a test
    rc, out, last = _child(tmp_path, require, HERE, "test_nest_equivalence.py",
                           "test_inputs.py::test_poisson_mean_matches_nest")
    # a stray pytest.importorskip("nest") written anywhere later, under the same conftest
    stray = tmp_path / "stray"
    stray.mkdir()
    shutil.copy(os.path.join(HERE, "conftest.py"), stray / "conftest.py")
    (stray / "test_stray.py").write_text(STRAY)
    rc2, out2, last2 = _child(tmp_path, require, str(stray), "test_stray.py")
    if require:
        assert rc != 0 and "CPGJAX_REQUIRE_NEST is set" in out and "skipped" not in last, out[-3000:]
        assert rc2 != 0 and "CPGJAX_REQUIRE_NEST is set" in out2 and "1 failed" in last2, out2[-3000:]
    else:  # without the variable a missing NEST skips, as on a user's machine
        assert rc == 0 and "skipped" in last and "failed" not in last, out[-3000:]
        assert rc2 == 0 and "1 skipped" in last2, out2[-3000:]
