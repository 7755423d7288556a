"""Every file or folder of this repository that the README names exists in a clone."""

import re
from pathlib import Path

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
