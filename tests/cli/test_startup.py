"""Each command imports what it uses: ``--help`` no numerical library, a filter run neither GTSAM
nor numba nor pandas nor scipy.stats (each a tenth to a half of a second to import). Checked in
a fresh interpreter, on ``sys.modules`` after the command ran."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

HEAVY = ("numpy", "scipy", "scipy.stats", "matplotlib", "pandas", "gtsam", "numba", "networkx")


def _imported_after(argv: list[str], tmp_path) -> set[str]:
    code = (
        "import json, sys\n"
        "from slamkit.cli import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("argv", [["--help"], ["methods"], ["run", "--help"]])
def test_listing_and_help_import_no_numerical_library(argv, tmp_path):
    assert _imported_after(argv, tmp_path) == set()


def test_a_method_s_options_import_its_config_only(tmp_path):
    assert not _imported_after(["methods", "fastslam1"], tmp_path) & {"gtsam", "numba", "pandas"}


def test_a_filter_run_imports_no_smoother_kernel_or_table_library(tmp_path):
    argv = [
        "run",
        "fastslam1",
        "--dataset",
        "sim-pythonrobotics",
        "--particles",
        "10",
        "--no-progress",
        "--plot",
        "--out",
        "out",
    ]
    imported = _imported_after(argv, tmp_path)
    assert (tmp_path / "out" / "metrics.json").exists()  # it ran, scored and drew
    assert {"numpy", "matplotlib"} <= imported
    assert not imported & {"gtsam", "numba", "pandas", "scipy.stats", "networkx"}


def test_a_run_without_plot_imports_no_matplotlib(tmp_path):
    argv = [
        "run",
        "fastslam1",
        "--dataset",
        "sim-pythonrobotics",
        "--particles",
        "10",
        "--no-progress",
        "--out",
        "out",
    ]
    imported = _imported_after(argv, tmp_path)
    assert (tmp_path / "out" / "metrics.json").exists()
    assert not (tmp_path / "out" / "trajectory.png").exists()
    assert "matplotlib" not in imported and "numpy" in imported
