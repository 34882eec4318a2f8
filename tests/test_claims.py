"""Every figure the documentation quotes matches the results file it comes from (``benchmarks/claims.py``), and
every results file says where it was made."""
import json
import os
import sys

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

import claims  # noqa: E402

#: Results files made before results recorded their provenance (commit, versions, CPU). Each is to be rerun;
#: the test fails when one of them gains its provenance, so the list only shrinks.
NOT_YET_RERUN: set = set()  # every results file records where it was made


def test_every_quoted_figure_matches_its_results_file():
    assert claims.check() == []


def test_a_wrong_figure_or_a_rerun_with_other_figures_is_caught(tmp_path):
    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "benchmarks" / "results" / "r.json").write_text(json.dumps({"x": 1.06, "n": 256}))
    (tmp_path / "doc.md").write_text("a mean shift of 1.06 ms over 256 targets\n")
    ok = [("doc.md", "a mean shift of {} ms over {} targets", "r.json", [(lambda d: d["x"], ".2f"), (lambda d: d["n"], "d")])]
    assert claims.check(ok, root=str(tmp_path)) == []
    (tmp_path / "doc.md").write_text("a mean shift of 0.96 ms over 256 targets\n")  # the text's figure is off
    assert len(claims.check(ok, root=str(tmp_path))) == 1
    (tmp_path / "doc.md").write_text("a mean shift of 1.06 ms over 256 targets\n")
    (tmp_path / "benchmarks" / "results" / "r.json").write_text(json.dumps({"x": 1.21, "n": 256}))  # a rerun
    (msg,) = claims.check(ok, root=str(tmp_path))
    assert "1.21" in msg and "r.json" in msg
    missing = [("doc.md", "{} ms", "r.json", [(lambda d: d["nope"], ".2f")])]
    assert "cannot read it" in claims.check(missing, root=str(tmp_path))[0]


def test_results_files_record_where_they_were_made():
    d = os.path.join(ROOT, "benchmarks", "results")
    lacking, gained = [], []
    for name in sorted(os.listdir(d)):
        if not name.endswith(".json"):
            continue
        with open(os.path.join(d, name)) as f:
            r = json.load(f)
        prov = r.get("provenance") if isinstance(r, dict) else None
        text = json.dumps(r)
        assert "/tmp/" not in text and "/home/" not in text and "/work/" not in text, f"{name} holds a machine path"
        if prov is None and name not in NOT_YET_RERUN:
            lacking.append(name)
        if prov is not None:
            assert {"commit", "versions", "cpu"} <= set(prov) and {"jax", "cpgjax"} <= set(prov["versions"]), name
            if name in NOT_YET_RERUN:
                gained.append(name)
    assert not lacking, f"results files without provenance: {lacking}"
    assert not gained, f"rerun with provenance, take them off NOT_YET_RERUN: {gained}"


def test_the_results_index_in_benchmarks_readme_is_current():
    """benchmarks/README.md opens with the table of every results file and where it was made; it is the one
    ``python benchmarks/claims.py --index`` writes from the files themselves."""
    text = open(os.path.join(ROOT, "benchmarks", "README.md")).read()
    assert claims.INDEX_START in text and claims.INDEX_END in text
    table = text.split(claims.INDEX_START, 1)[1].split(claims.INDEX_END, 1)[0].strip()
    assert table == claims.index_table(), "rerun: python benchmarks/claims.py --index, and paste the table"
    for name in os.listdir(os.path.join(ROOT, "benchmarks", "results")):
        if name.endswith(".json"):
            assert claims.made_by(name), f"{name}: no script in claims.MADE_BY"
