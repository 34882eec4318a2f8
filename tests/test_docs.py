"""The documentation builds: ``mkdocs build --strict`` (the guide, the design notes and the API reference from
the docstrings) fails on a broken link or a reference mkdocstrings cannot resolve."""
import os
import shutil
import subprocess
import sys

ROOT = os.path.join(os.path.dirname(__file__), "..")


def _build(root, out):
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)], cwd=root,
                          capture_output=True, text=True, timeout=600)


def test_docs_build_strict(tmp_path):
    r = _build(ROOT, tmp_path / "site")
    assert r.returncode == 0, r.stderr[-3000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "run_ms" in api and "Simulator" in api and "Checkpointer" in api  # the docstrings are in


def test_a_broken_link_fails_the_build(tmp_path):
    src = tmp_path / "repo"
    shutil.copytree(os.path.join(ROOT, "docs"), src / "docs")
    shutil.copy(os.path.join(ROOT, "mkdocs.yml"), src / "mkdocs.yml")
    (src / "mkdocs.yml").write_text((src / "mkdocs.yml").read_text().replace("  - API reference: api.md\n", ""))
    (src / "docs" / "api.md").unlink()
    with open(src / "docs" / "index.md", "a") as f:
        f.write("\n[a page that is not there](nowhere.md)\n")
    r = _build(src, tmp_path / "site")
    assert r.returncode != 0 and "nowhere.md" in r.stderr
