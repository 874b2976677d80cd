"""Accuracy: the ``slamkit compare`` runs behind the docs' tables, and statistics over their runs.

    python benchmarks/accuracy.py list
    python benchmarks/accuracy.py run RECIPE [--runs M] [--steps N] [--workers W] [--only NAME]...
    python benchmarks/accuracy.py stats RECIPE [--out FILE] [--readme README.md [--marker NAME]]
    python benchmarks/accuracy.py stats RECIPE --rows FILE.json...

A recipe is a dataset (with its dataset options) and a list of named settings, each one method
with its ``--set`` options; ``run`` makes one ``slamkit compare`` folder per setting under
``runs/accuracy/RECIPE/NAME`` (resumable: a rerun skips the finished runs) and ``--print``
shows the commands without running them. ``stats`` reads those folders' ``results.csv`` and
writes, per setting, the mean of the score over the runs ± its standard error, the 95 %
Student-t interval, median, range and the runs at or below the paper's figure where there is
one, and the recipe's comparisons (two-sided rank tests, :mod:`slamkit.evaluation.seeds`) to
``benchmarks/results/RECIPE.md`` (with the command, date and revision as its first line);
``--readme FILE`` also writes the table between the file's ``<!-- RECIPE:begin -->`` and
``<!-- RECIPE:end -->`` markers (``--marker NAME``: other markers). ``--rows`` reads a saved table's runs (a JSON file of result
rows, ``{"rows": [{"dataset", "method", "run", COLUMN, "failure"}...]}``) instead.

The Plaza table of the README is ``benchmarks/readme_results.py``'s. Recipes:

- ``victoria-filters``: the Victoria Park table of ``docs/findings.md``. The Hf SLAM paper's Table 3 filters
  (FastSLAM 2.0, UFastSLAM, Hf SLAM; 30 particles, per-particle maximum-likelihood
  association), FastSLAM 2.0 also with its motion noise drawn in the pose and Hf SLAM also
  without its noise adaptation, each with and without the trunk diameter as an association cue
  (σ 0.1215 m, the pooled within-landmark SD on a reference iSAM2's ids, no GPS); on the Log
  with the laser calibration taken from its own detections; 20 runs each.
- ``victoria-raw-log``: the three Table 3 filters on the Log as distributed (no calibration).
- ``victoria-hfslam-calibration``: Hf SLAM with and without its noise adaptation on the raw
  Log, with the steering offset alone, the laser yaw alone and both (the joint laser fit's
  values, +3.5 mrad and −20 mrad, given as numbers).
- ``carpark``: every method on the Sydney Car Park at the command line's defaults, 10 runs.
- ``sim-floor-unscented``: FastSLAM 2.0 and the unscented filters on the simulated floor of the
  Hf SLAM paper's Table 2, at 10, 30 and 50 particles, 50 runs; the runs of one index share
  their simulated data, so these comparisons are paired.

Settings the recipes leave to the dataset (``slamkit compare`` gives them to every method that
has the option): on Victoria Park a 30 m association range, the laser's half plane and no
pruning counter; on the Car Park no pruning counter and the smoothers' graph.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import shlex
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slamkit.evaluation.seeds import collect_runs, compare_runs, summarise_runs
from slamkit.experiments.benchstamp import repository_root, stamp

ROOT = repository_root()
RESULTS = ROOT / "benchmarks" / "results"
RUNS = ROOT / "runs" / "accuracy"

#: The Hf SLAM paper's Table 3 (Victoria Park, RMSE against the GPS, 30 particles) [m]
TABLE3 = {"fastslam2": 6.523, "ufastslam": 4.418, "hfslam": 2.712}
#: The Hf SLAM paper's Table 2 (its simulated floor, RMSE, 30 particles) [m]
TABLE2 = {"fastslam2": 0.735, "ufastslam": 0.519, "hfslam": 0.198}
#: The joint laser fit's values on Victoria Park (steering [rad], laser yaw [rad])
JOINT_LASER = {"steering_offset": "0.0035", "laser_yaw": "-0.0200"}
#: the calibration comparisons: each half against the raw Log and the other, both against each
CALIBRATION_PAIRS = (
    ("yaw", "raw"),
    ("steer", "raw"),
    ("steer", "yaw"),
    ("both", "yaw"),
    ("both", "steer"),
    ("both", "raw"),
)
#: σ of one measured trunk diameter [m], by the rule fixed before any run with the cue
DIAMETER = {"assoc_descriptor_sigma": "0.1215"}


@dataclass(frozen=True)
class Setting:
    """One row of a table: ``method`` with ``sets`` (``--set KEY=VALUE``) and, beyond the
    recipe's, ``dataset_options``; ``reference`` is the paper's figure for it, if any."""

    name: str
    method: str
    sets: Mapping[str, str] = field(default_factory=dict)
    dataset_options: Mapping[str, str] = field(default_factory=dict)
    reference: float | None = None


@dataclass(frozen=True)
class Recipe:
    """A table's runs: ``settings`` on ``dataset`` (with ``dataset_options``), ``runs`` each,
    ``particles`` for every particle filter; ``comparisons`` are (A, B) pairs of setting names
    and ``column`` the score summarised."""

    name: str
    dataset: str
    settings: tuple[Setting, ...]
    runs: int
    dataset_options: Mapping[str, str] = field(default_factory=dict)
    particles: int | None = None
    comparisons: tuple[tuple[str, str], ...] = ()
    #: the runs of one index share their data (a simulated dataset): compare them paired
    paired: bool = False
    column: str = "ate_rmse"

    def compare_argv(
        self, s: Setting, out: Path, runs: int, steps: int | None, workers: int | None
    ) -> list[str]:
        """The ``slamkit compare`` arguments of setting ``s``."""
        argv = ["compare", "--dataset", self.dataset, "--methods", s.method]
        argv += ["--runs", str(runs), "--out", str(out)]
        argv += ["--no-progress", "--no-figures", "--keep-estimates", "none"]
        for key, value in {**self.dataset_options, **s.dataset_options}.items():
            argv += ["--dataset-option", f"{key}={value}"]
        if self.particles is not None:
            argv += ["--particles", str(self.particles)]
        for key, value in s.sets.items():
            argv += ["--set", f"{key}={value}"]
        if steps is not None:
            argv += ["--steps", str(steps)]
        if workers is not None:
            argv += ["--workers", str(workers)]
        return argv


def _victoria_filters() -> tuple[Setting, ...]:
    base = [
        Setting("fastslam2-ml", "fastslam2", reference=TABLE3["fastslam2"]),
        Setting(
            "fastslam2-ml-pose",
            "fastslam2",
            {"motion_noise": "pose"},
            reference=TABLE3["fastslam2"],
        ),
        Setting("ufastslam", "ufastslam", reference=TABLE3["ufastslam"]),
        Setting("hfslam", "hfslam", reference=TABLE3["hfslam"]),
        Setting("hfslam-noifls", "hfslam", {"ifls": "false"}, reference=TABLE3["hfslam"]),
    ]
    cued = [
        Setting(f"{s.name}+diameter", s.method, {**s.sets, **DIAMETER}, reference=s.reference)
        for s in base
    ]
    return (*base, *cued)


def _hfslam_calibration() -> tuple[Setting, ...]:
    logs = {
        "raw": {},
        "steer": {"steering_offset": JOINT_LASER["steering_offset"]},
        "yaw": {"laser_yaw": JOINT_LASER["laser_yaw"]},
        "both": JOINT_LASER,
    }
    out = []
    for label, options in logs.items():
        out.append(Setting(f"hfslam+{label}", "hfslam", {}, options, TABLE3["hfslam"]))
        out.append(
            Setting(
                f"hfslam-noifls+{label}", "hfslam", {"ifls": "false"}, options, TABLE3["hfslam"]
            )
        )
    return tuple(out)


RECIPES: dict[str, Recipe] = {
    r.name: r
    for r in [
        Recipe(
            "victoria-filters",
            "victoria-park",
            _victoria_filters(),
            runs=20,
            dataset_options={"steering_offset": "laser", "laser_yaw": "laser"},
            particles=30,
            comparisons=(
                ("fastslam2-ml+diameter", "fastslam2-ml"),
                ("fastslam2-ml-pose+diameter", "fastslam2-ml-pose"),
                ("fastslam2-ml-pose+diameter", "fastslam2-ml+diameter"),
                ("ufastslam+diameter", "ufastslam"),
                ("hfslam+diameter", "hfslam"),
                ("hfslam-noifls+diameter", "hfslam-noifls"),
            ),
        ),
        Recipe(
            "victoria-raw-log",
            "victoria-park",
            tuple(
                s for s in _victoria_filters() if s.name in ("fastslam2-ml", "ufastslam", "hfslam")
            ),
            runs=6,
            particles=30,
        ),
        Recipe(
            "victoria-hfslam-calibration",
            "victoria-park",
            _hfslam_calibration(),
            runs=6,
            particles=30,
            comparisons=tuple(
                (f"{v}+{a}", f"{v}+{b}")
                for v in ("hfslam", "hfslam-noifls")
                for a, b in CALIBRATION_PAIRS
            ),
        ),
        Recipe(
            "carpark",
            "carpark",
            tuple(
                Setting(m, m)
                for m in (
                    "dead-reckoning",
                    "ekf",
                    "fastslam1",
                    "fastslam2",
                    "ufastslam",
                    "iufastslam",
                    "hfslam",
                    "isam2",
                    "sam",
                )
            ),
            runs=10,
        ),
        Recipe(
            "sim-floor-unscented",
            "sim-floor",
            tuple(
                Setting(
                    f"{m}-{n}p",
                    m,
                    {"particles": str(n)},
                    reference=TABLE2.get(m) if n == 30 else None,
                )
                for n in (10, 30, 50)
                for m in ("fastslam2", "ufastslam", "iufastslam", "hfslam")
            ),
            runs=50,
            paired=True,
            comparisons=tuple(
                (f"{m}-{n}p", f"fastslam2-{n}p")
                for n in (10, 30, 50)
                for m in ("ufastslam", "iufastslam", "hfslam")
            ),
        ),
    ]
}


# ------------------------------------------------------------------------------------------
# reading runs


def _cell(value: str) -> Any:
    return None if value == "" else value


def folder_rows(recipe: Recipe, root: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The result rows of every setting's ``slamkit compare`` folder, named by the setting, and
    the folders read; a setting not run yet is left out."""
    rows, read = [], []
    for s in recipe.settings:
        path = root / recipe.name / s.name / "results.csv"
        if not path.exists():
            continue
        read.append(f"`{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}`")
        with path.open(newline="") as f:
            for row in csv.DictReader(f):
                if row["method"] == s.method:
                    rows.append({k: _cell(v) for k, v in row.items()} | {"method": s.name})
    return rows, read


def saved_rows(paths: Sequence[Path]) -> tuple[list[dict[str, Any]], list[str]]:
    """The rows of saved run files (``{"rows": [...], "sources": [...]}``) and what they were
    read from: each file, and the sources it names."""
    rows: list[dict[str, Any]] = []
    read: list[str] = []
    for p in paths:
        data = json.loads(p.read_text())
        rows += data["rows"]
        read.append(f"`{p}`, whose runs were made by:")
        read += [f"  - {src}" for src in data.get("sources", [])]
    return rows, read


# ------------------------------------------------------------------------------------------
# statistics and their tables


def run_ranges(runs: Sequence[int]) -> str:
    """``[0, 1, 2, 5]`` → ``0-2, 5``."""
    parts: list[str] = []
    start: int | None = None
    for i, r in enumerate(runs):
        start = r if start is None else start
        if i + 1 == len(runs) or runs[i + 1] != r + 1:
            parts.append(f"{start}" if start == r else f"{start}-{r}")
            start = None
    return ", ".join(parts)


def analyse(recipe: Recipe, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per setting the :class:`~slamkit.evaluation.seeds.RunSummary` of the recipe's column,
    and its comparisons on every dataset where both settings have runs."""
    runs = collect_runs(rows, recipe.column)
    summaries = []
    for (dataset, name), by_run in sorted(runs.items()):
        ok = [v for _, v in sorted(by_run.items()) if v is not None]
        known = {s.name: s for s in recipe.settings}
        reference = known[name].reference if name in known and recipe.column == "ate_rmse" else None
        row: dict[str, Any] = {
            "dataset": dataset,
            "method": name,
            "runs": sorted(by_run),
            "failed": sorted(r for r, v in by_run.items() if v is None),
        }
        if ok:
            row |= summarise_runs(ok, reference).as_dict()
        summaries.append(row)
    comparisons = []
    for a, b in recipe.comparisons:
        for dataset in sorted({d for d, m in runs if m == a} & {d for d, m in runs if m == b}):
            c = compare_runs(runs[(dataset, a)], runs[(dataset, b)], paired=recipe.paired)
            comparisons.append(
                {
                    "dataset": dataset,
                    "a": a,
                    "b": b,
                    "n_a": c.n_a,
                    "n_b": c.n_b,
                    "mean_diff": c.mean_diff,
                    "p": c.p_value,
                    "test": c.test,
                }
            )
    return {"summaries": summaries, "comparisons": comparisons}


def summary_table(result: dict[str, Any]) -> list[str]:
    """The per-setting table's lines (``seeds``: the run numbers)."""
    lines = [
        "| dataset | method | seeds | n | mean ± SE | 95 % interval | median | min-max | paper "
        "| at or below | failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in result["summaries"]:
        if "n" not in s:
            lines.append(
                f"| {s['dataset']} | {s['method']} | {run_ranges(s['runs'])} | 0 | – "
                f"| – | – | – | – | – | {run_ranges(s['failed'])} |"
            )
            continue
        paper = "–" if s["reference"] is None else f"{s['reference']:.3f}"
        below = "–" if s["reference"] is None else f"{s['at_or_below']}/{s['n']}"
        if s["n"] > 1:
            spread = f"{s['mean']:.3f} ± {s['se']:.3f}"
            interval = f"{s['ci_low']:.3f} to {s['ci_high']:.3f}"
        else:
            spread, interval = f"{s['mean']:.3f}", "–"
        lines.append(
            f"| {s['dataset']} | {s['method']} | {run_ranges(s['runs'])} | {s['n']} "
            f"| {spread} | {interval} | {s['median']:.3f} | {s['min']:.3f}-{s['max']:.3f} "
            f"| {paper} | {below} | {run_ranges(s['failed']) or '–'} |"
        )
    return lines


def markdown(recipe: Recipe, result: dict[str, Any], header: str, sources: list[str]) -> str:
    lines = [
        header,
        "",
        f"# {recipe.name}: {recipe.column} over runs",
        "",
        "Mean ± standard error, the 95 % Student-t interval of the mean, and the runs at or "
        "below the paper's figure; failed runs are listed and left out. Method: "
        "`benchmarks/accuracy.py`'s docstring.",
        "",
        "Runs read:",
        "",
        *(s if s.startswith("  - ") else f"- {s}" for s in sources),
        "",
        *summary_table(result),
    ]
    if result["comparisons"]:
        test = (
            "Wilcoxon signed-rank, paired by run"
            if recipe.paired
            else "Mann-Whitney U, independent runs"
        )
        lines += [
            "",
            f"{test}, two-sided:",
            "",
            "| dataset | A | B | n A / n B | mean A − mean B | p |",
            "|---|---|---|---|---|---|",
        ]
        for c in result["comparisons"]:
            lines.append(
                f"| {c['dataset']} | {c['a']} | {c['b']} | {c['n_a']} / {c['n_b']} "
                f"| {c['mean_diff']:+.3f} | {c['p']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def replace_block(path: Path, name: str, block: str) -> bool:
    """Put ``block`` between ``<!-- name:begin -->`` and ``<!-- name:end -->`` in ``path`` (the
    rest kept); False, with a message, when the file lacks the markers."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    text = path.read_text()
    if begin not in text or end not in text:
        print(f"accuracy: {path} has no {begin} ... {end} markers", file=sys.stderr)
        return False
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{block}\n{end}{tail}")
    return True


# ------------------------------------------------------------------------------------------
# the command


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="the recipes and their commands")
    r = sub.add_parser("run", help="run a recipe's slamkit compare sweeps")
    s = sub.add_parser("stats", help="statistics over a recipe's runs")
    for q in (r, s):
        q.add_argument("recipe", choices=sorted(RECIPES))
        q.add_argument("--root", type=Path, default=RUNS, help="folder of the compare runs")
    r.add_argument("--runs", type=int, default=None, help="runs per setting (default the recipe's)")
    r.add_argument("--steps", type=int, default=None, help="only the first N steps (a smoke run)")
    r.add_argument("--workers", type=int, default=None)
    r.add_argument("--only", action="append", default=None, metavar="NAME", help="these settings")
    r.add_argument("--print", action="store_true", help="print the commands, run nothing")
    s.add_argument("--rows", type=Path, nargs="+", default=None, help="saved run files instead")
    s.add_argument("--column", default=None, help="the score (default the recipe's, ate_rmse)")
    s.add_argument("--out", type=Path, default=None, help="default benchmarks/results/RECIPE.md")
    s.add_argument("--readme", type=Path, default=None, help="also write the table into this file")
    s.add_argument("--marker", default=None, help="the file's markers (default: the recipe's name)")
    args = p.parse_args(argv)

    if args.command == "list":
        for recipe in RECIPES.values():
            print(
                f"{recipe.name}: {recipe.dataset}, {len(recipe.settings)} settings, {recipe.runs} runs"
            )
            for st in recipe.settings:
                out = (RUNS / recipe.name / st.name).relative_to(ROOT)
                print(
                    "  slamkit " + shlex.join(recipe.compare_argv(st, out, recipe.runs, None, None))
                )
        return 0

    recipe = RECIPES[args.recipe]
    if args.command == "run":
        from slamkit.cli import main as slamkit

        for st in recipe.settings:
            if args.only and st.name not in args.only:
                continue
            cmd = recipe.compare_argv(
                st,
                args.root / recipe.name / st.name,
                args.runs or recipe.runs,
                args.steps,
                args.workers,
            )
            print("slamkit " + shlex.join(cmd), flush=True)
            if not args.print and (status := slamkit(cmd)) != 0:
                print(f"accuracy: {st.name} failed ({status})", file=sys.stderr)
                return status
        return 0

    rows, sources = saved_rows(args.rows) if args.rows else folder_rows(recipe, args.root)
    if not rows:
        print(
            f"accuracy: no runs of {recipe.name} under {args.root}; run it first", file=sys.stderr
        )
        return 1
    if args.column is not None:
        recipe = dataclasses.replace(recipe, column=args.column)
    result = analyse(recipe, rows)
    shown = stamp(["python", "benchmarks/accuracy.py", *argv])
    out = args.out or RESULTS / f"{recipe.name}.md"
    text = markdown(recipe, result, shown.header(), sources)
    out.write_text(text)
    print(text)
    if args.readme is not None:
        block = "\n".join(
            [
                f"Generated {shown.date[:10]} by `{shown.command}` (the runs and "
                f"their revisions: `{out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}`).",
                "",
                *summary_table(result),
            ]
        )
        if not replace_block(args.readme, args.marker or recipe.name, block):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
