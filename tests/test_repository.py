"""The repository speaks for itself: no file a user gets cites notes outside it (a design file that is not
``docs/design.md``, issue numbers of a tracker the user has no access to)."""
import pathlib
import re
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]
FORBIDDEN = re.compile(r"DESIGN\.md|\.\./shared|\b[Ii]ssue\s*#?\d+|\bissues? \d+\b")


def _tracked_text_files():
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for name in out.split():
        p = ROOT / name
        if p.suffix in {".py", ".md", ".toml", ".cfg", ".txt", ".ino", ".h", ".c", ".cpp", ".yml", ".yaml"} \
                or name.startswith(".ci/"):
            yield p


def test_no_file_cites_notes_outside_the_repository():
    hits = []
    for p in _tracked_text_files():
        if not p.is_file() or p == pathlib.Path(__file__).resolve():
            continue
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if FORBIDDEN.search(line):
                hits.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()[:100]}")
    assert not hits, "references to notes a user does not have:\n" + "\n".join(hits)


def test_the_check_itself_catches_a_reference():
    design, issue = "DESIGN" + ".md", "iss" + "ue 10"  # spelled apart, so this file itself holds neither
    assert FORBIDDEN.search(f"as measured ({issue}, point 2)")
    assert FORBIDDEN.search(f"see {design} section 3")
    assert not FORBIDDEN.search("see docs/design.md, section \"The robot\"")
