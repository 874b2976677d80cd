"""``benchmarks/seed_stats.py``: the statistics over seeds that the notes quote."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scipy import stats


@pytest.fixture
def seed_stats(bench_module: Callable[[str], ModuleType]) -> ModuleType:
    return bench_module("seed_stats")


def test_paper_figure_by_method_family(seed_stats: ModuleType) -> None:
    """A configuration's name maps to its family's Table 3 figure; a method the paper lacks
    (and a name that only shares a prefix) to None."""
    assert seed_stats.paper_figure("fastslam2-ml-pose") == 6.523
    assert seed_stats.paper_figure("ufastslam") == 4.418
    assert seed_stats.paper_figure("hfslam-noifls") == 2.712
    assert seed_stats.paper_figure("ekf-nn") is None
    assert seed_stats.paper_figure("hfslamx") is None


def test_summary_closed_form(seed_stats: ModuleType) -> None:
    """On 1, 2, 3, 4: mean 2.5, SE √(5/3)/2, the t interval with 3 degrees of freedom, and two
    runs at or below 2.5."""
    s = seed_stats.summarise(np.array([4.0, 1.0, 3.0, 2.0]), 2.5)
    se = math.sqrt(5 / 3) / 2
    assert s["mean"] == pytest.approx(2.5)
    assert s["se"] == pytest.approx(se)
    assert s["ci_high"] - s["mean"] == pytest.approx(3.182446 * se, rel=1e-6)
    assert (s["median"], s["min"], s["max"], s["at_or_below_paper"]) == (2.5, 1.0, 4.0, 2)


def test_interval_covers_the_mean_at_its_level(seed_stats: ModuleType) -> None:
    """Seeded Monte Carlo: over 400 samples of ten normal draws, the 95 % interval covers the
    true mean in 0.95 of them, within the binomial's 99.9 % range."""
    rng = np.random.default_rng(11)
    covered = 0
    for _ in range(400):
        s = seed_stats.summarise(rng.normal(3.0, 2.0, size=10), None)
        covered += s["ci_low"] <= 3.0 <= s["ci_high"]
    lo, hi = stats.binom.ppf([0.0005, 0.9995], 400, 0.95)
    assert lo <= covered <= hi


def files(*rows: list[dict]) -> list[dict]:
    return [{"revision": "abc1234", "rows": r} for r in rows]


def test_collect_counts_a_reproduced_seed_once_and_refuses_a_conflict(
    seed_stats: ModuleType,
) -> None:
    a = [{"method": "ufastslam", "seed": 0, "ate_rmse": 3.0, "failure": None},
         {"dataset": "victoria-park", "method": "dead-reckoning", "seed": "", "ate_rmse": 49.0}]  # fmt: skip
    b = [{"method": "ufastslam", "seed": 0, "ate_rmse": 3.0, "failure": None},
         {"method": "ufastslam", "seed": 1, "ate_rmse": 9.0, "failure": "diverged"}]  # fmt: skip
    runs = seed_stats.collect(files(a, b), "ate_rmse")
    assert runs == {("victoria-park", "ufastslam"): {0: 3.0, 1: None}}
    b[0]["ate_rmse"] = 3.5
    with pytest.raises(ValueError, match="seed 0"):
        seed_stats.collect(files(a, b), "ate_rmse")


def test_analysis_leaves_failed_runs_out_and_compares_on_shared_datasets(
    seed_stats: ModuleType, tmp_path: Path
) -> None:
    rows = [{"dataset": "victoria-park", "method": m, "seed": s, "ate_rmse": v, "failure": f}
            for m, s, v, f in [("fastslam2-ml", 0, 7.0, None), ("fastslam2-ml", 1, 9.0, None),
                               ("fastslam2-ml", 2, 99.0, "lost"), ("fastslam2-ml-pose", 0, 5.0, None),
                               ("fastslam2-ml-pose", 1, 6.0, None)]]  # fmt: skip
    paths = [tmp_path / "r.json"]
    paths[0].write_text(json.dumps({"revision": "abc1234", "rows": rows}))
    md = seed_stats.main([str(paths[0]), "--compare", "fastslam2-ml-pose", "fastslam2-ml",
                          "--tag", "t", "--out", str(tmp_path)])  # fmt: skip
    out = json.loads(md.with_suffix(".json").read_text())
    base = next(s for s in out["summaries"] if s["method"] == "fastslam2-ml")
    assert (base["n"], base["mean"], base["failed"], base["at_or_below_paper"]) == (2, 8.0, [2], 0)
    (c,) = out["comparisons"]
    assert c["mean_diff"] == pytest.approx(-2.5)
    assert 0 < c["p_mann_whitney"] <= 1
    assert "| 2 |" in md.read_text() and "abc1234" in md.read_text()
    with pytest.raises(ValueError, match="no dataset"):
        seed_stats.analyse(seed_stats.collect(files(rows), "ate_rmse"), [("fastslam2-ml", "ekf")])


def test_seed_ranges(seed_stats: ModuleType) -> None:
    assert seed_stats.seed_ranges([0, 1, 2, 5, 7, 8]) == "0-2, 5, 7-8"
    assert seed_stats.seed_ranges([]) == ""


def test_a_label_keeps_a_configurations_runs_apart(seed_stats: ModuleType) -> None:
    """The same method and seed from two configurations: refused as a conflict, counted apart
    with a label; the label does not change the paper's figure."""
    a = [{"method": "fastslam2-ml", "seed": 0, "ate_rmse": 7.0}]
    b = [{"method": "fastslam2-ml", "seed": 0, "ate_rmse": 5.0}]
    with pytest.raises(ValueError):
        seed_stats.collect(files(a, b), "ate_rmse")
    runs = seed_stats.collect(files(a, b), "ate_rmse", ["", "walk"])
    assert set(runs) == {("victoria-park", "fastslam2-ml"), ("victoria-park", "fastslam2-ml+walk")}
    assert seed_stats.paper_figure("fastslam2-ml+walk") == 6.523
    assert seed_stats.paper_figure("hfslam+walk") == 2.712


def test_calibration_runs_meet_the_raw_logs_labelled_runs(seed_stats: ModuleType) -> None:
    """A calibration row is its run's method labelled with its calibration: the raw-Log run of
    another bench, labelled ``raw``, must reproduce it on the shared seed."""
    raw = [
        {"method": "hfslam", "seed": 0, "ate_rmse": 5.4},
        {"method": "hfslam", "seed": 2, "ate_rmse": 7.8},
    ]
    cal = [{"calibration": "raw", "run": "hfslam/sim-floor", "seed": 0, "ate_rmse": 5.4},
           {"calibration": "yaw", "run": "hfslam/no-ifls", "seed": 0, "ate_rmse": 3.0}]  # fmt: skip
    runs = seed_stats.collect(files(raw, cal), "ate_rmse", ["raw", ""])
    assert runs == {("victoria-park", "hfslam+raw"): {0: 5.4, 2: 7.8},
                    ("victoria-park", "hfslam-noifls+yaw"): {0: 3.0}}  # fmt: skip
    cal[0]["ate_rmse"] = 5.5
    with pytest.raises(ValueError, match="seed 0"):
        seed_stats.collect(files(raw, cal), "ate_rmse", ["raw", ""])


def test_readme_block_is_replaced_between_its_markers_and_the_rest_kept(
    seed_stats: ModuleType, tmp_path: Path
) -> None:
    """``--readme`` writes the summary table between the victoria markers, twice over the same
    place; a file without the markers stops the script and is left as it was."""
    rows = [{"dataset": "victoria-park", "method": "ufastslam", "seed": s, "ate_rmse": v}
            for s, v in [(0, 3.0), (1, 5.0)]]  # fmt: skip
    res = tmp_path / "r.json"
    res.write_text(json.dumps({"revision": "abc1234", "rows": rows}))
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- victoria:begin -->\nold\n<!-- victoria:end -->\noutro\n")
    for _ in range(2):
        seed_stats.main([str(res), "--out", str(tmp_path), "--readme", str(readme)])
    text = readme.read_text()
    assert text.startswith("intro\n<!-- victoria:begin -->\nGenerated ")
    assert text.endswith("<!-- victoria:end -->\noutro\n") and "old" not in text
    assert text.count("| victoria-park | ufastslam | 0-1 | 2 | 4.000 ± 1.000 |") == 1
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    with pytest.raises(SystemExit):
        seed_stats.main([str(res), "--out", str(tmp_path), "--readme", str(bare)])
    assert bare.read_text() == "no markers\n"


def test_a_column_that_is_not_an_rmse_gets_no_paper_figure(seed_stats: ModuleType) -> None:
    """Table 3's figures are RMSEs: a landmark count is not compared with them."""
    rows = [{"method": "hfslam", "seed": 0, "ate_rmse": 2.0, "landmarks": 1000}]
    by = {c: seed_stats.analyse(seed_stats.collect(files(rows), c), [], c in seed_stats.PAPER_COLUMNS)
          for c in ("ate_rmse", "landmarks")}  # fmt: skip
    assert by["ate_rmse"]["summaries"][0]["paper"] == 2.712
    assert by["landmarks"]["summaries"][0]["paper"] is None
    assert by["landmarks"]["summaries"][0]["at_or_below_paper"] is None
