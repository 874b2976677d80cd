"""Every command that takes a dataset takes a Log file too: one written by ``slamkit convert``
and one written by ``Log.save`` give what the registered dataset gives."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slamkit.cli import main
from slamkit.types import Estimate


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """Plaza2 as ``slamkit convert cmu`` writes it (the file the gtsam wheel ships)."""
    from slamkit.datasets.builtin import gtsam_data_file

    out = tmp_path_factory.mktemp("converted") / "plaza2.npz"
    assert (
        main(
            [
                "convert",
                "cmu",
                str(gtsam_data_file("Plaza2_.mat")),
                "-o",
                str(out),
                "--name",
                "plaza2",
            ]
        )
        == 0
    )
    return out


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """sim-floor, seed 3, as ``Log.save`` writes it."""
    from slamkit.datasets import load

    return load("sim-floor", seed=3).save(tmp_path_factory.mktemp("saved") / "floor.npz")


def _run(argv, out) -> tuple[Estimate, dict]:
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    return Estimate.load(out / "estimate.npz"), json.loads((out / "metrics.json").read_text())


def test_run_and_evaluate_on_a_converted_log_are_the_registered_dataset_s(
    converted, tmp_path, capsys
):
    est_file, m_file = _run(["run", "dead-reckoning", "--dataset", str(converted)], tmp_path / "a")
    est_name, m_name = _run(["run", "dead-reckoning", "--dataset", "plaza2"], tmp_path / "b")
    np.testing.assert_array_equal(est_file.poses, est_name.poses)
    assert m_file["ate_rmse"] == m_name["ate_rmse"]
    target = tmp_path / "again.json"
    argv = [
        "evaluate",
        str(tmp_path / "a" / "estimate.npz"),
        "--dataset",
        str(converted),
        "--out",
        str(target),
    ]
    assert main(argv) == 0
    assert json.loads(target.read_text())["ate_rmse"] == m_name["ate_rmse"]


def test_run_on_a_saved_log_is_the_run_on_the_simulation(saved, tmp_path):
    argv = ["--particles", "5", "--seed", "3"]
    est_file, _ = _run(["run", "fastslam1", "--dataset", str(saved), *argv], tmp_path / "a")
    est_name, _ = _run(["run", "fastslam1", "--dataset", "sim-floor", *argv], tmp_path / "b")
    np.testing.assert_array_equal(est_file.poses, est_name.poses)


def test_show_and_datasets_name_read_a_log_file(converted, tmp_path, capsys):
    png = tmp_path / "p.png"
    assert main(["show", str(converted), "--out", str(png)]) == 0
    assert "poses: 4091" in capsys.readouterr().out and png.read_bytes()[:4] == b"\x89PNG"
    assert main(["datasets", str(converted)]) == 0
    text = capsys.readouterr().out
    assert f"source: {converted}" in text and "poses                4091" in text


def test_compare_on_a_log_file_runs_deterministic_methods_once(converted, tmp_path, capsys):
    out = tmp_path / "cmp"
    argv = [
        "compare",
        "--dataset",
        str(converted),
        "--methods",
        "dead-reckoning",
        "--runs",
        "2",
        "--workers",
        "1",
        "--no-figures",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["methods"]["dead-reckoning"]["ok"] == 1  # a fixed Log: one run is all runs


def test_noise_fit_on_a_saved_log_is_the_fit_on_the_simulation(saved, tmp_path, capsys):
    fits = []
    for dataset in (str(saved), "sim-floor"):
        out = tmp_path / f"{len(fits)}.json"
        argv = [
            "noise-fit",
            "--dataset",
            dataset,
            "--seed",
            "3",
            "--max-iterations",
            "2",
            "--out",
            str(out),
        ]
        assert main(argv) == 0
        fits.append(json.loads(out.read_text()))
    assert fits[0]["control_scale"] == fits[1]["control_scale"]
    assert fits[0]["meas_scale"] == fits[1]["meas_scale"]


@pytest.mark.parametrize(
    "command", [["run", "dead-reckoning"], ["compare"], ["noise-fit"], ["show"]]
)
def test_a_missing_log_file_is_one_line_naming_it(command, tmp_path, capsys):
    missing = str(tmp_path / "nothing.npz")
    argv = [*command, missing] if command == ["show"] else [*command, "--dataset", missing]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such file or folder" in err[0] and missing in err[0]
