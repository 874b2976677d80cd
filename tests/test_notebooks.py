"""Every notebook of ``notebooks/`` runs clean at its small size (``FULL = False``).

Executed with nbclient in a fresh kernel (the same thing ``pytest --nbmake notebooks/`` does);
the committed files carry no outputs, and they match what ``notebooks/make_notebooks.py`` writes.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))


def test_there_are_notebooks_and_they_are_stripped():
    assert len(NAMES) >= 4
    for name in NAMES:
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(not c.get("outputs") and c.get("execution_count") is None for c in code), name
        assert "parameters" in code[0].metadata.get("tags", []), name
        assert "FULL" in code[0].source, name


def test_committed_notebooks_match_the_generator():
    sys.path.insert(0, str(NOTEBOOKS))
    try:
        import make_notebooks
    finally:
        sys.path.remove(str(NOTEBOOKS))
    for name, cells in make_notebooks.NOTEBOOKS.items():
        want = make_notebooks.build(name, cells)
        have = nbformat.read(NOTEBOOKS / name, as_version=4)
        assert [c.source for c in have.cells] == [c.source for c in want.cells], name


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_clean_at_small_size(name, tmp_path, monkeypatch):
    monkeypatch.setenv("SLAMKIT_NOTEBOOK_FULL", "0")
    monkeypatch.setenv("SLAMKIT_NOTEBOOK_OUT", str(tmp_path))
    shared = os.environ.get("SLAMKIT_SHARED_DATA") or NOTEBOOKS.parents[1] / "shared" / "data"
    if Path(shared).is_dir():  # notebook 5 scores against GPS when it is there, says so if not
        monkeypatch.setenv("SLAMKIT_DATA", str(shared))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError naming the cell on any error
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code)  # every cell ran
