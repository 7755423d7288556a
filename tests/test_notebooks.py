"""Every notebook in notebooks/ runs top to bottom without an error, and is committed without
outputs (so that what is committed is what the code produces when run).

The notebooks run here in their quick mode (``DAJAX_NOTEBOOK_QUICK=1``, read in each notebook's
first cell): fewer tuning steps, smaller grids and batches, shorter moves, and Adam in place of
L-BFGS where no test compiles the same problem (notebook 04's nominal and noise tuning,
notebook 02's own-cost cell; Adam's step compiles in about half the time). That checks that every cell runs and draws; the numbers quoted in the notebooks' text are from a full run (run them
without the variable set, e.g. ``jupyter execute notebooks/02_gradient_tuning.ipynb``)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

FOLDER = Path(__file__).resolve().parents[1] / "notebooks"
#: Every notebook under notebooks/, at any depth (Jupyter's checkpoint copies aside).
NOTEBOOKS = sorted(p for p in FOLDER.rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts)


def test_there_are_notebooks():
    """The list the tests below run is every notebook there is (a new one is added here)."""
    assert [p.relative_to(FOLDER).with_suffix("").as_posix() for p in NOTEBOOKS] == [
        "01_paper_reproduction",
        "02_gradient_tuning",
        "03_sweeps_and_stability",
        "04_robustness",
        "05_trust",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    assert all(
        not c.get("outputs") and not c.get("execution_count")
        for c in nb.cells
        if c.cell_type == "code"
    )


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, monkeypatch):
    """The notebook runs in quick mode without an error and draws at least one figure. The
    kernel is started by the client and inherits this process's environment, so setting
    DAJAX_NOTEBOOK_QUICK=1 here turns the notebook's quick mode on."""
    monkeypatch.setenv("DAJAX_NOTEBOOK_QUICK", "1")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()  # raises CellExecutionError, with the cell and its traceback, on any error
    images = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert images > 0, "the notebook drew no figure"
