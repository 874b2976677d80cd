"""Regenerate the README's results table from ``slamkit compare`` runs (never typed by hand).

    python benchmarks/readme_results.py [--datasets plaza1 plaza2] [--runs 10] [--seed 0]
        [--calibrate-on DATASET=CALIBRATION ...] [--workers W]
        [--steps N --readme FILE --results DIR --runs-dir DIR]   (a smoke run elsewhere)

For each dataset it runs ``slamkit compare --dataset NAME --runs R --seed S`` (every method at
its defaults, as the README's main command runs them: Plaza's noise model, calibrated on the
other run, comes with the dataset) into
``runs/readme-NAME/`` (a rerun resumes: finished runs are not redone; delete the folder to
start again), writes the ``summary.md`` table with the command, the date and the code revision
to ``benchmarks/results/readme-NAME.md``, and puts the tables, with the command and the date,
between the ``<!-- results:begin -->`` and ``<!-- results:end -->`` markers of README.md: the
key columns (:data:`README_COLUMNS`) there, every column in the results file.

    python benchmarks/readme_results.py --from-results [--datasets plaza1 plaza2]

rebuilds the README's block from the results files as they stand (no run), e.g. after the
README's layout changed or a results file was regenerated elsewhere.
"""

from __future__ import annotations

import argparse
import datetime as dt
import re
import shlex
import sys
from pathlib import Path

from slamkit.experiments.benchstamp import repository_root, stamp

ROOT = repository_root()
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
#: the columns of compare's summary table the README shows (the results files keep them all)
README_COLUMNS = ("method", "runs", "ate_mean", "ate_rmse", "map_mean", "anees", "runtime_s")
NOTE = (
    "every method at its defaults (Plaza's noise model, calibrated on the other run, comes with "
    "the dataset); alignment se2; metres and radians; mean ± std over runs where a method is "
    "stochastic; every column in "
)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", nargs="+", default=["plaza1", "plaza2"])
    p.add_argument("--runs", type=int, default=10, help="Monte Carlo runs of stochastic methods")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--steps", type=int, default=None, help="only the first N steps (a smoke run)")
    p.add_argument(
        "--runs-dir", type=Path, default=ROOT / "runs", help="where compare's folders go"
    )
    p.add_argument("--results", type=Path, default=ROOT / "benchmarks" / "results")
    p.add_argument("--readme", type=Path, default=ROOT / "README.md")
    p.add_argument(
        "--from-results",
        action="store_true",
        help="rebuild the README's block from the results files as they stand (no run)",
    )
    p.add_argument(
        "--calibrate-on",
        nargs="*",
        default=[],
        metavar="DATASET=CALIBRATION",
        help="calibrate DATASET's range model on CALIBRATION (default: none, the dataset's own)",
    )
    args = p.parse_args(argv)
    calibrate = dict(pair.split("=", 1) for pair in args.calibrate_on)

    if args.from_results:
        return write_readme(args.readme, args.results, args.datasets)

    from slamkit.cli import main as slamkit

    shown_self = (
        f"python benchmarks/readme_results.py --datasets {' '.join(args.datasets)} "
        f"--runs {args.runs} --seed {args.seed}"
        + (f" --calibrate-on {' '.join(args.calibrate_on)}" if args.calibrate_on else "")
        + (f" --steps {args.steps}" if args.steps else "")
    )
    for name in args.datasets:
        options = ["--runs", str(args.runs), "--seed", str(args.seed)]
        tail = ["--no-progress"]
        if args.workers:
            tail += ["--workers", str(args.workers)]
        if args.steps:
            tail += ["--steps", str(args.steps)]
        if name in calibrate:
            tail += ["--calibrate-on", calibrate[name]]
        out = args.runs_dir / f"readme-{name}"
        shown_out = out.relative_to(ROOT) if out.is_relative_to(ROOT) else out
        cmd = ["compare", "--dataset", name, *options, "--out", str(shown_out), *tail]
        run = stamp(["slamkit", *cmd], ROOT)
        status = slamkit(["compare", "--dataset", name, *options, "--out", str(out), *tail])
        if status != 0:
            print(f"readme_results: slamkit {shlex.join(cmd)} failed ({status})", file=sys.stderr)
            return status
        table = (out / "summary.md").read_text().strip()
        section = f"**{name}** — `slamkit {shlex.join(cmd)}`\n\n{table}"
        record = args.results / f"readme-{name}.md"
        record.write_text(
            f"{run.header()}\n\nMade for the README by `{shown_self}`.\n\n{section}\n"
        )
    return write_readme(args.readme, args.results, args.datasets)


def key_columns(table: str, columns: tuple[str, ...] = README_COLUMNS) -> str:
    """The markdown ``table`` with only ``columns`` (those it has), in their order."""
    rows = [line for line in table.strip().splitlines() if line.startswith("|")]
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in rows]
    keep = [cells[0].index(c) for c in columns if c in cells[0]]
    return "\n".join("| " + " | ".join(row[i] for i in keep) + " |" for row in cells)


def read_record(path: Path, name: str) -> tuple[str, str, str, str]:
    """From a results file this script wrote: the section's heading line, its table, the date of
    the run and the command that made it."""
    text = path.read_text()
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith(f"**{name}** —")), None)
    if start is None:
        raise ValueError(f"{path}: no section for {name}")
    table = []
    for line in lines[start + 1 :]:
        if line.startswith("|"):
            table.append(line)
        elif table:
            break
    date = re.search(r"date: ([0-9][0-9T:\-]*)", text)
    made = re.search(r"Made for the README by `([^`]+)`", text)
    return (
        lines[start],
        "\n".join(table),
        date.group(1) if date else "",
        made.group(1) if made else "python benchmarks/readme_results.py",
    )


def _shown(path: Path) -> Path:
    """``path`` relative to the repository where it is inside it."""
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def write_readme(readme: Path, results: Path, datasets: list[str]) -> int:
    """Put the key columns of each dataset's results file between the README's markers."""
    sections, dates, made = [], [], []
    for name in datasets:
        record = results / f"readme-{name}.md"
        if not record.is_file():
            print(
                f"readme_results: {record} is missing; run without --from-results first",
                file=sys.stderr,
            )
            return 1
        heading, table, date, command = read_record(record, name)
        sections.append(f"{heading}\n\n{key_columns(table)}")
        dates.append(date)
        made.append(command)
    when = (max(dates) or dt.datetime.now().isoformat()).replace("T", " ")[:16]
    files = ", ".join(f"`{_shown(results / f'readme-{n}.md')}`" for n in datasets)
    block = "\n\n".join([f"Generated {when} by `{made[0]}` ({NOTE}{files}).", *sections])
    if not replace_block(readme, BEGIN, END, block, "readme_results"):
        return 1
    print(f"wrote the results of {', '.join(datasets)} into {readme}")
    return 0


def replace_block(path: Path, begin: str, end: str, block: str, who: str) -> bool:
    """Put ``block`` between the ``begin`` and ``end`` markers of ``path`` (what was there is
    replaced, the rest kept); False, with a message, when the file lacks the markers."""
    text = path.read_text()
    if begin not in text or end not in text:
        print(f"{who}: {path} has no {begin} ... {end} markers", file=sys.stderr)
        return False
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{block}\n{end}{tail}")
    return True


if __name__ == "__main__":
    sys.exit(main())
