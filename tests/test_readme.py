"""The README: every file or folder it names exists in a clone, it stays a short guide
without commits, dates or times of day, and its quickstart runs."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Paths in the README's text (under a top-level folder of the repository, or the folder above
# a clone, which a clone does not have) and the targets of its Markdown links and images.
NAMED = re.compile(
    r"(?<![\w/])((?:src|tests|docs|notebooks|tune|benchmarks|\.ci|shared)/[\w./*-]*[\w*])"
)
LINKED = re.compile(r"\]\(([^)#\s]+)\)")


def named_paths(text: str) -> set[str]:
    return set(NAMED.findall(text)) | {p for p in LINKED.findall(text) if "://" not in p}


def exists(path: str) -> bool:
    return any(ROOT.glob(path)) if "*" in path else (ROOT / path).exists()


def test_every_path_the_readme_names_exists():
    paths = named_paths((ROOT / "README.md").read_text())
    assert len(paths) > 10  # the figures, notebooks, docs and scripts it points to
    assert [p for p in sorted(paths) if not exists(p)] == []


def test_the_check_sees_a_path_that_is_not_there():
    text = "see `shared/design/model.md` and ![frame](docs/figures/no_such.png), and tune/_setup.py"
    paths = named_paths(text)
    assert paths == {"shared/design/model.md", "docs/figures/no_such.png", "tune/_setup.py"}
    assert [p for p in sorted(paths) if not exists(p)] == [
        "docs/figures/no_such.png",
        "shared/design/model.md",
    ]


# The README is a user's guide: short, and free of what goes stale (a commit, a date, a time
# of day). Measurements live on docs/benchmarks.md, which benchmarks/run.py writes, and
# their history in git and docs/performance.md.
MAX_LINES = 250
# a commit hash: 7-40 hex characters with at least one digit and one letter a-f
COMMIT = re.compile(r"\b(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b")
DATE = re.compile(r"\b\d{4}-\d{2}-\d{2}\b")
CLOCK = re.compile(r"\b(?:[01]?\d|2[0-3]):[0-5]\d\b")
QUICKSTART = re.compile(r"^## Quickstart\n(?:(?!^## ).)*?^```python\n(.*?)^```", re.M | re.S)


def stale(text: str) -> dict[str, list[str]]:
    found = {"commit": COMMIT.findall(text), "date": DATE.findall(text)}
    found["clock time"] = CLOCK.findall(text)
    return {kind: hits for kind, hits in found.items() if hits}


def test_the_readme_is_short():
    n = len((ROOT / "README.md").read_text().splitlines())
    assert n <= MAX_LINES, f"README.md has {n} lines; at most {MAX_LINES}"


def test_the_readme_has_no_commit_date_or_clock_time():
    assert stale((ROOT / "README.md").read_text()) == {}


def test_the_stale_check_sees_a_commit_a_date_and_a_time():
    text = "measured at 3d3cb90 on 2026-12-20 at 23:10; 1000000 B, deadbeef, 10:1, cafe00"
    assert stale(text) == {"commit": ["3d3cb90"], "date": ["2026-12-20"], "clock time": ["23:10"]}
    assert stale("a 1e-4 tolerance, 12 log-gains, 0.5 s, ratio 2.5-5, node0:1234") == {}


def quickstart() -> str:
    found = QUICKSTART.search((ROOT / "README.md").read_text())
    assert found, "README.md has no ```python block under '## Quickstart'"
    return found.group(1)


def test_the_quickstart_is_at_most_20_lines():
    lines = quickstart().splitlines()
    assert 0 < len(lines) <= 20, f"the quickstart has {len(lines)} lines; at most 20"


@pytest.mark.slow
def test_the_quickstart_runs(capsys):
    """The README's quickstart, as it is: simulate, tune, certify the paper's case."""
    exec(compile(quickstart(), "README.md (quickstart)", "exec"), {"__name__": "quickstart"})
    out = capsys.readouterr().out
    assert "diverged: False" in out and "(lm)" in out and "stable: True" in out, out


def test_the_readmes_speed_numbers_come_from_the_benchmarks_page():
    """The README quotes docs/benchmarks.md, which benchmarks/run.py writes: a number in its
    "Speed" section that the page does not hold was measured elsewhere, or has gone stale."""
    readme = (ROOT / "README.md").read_text()
    section = re.search(r"^## Speed\n(.*?)(?=^## )", readme, re.M | re.S)
    assert section, "README.md has no '## Speed' section"
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    numbers = re.findall(r"(?<![\w.])\d+(?:[.,]\d+)*(?:e[+-]?\d+)?(?!\w)", section.group(1))
    assert [n for n in numbers if n not in page] == []
