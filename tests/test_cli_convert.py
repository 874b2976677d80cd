"""``slamkit convert`` and ``slamkit export``: rows left out are counted (and refused with
``--strict``), a bad output is one line before anything is read, and the PyFG and g2o formats
go both ways: a dataset written and read back gives SAM the same estimate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamkit.cli import main
from slamkit.datasets import load
from slamkit.datasets.builtin import gtsam_data_file
from slamkit.datasets.converters import ReadOptions, check_output, convert, dropped_rows
from slamkit.errors import DatasetError
from slamkit.experiments.methods import run_method
from slamkit.types import Log


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("slamkit: error: "), err
    return err[0]


@pytest.fixture(scope="module")
def plaza2_mat() -> Path:
    return gtsam_data_file("Plaza2_.mat")


@pytest.fixture(scope="module")
def cut_plaza2(tmp_path_factory, plaza2_mat) -> tuple[Path, int, int]:
    """Plaza2 with its odometry cut to the first half: the ranges after the last pose attach to
    no pose. Returns the file, the ranges in it and how many fall outside the run."""
    import scipy.io

    mat = {k: v for k, v in scipy.io.loadmat(str(plaza2_mat)).items() if not k.startswith("__")}
    dr = mat["DR"][: len(mat["DR"]) // 2]
    mat["DR"] = dr
    t = mat["TD"][:, 0]
    first = (mat["DRp"] if "DRp" in mat else mat["GT"])[0, 0]
    outside = int(((t < first) | (t > dr[-1, 0])).sum())
    path = tmp_path_factory.mktemp("cut") / "plaza2-cut.mat"
    scipy.io.savemat(str(path), mat)
    return path, len(t), outside


# --------------------------------------------------------------------------------------------
# rows left out


def test_ranges_outside_the_run_are_counted_on_stderr(cut_plaza2, tmp_path, capsys):
    path, total, outside = cut_plaza2
    assert 0 < outside < total
    out = tmp_path / "cut.npz"
    assert main(["convert", "cmu", str(path), "-o", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"slamkit: warning: left out {outside} of {total} ranges outside the run's time span"
    ]
    assert len(Log.load(out).measurements) == total - outside


def test_strict_refuses_to_leave_rows_out(cut_plaza2, tmp_path, capsys, plaza2_mat):
    path, total, outside = cut_plaza2
    out = tmp_path / "cut.npz"
    assert main(["convert", "cmu", str(path), "-o", str(out), "--strict"]) == 2
    line = _one_error_line(capsys)
    assert f"would leave out {outside} of {total} ranges outside the run's time span" in line
    assert not out.exists()
    # the whole run leaves nothing out: --strict changes nothing
    assert main(["convert", "cmu", str(plaza2_mat), "-o", str(out), "--strict"]) == 0
    assert out.exists() and not capsys.readouterr().err


def test_every_drop_count_a_loader_records_is_read_back(shared_data):
    """Victoria Park leaves out 8 detections outside its inputs and the one impossible GPS fix
    (its loader's meta), each counted of what was read."""
    log = load("victoria-park", data_dir=shared_data)
    dropped = {d.what: (d.rows, d.total) for d in dropped_rows(log)}
    outside = dropped["detections outside the inputs' time span"]
    assert outside == (8, len(log.measurements) + 8)
    assert dropped["GPS fixes at impossible jumps"][0] == 1
    assert dropped_rows(load("plaza2")) == []


PYFG = """VERTEX_SE2 0 A0 0 0 0
VERTEX_SE2 1 A1 1 0 0
VERTEX_XY L0 2 1
VERTEX_SE2:PRIOR 0 A0 0 0 0 0.01 0 0 0.01 0 0.01
EDGE_SE2 1 A0 A1 1 0 0 0.01 0 0 0.01 0 0.001
EDGE_RANGE 1 A1 L0 1.41 0.04
VERTEX_XY:PRIOR 0 L0 2 1 0.01 0 0.01
"""


def test_a_graph_file_read_leniently_counts_the_records_it_drops(tmp_path, capsys):
    src = tmp_path / "anchor.pyfg"
    src.write_text(PYFG)
    out = str(tmp_path / "anchor.npz")
    assert main(["convert", "pyfg", str(src), "-o", out]) == 2
    assert "a landmark prior" in _one_error_line(capsys)
    assert main(["convert", "pyfg", str(src), "-o", out, "--lenient"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "slamkit: warning: left out 1 records a Log cannot hold: a landmark prior (a known anchor)"
    ]
    assert main(["convert", "pyfg", str(src), "-o", out, "--lenient", "--strict"]) == 2
    assert "--strict refuses the records --lenient drops" in _one_error_line(capsys)


def test_read_options_reach_the_graph_readers_and_no_other(tmp_path, plaza2_mat):
    src = tmp_path / "anchorless.pyfg"
    src.write_text(PYFG.replace("VERTEX_XY:PRIOR 0 L0 2 1 0.01 0 0.01\n", ""))
    got = convert("pyfg", [src], tmp_path / "a.npz", options=ReadOptions(truth="none"))
    assert got.log.truth is None
    got = convert("pyfg", [src], tmp_path / "b.npz", options=ReadOptions(truth="vertices"))
    assert got.log.truth is not None and got.log.truth.landmarks[0].tolist() == [2.0, 1.0]
    with pytest.raises(DatasetError, match="no robot 'B'; the file holds A"):
        convert("pyfg", [src], tmp_path / "c.npz", options=ReadOptions(robot="B"))
    with pytest.raises(DatasetError, match="convert g2o: no option --robot"):
        convert("g2o", [src], tmp_path / "d.npz", options=ReadOptions(robot="A"))
    both = ReadOptions(truth="none", lenient=True)
    with pytest.raises(DatasetError, match="convert cmu: no option --truth, --lenient"):
        convert("cmu", [plaza2_mat], tmp_path / "e.npz", options=both)


# --------------------------------------------------------------------------------------------
# outputs


@pytest.mark.parametrize(
    ("output", "extra", "message"),
    [
        ("", [], "output: the path is empty"),
        (".", [], "output '.' is a folder"),
        ("FILE/x.npz", [], "is a file, not a folder"),
        ("x.csv", [], "no format has the suffix .csv"),
        ("x.g2o", ["--to", "pyfg"], "has the suffix of g2o, not of pyfg"),
        ("x.pyfg", ["--floor-sigma", "-1"], "floor_sigma must be 0 or in [1e-150, 1e150]"),
    ],
)
@pytest.mark.parametrize("command", ["convert", "export"])
def test_a_bad_output_is_one_line_before_any_input_is_read(
    tmp_path, capsys, monkeypatch, command, output, extra, message
):
    """The input does not exist: the output's error comes first, so nothing was read."""
    monkeypatch.chdir(tmp_path)
    Path("FILE").write_text("")
    source = ["cmu", "no-such-input.mat"] if command == "convert" else ["no-such-dataset.npz"]
    assert main([command, *source, "-o", output, *extra]) == 2
    assert message in _one_error_line(capsys)


def test_an_output_without_a_suffix_is_a_log_npz(tmp_path):
    assert check_output(tmp_path / "run") == (tmp_path / "run.npz", "npz")
    assert check_output(tmp_path / "run", "pyfg") == (tmp_path / "run", "pyfg")
    assert check_output(tmp_path / "new" / "run.G2O") == (tmp_path / "new" / "run.G2O", "g2o")


# --------------------------------------------------------------------------------------------
# the field's formats, both ways


def _sam(log: Log) -> object:
    return run_method("sam", log, options={"covariances": "none"})


def test_plaza1_through_pyfg_gives_sam_the_same_estimate(tmp_path, capsys):
    """Equivalence: Plaza1 exported to PyFG and converted back is the same graph, so SAM's
    estimate agrees to a millimetre (the files hold 12 significant digits; the difference left
    is the optimiser's stopping point)."""
    pyfg, back = tmp_path / "plaza1.pyfg", tmp_path / "plaza1.npz"
    assert main(["export", "plaza1", "-o", str(pyfg)]) == 0
    assert main(["convert", "pyfg", str(pyfg), "-o", str(back)]) == 0
    assert "wrote" in capsys.readouterr().out
    log, read = load("plaza1"), Log.load(back)
    assert read.num_poses == log.num_poses and len(read.measurements) == len(log.measurements)
    a, b = _sam(log), _sam(read)
    np.testing.assert_allclose(b.poses[:, :2], a.poses[:, :2], atol=1e-3)
    assert sorted(b.landmarks) == sorted(a.landmarks)
    for j, xy in a.landmarks.items():
        np.testing.assert_allclose(b.landmarks[j], xy, atol=1e-3)


def test_sim_floor_through_g2o_gives_sam_the_same_estimate(tmp_path):
    """The same through g2o for bearing-range data (the Ackermann controls written as their
    odometry increments, with their propagated covariance)."""
    g2o = tmp_path / "floor.g2o"
    assert main(["export", "sim-floor", "--seed", "2", "-o", str(g2o)]) == 0
    got = convert("g2o", [g2o], tmp_path / "floor", options=ReadOptions(truth="auto"))
    assert got.path == tmp_path / "floor.npz" and got.dropped == []
    log = load("sim-floor", seed=2)
    assert got.log.truth is not None  # the vertices were the truth
    a, b = _sam(log), _sam(got.log)
    np.testing.assert_allclose(b.poses[:, :2], a.poses[:, :2], atol=1e-3)
    for j, xy in a.landmarks.items():
        np.testing.assert_allclose(b.landmarks[j], xy, atol=1e-3)


def test_what_a_format_cannot_hold_is_one_line(tmp_path, capsys):
    assert main(["export", "plaza2", "-o", str(tmp_path / "p.g2o")]) == 2
    assert "range-only; g2o has no planar range edge" in _one_error_line(capsys)
    assert not (tmp_path / "p.g2o").exists()
