"""The documentation site builds without a warning, and its API pages list every public name.

The site is mkdocs + mkdocs-material + mkdocstrings (the `docs` extra, part of `test`). The
API reference lives in docs/api/, one page per layer, one ``::: dajax.NAME`` entry per name
of ``dajax.__all__``: a name added to ``__all__`` needs its entry on the page of its layer.
"""

import collections
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import dajax

ROOT = Path(__file__).resolve().parents[1]
API = ROOT / "docs" / "api"
ENTRY = re.compile(r"^:::\s*dajax\.([A-Za-z_][A-Za-z0-9_]*)\s*$", re.MULTILINE)
BUILD_TIMEOUT_S = 600  # about 10 s on a quiet 2-core machine; generous for a loaded one


def api_entries() -> dict[str, list[str]]:
    """Each name with a ``::: dajax.NAME`` entry, and the API pages it appears on."""
    pages = collections.defaultdict(list)
    for page in sorted(API.glob("*.md")):
        for name in ENTRY.findall(page.read_text()):
            pages[name].append(page.name)
    return dict(pages)


def test_every_public_name_has_an_entry_in_the_api_pages():
    entries = api_entries()
    missing = [name for name in dajax.__all__ if name not in entries]
    assert missing == [], (
        f"names of dajax.__all__ without a '::: dajax.NAME' line in docs/api/*.md: {missing}; "
        "add each to the page of its layer (core, model, simulation or tuning)"
    )


def test_the_api_pages_list_only_public_names_once_each():
    entries = api_entries()
    assert [n for n in entries if n not in dajax.__all__] == []
    assert {n: p for n, p in entries.items() if len(p) > 1} == {}


def test_the_entry_pattern_sees_an_entry():
    text = "# Model\n\n::: dajax.rollout\n\n::: dajax.__version__\n    options:\n\n`::: dajax.no`\n"
    assert ENTRY.findall(text) == ["rollout", "__version__"]


@pytest.mark.slow
def test_the_site_builds_strictly(tmp_path):
    """``mkdocs build --strict``: a broken link or anchor, a reference that does not
    resolve, a docstring that griffe cannot parse, any warning fails it."""
    # (Material for MkDocs' end-of-life banner is no build warning: docs/development.md)
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    try:
        done = subprocess.run(
            [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=BUILD_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"mkdocs build took over {BUILD_TIMEOUT_S} s:\n{e.stdout}\n{e.stderr}")
    output = f"{done.stdout}\n{done.stderr}"
    problems = [line for line in output.splitlines() if re.match(r"\s*(WARNING|ERROR)\b", line)]
    assert done.returncode == 0 and problems == [], f"mkdocs build --strict failed:\n{output}"
    assert (tmp_path / "index.html").is_file()
    assert (tmp_path / "api" / "tuning" / "index.html").is_file()


def test_every_path_the_docs_name_exists():
    """Files and folders of the repository that a page names (``src/dajax/...``,
    ``tests/...``, ...) exist: a module that moves takes its mentions along. The dated
    performance log is history, and keeps the paths of its day."""
    from test_readme import NAMED, exists

    missing = {}
    for page in sorted((ROOT / "docs").rglob("*.md")):
        if page.name == "performance.md":
            continue
        gone = sorted(p for p in set(NAMED.findall(page.read_text())) if not exists(p))
        if gone:
            missing[str(page.relative_to(ROOT))] = gone
    assert missing == {}
