"""The docs for people stay as written: no tracker numbers, a short README whose links resolve.

* No "issue N" (a tracker that is not in the repository) in the package, the docs, the tests,
  the scripts, the README or the changelog: the count is 0, and a planted line is found.
* README.md has at most 1,000 words and starts with the two commands CI and a stranger run
  (``.ci/run`` runs the second one's test command).
* Every relative link of README.md and docs/*.md names a file that exists.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: A tracker number in prose or code: the word "issue", then an optional space and "#", then digits.
TRACKER = re.compile(r"issue ?#?[0-9]+", re.IGNORECASE)
SEARCHED = ("supercav_casadi", "docs", "tests", "scripts", "README.md", "CHANGELOG.md")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".c", ".h", ".txt", ".json", ".in", ""}
README_MAX_WORDS = 1000
FIRST_COMMANDS = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && supercav reproduce --out runs/reproduce",
    "python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[test]' && python -m pytest -q -n 2 --dist loadfile",
)


def _text_files():
    for name in SEARCHED:
        p = ROOT / name
        files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
        for f in files:
            if f.suffix in TEXT_SUFFIXES and "__pycache__" not in f.parts and ".venv" not in f.parts:
                yield f


def tracker_mentions(files) -> list[str]:
    """``path:line: text`` of every line that names a tracker number."""
    hits = []
    for f in files:
        try:
            text = f.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for i, line in enumerate(text.splitlines(), 1):
            if TRACKER.search(line):
                hits.append(f"{f.relative_to(ROOT) if f.is_relative_to(ROOT) else f}:{i}: {line.strip()}")
    return hits


def test_no_tracker_numbers_anywhere():
    files = [f for f in _text_files() if f.name != Path(__file__).name]  # this file spells the pattern
    assert len(files) > 100  # the package, tests and docs were searched, not an empty list
    hits = tracker_mentions(files)
    assert hits == [], "tracker numbers (say what is tested or changed instead):\n" + "\n".join(hits)


def test_the_tracker_search_finds_a_planted_line(tmp_path):
    f = tmp_path / "planted.py"
    f.write_text("x = 1\n# fixed in Issue #12\n# no number here: issue tracker\n")
    assert tracker_mentions([f]) == [f"{f}:2: # fixed in Issue #12"]


def _words(md: str) -> int:
    return len(md.split())


def test_readme_is_short_and_starts_with_the_two_commands():
    md = (ROOT / "README.md").read_text(encoding="utf-8")
    assert _words(md) <= README_MAX_WORDS, f"README.md has {_words(md)} words (at most {README_MAX_WORDS})"
    block = re.search(r"```bash\n(.*?)```", md, re.S)
    assert block, "README.md: no bash block"
    lines = block.group(1).strip().splitlines()
    assert tuple(lines[:2]) == FIRST_COMMANDS
    assert md.index(block.group(0)) < 400  # on its first lines, before any prose of length
    assert FIRST_COMMANDS[1].split(" && ")[-1] in (ROOT / ".ci" / "run").read_text()


def test_relative_links_of_the_docs_resolve():
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    missing = []
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "CHANGELOG.md"]:
        for target in link.findall(md.read_text(encoding="utf-8")):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (md.parent / target).exists():
                missing.append(f"{md.relative_to(ROOT)}: {target}")
    assert missing == []
