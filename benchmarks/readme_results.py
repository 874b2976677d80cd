"""Regenerate the README's results table from `slamkit compare` runs (never typed by hand).

    python benchmarks/readme_results.py [--datasets plaza1 plaza2] [--runs 3] [--seed 0]
        [--calibrate-on plaza1=plaza2 plaza2=plaza1]

For each dataset it runs ``slamkit compare --dataset NAME --calibrate-on OTHER --runs R --seed S``
(the range model fitted on the *other* Plaza run, as the README's main command does) into
``benchmarks/results/readme-NAME/`` (a rerun resumes: finished runs are not redone; delete the
folder to start again), then writes the ``summary.md`` tables, with the command and the date,
between the ``<!-- results:begin -->`` and ``<!-- results:end -->`` markers of README.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", nargs="+", default=["plaza1", "plaza2"])
    p.add_argument("--runs", type=int, default=3, help="Monte Carlo runs of stochastic methods")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--calibrate-on", nargs="*", default=["plaza1=plaza2", "plaza2=plaza1"],
                   metavar="DATASET=CALIBRATION",
                   help="calibrate DATASET's range model on CALIBRATION (none: defaults)")  # fmt: skip
    args = p.parse_args(argv)
    calibrate = dict(pair.split("=", 1) for pair in args.calibrate_on)

    from slamkit.cli import main as slamkit

    sections = []
    for name in args.datasets:
        out = ROOT / "benchmarks" / "results" / f"readme-{name}"
        cmd = ["compare", "--dataset", name, "--runs", str(args.runs), "--seed", str(args.seed),
               "--out", str(out), "--no-progress"]  # fmt: skip
        if args.workers:
            cmd += ["--workers", str(args.workers)]
        if name in calibrate:
            cmd += ["--calibrate-on", calibrate[name]]
        status = slamkit(cmd)
        if status != 0:
            print(f"readme_results: slamkit {' '.join(cmd)} failed ({status})", file=sys.stderr)
            return status
        table = (out / "summary.md").read_text().strip()
        shown = " ".join(c if c != str(out) else f"benchmarks/results/readme-{name}" for c in cmd)
        sections.append(f"**{name}** — `slamkit {shown}`\n\n{table}")

    stamp = dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    block = "\n\n".join(
        [f"Generated {stamp} by `python benchmarks/readme_results.py "
         f"--datasets {' '.join(args.datasets)} --runs {args.runs} --seed {args.seed} "
         f"--calibrate-on {' '.join(args.calibrate_on)}` (default configuration of every method "
         "except the range model, fitted on the other run's truth for the methods with a "
         "range_scale option; alignment se2; metres and radians; mean ± std over runs where a "
         "method is stochastic).", *sections]
    )  # fmt: skip
    readme = ROOT / "README.md"
    if not replace_block(readme, BEGIN, END, block, "readme_results"):
        return 1
    print(f"wrote the results of {', '.join(args.datasets)} into {readme}")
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
