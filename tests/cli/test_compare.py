"""``slamkit compare`` end to end (in-process ``main(argv)``): the table, the files, the option
routing, datasets without truth, one-line user errors."""

from __future__ import annotations

import csv
import json

import pytest

from slamkit.cli import main
from slamkit.cli.arguments import parse_sets
from slamkit.errors import SlamkitError
from slamkit.experiments.compare import route_options
from slamkit.experiments.store import COLUMNS


def test_compare_prints_the_table_and_writes_the_files(tmp_path, capsys):
    out = tmp_path / "cmp"
    argv = [
        "compare",
        "--dataset",
        "sim-floor",
        "--methods",
        "dead-reckoning,sam",
        "--runs",
        "2",
        "--workers",
        "1",
        "--steps",
        "100",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    header = next(line for line in lines if line.startswith("method"))
    for key in ("ate_mean", "rel_trans_mean", "map_mean", "nees_mean", "anees", "runtime_s"):
        assert key in header
    dr = next(line for line in lines if line.startswith("dead-reckoning "))
    assert "2/2" in dr and "±" in dr
    assert "4 run(s) executed, 0 already" in text
    with (out / "results.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS
    assert [(r["method"], r["run"]) for r in rows] == [
        ("dead-reckoning", "0"),
        ("dead-reckoning", "1"),
        ("sam", "0"),
        ("sam", "1"),
    ]
    assert all(r["status"] == "ok" and r["seed"] and r["data_seed"] for r in rows)
    assert json.loads(rows[2]["config"])["landmark_init"]  # the method's configuration
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["methods"]) == {"dead-reckoning", "sam"}
    assert summary["methods"]["sam"]["metrics"]["ate_mean"]["n"] == 2
    md = (out / "summary.md").read_text().splitlines()
    table = [line for line in md if line.startswith("|")]
    assert table[0].startswith("| method | runs | ate_mean") and len(table) == 4
    assert any("inside" in line and "above" in line for line in md[4:])  # the ANEES markers
    for name in ("trajectories", "error-time", "error-cdf", "nees", "runtime", "anees"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000
    # the same command again finds everything done
    assert main(argv) == 0
    assert "0 run(s) executed, 4 already" in capsys.readouterr().out


def test_set_routes_options_to_the_methods_that_have_them():
    opts = route_options(
        parse_sets(["covariance=false", "fastslam2.resampling=multinomial"]),
        None,
        ["dead-reckoning", "sam", "fastslam2"],
    )
    assert opts == {
        "dead-reckoning": {"covariance": "false"},
        "fastslam2": {"resampling": "multinomial"},
    }
    assert route_options({}, 9, ["dead-reckoning", "fastslam1"]) == {
        "fastslam1": {"particles": "9"}
    }
    with pytest.raises(SlamkitError, match="none of the methods"):
        route_options({"bogus": "1"}, None, ["ekf"])
    with pytest.raises(SlamkitError, match="not among the methods"):
        route_options({"sam.decimation": "none"}, None, ["ekf"])


def test_dataset_without_truth_scores_runtime_only(tmp_path, capsys):
    out = tmp_path / "vp"
    argv = [
        "compare",
        "--dataset",
        "victoria-park-gtsam",
        "--methods",
        "dead-reckoning",
        "--workers",
        "1",
        "--steps",
        "200",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "has no truth: only runtimes are scored" in text
    summary = json.loads((out / "summary.json").read_text())
    m = summary["methods"]["dead-reckoning"]["metrics"]
    assert m["ate_mean"] is None and m["runtime_s"]["n"] == 1
    assert (out / "figures" / "trajectories.png").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--methods", "nope"], "unknown method 'nope'"),
        (["--methods", "ro-fastslam"], "does not apply"),  # sim-floor is bearing-range
        (["--runs", "0"], "--runs must be at least 1"),
        (["--set", "bogus=1", "--methods", "dead-reckoning"], "none of the methods"),
        (
            ["--scheduler", "tcp://127.0.0.1:1", "--methods", "dead-reckoning", "--steps", "5"],
            "cannot connect",
        ),
    ],
)
def test_user_errors_exit_2_with_one_line(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.setattr("slamkit.experiments.runner.DASK_CONNECT_TIMEOUT_S", 1.0)
    full = [
        "compare",
        "--dataset",
        "sim-floor",
        "--out",
        str(tmp_path / "x"),
        "--no-progress",
        *argv,
    ]
    if "distributed" in message or "--scheduler" in argv:
        pytest.importorskip("distributed")
    assert main(full) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_the_anees_marker_says_inside_above_or_below_its_chi2_bounds():
    """Over M runs the bounds are χ²_{Mn}(0.025)/M and χ²_{Mn}(0.975)/M; one run uses its row's."""
    from slamkit.evaluation import chi2_bounds
    from slamkit.experiments.summary import ANEES_LEGEND, anees_verdict, summary_table

    lo, hi = chi2_bounds(10, 3)
    for value, mark in ((0.5 * lo, "below"), (0.5 * (lo + hi), "inside"), (2 * hi, "above")):
        over = {"value": value, "runs": 10, "lo": lo, "hi": hi, "frac_inside": 1.0}
        verdict = anees_verdict({"anees_over_runs": over}, [])
        assert verdict is not None and verdict["mark"] == mark
    row = {"anees": "20.0", "anees_lo": "0.216", "anees_hi": "9.35"}
    assert anees_verdict({}, [row])["mark"] == "above"  # type: ignore[index]
    assert anees_verdict({}, [{"anees": ""}]) is None
    entry = {
        "ok": 1,
        "runs": 1,
        "errors": [],
        "metrics": {"anees": None},
        "anees_bounds": anees_verdict({}, [row]),
    }
    table = summary_table({"methods": {"ekf": entry}}, ("anees",))
    assert "20 ▲" in table and ANEES_LEGEND in table
