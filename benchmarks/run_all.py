"""Run the benchmarks and print one table of their speed figures, with ratios.

Run: ``/work/venv/bin/python benchmarks/run_all.py [--quick] [--only NAME ...]``.

Parts:

- every ``benchmarks/bench_*.py`` (owned by the other issues) is run as its own process with the
  arguments in :data:`ARGS` (``--quick`` picks the short ones); the speed figures are read from the
  JSON files it writes under ``benchmarks/results/`` (every number whose key names a time or a
  ratio), and a ratio to the fastest time of the same benchmark and case is added;
- ``compare`` (issue 8): the Monte Carlo runner itself — a sweep of three methods × RUNS runs on
  ``sim-floor`` with a local pool of 2 workers and with a Dask ``LocalCluster`` on 127.0.0.1
  (identical rows checked), the same sweep killed halfway (SIGKILL to its process group) and
  resumed, an injected failing method recorded while the rest complete, and
  ``slamkit compare --dataset plaza1`` with the default methods. Writes
  ``benchmarks/results/compare-<date>.md`` and ``.json``.

The table goes to stdout and to ``benchmarks/results/compare-all-<date>.md`` with the command and
date.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as dt
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PY = sys.executable

#: Arguments of each benchmark script: (quick, full).
ARGS: dict[str, tuple[list[str], list[str]]] = {
    "bench_filters.py": (
        ["--seeds", "1", "--cal-seeds", "1", "--datasets", "plaza2", "--tag", "quick"],
        [],
    ),
    "bench_smoothing.py": (["--quick"], []),
    "bench_unscented.py": (["--part", "floor", "--runs", "2"], ["--part", "floor"]),
    "bench_association.py": (["--quick"], []),
    "bench_topological.py": (["--runs", "10"], []),
}

_SPEED_WORDS = ("second", "_s", "time", "_ms", "ratio", "speedup", "wall")


# --------------------------------------------------------------------------------------------
# an injected failure for the compare demonstration (importable by the workers: --import run_all)


@dataclasses.dataclass(frozen=True)
class _FlakyConfig:
    fail_below: float = 0.2


def _flaky(log: Any, rng: np.random.Generator, cfg: _FlakyConfig) -> Any:
    from slamkit.errors import EstimatorError
    from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

    u = rng.random()
    if u < cfg.fail_below:
        raise EstimatorError(f"injected failure (u={u:.3f})")
    return dead_reckoning(log, DeadReckoningConfig())


def _register_flaky() -> None:
    from slamkit.experiments.methods import MethodInfo, register_method

    with contextlib.suppress(ValueError):
        register_method(MethodInfo("demo-flaky", "baseline", "dead reckoning failing on 20 % of "
                                   "seeds (benchmark of failure handling)", _FlakyConfig, _flaky,
                                   stochastic=True))  # fmt: skip


_register_flaky()


# --------------------------------------------------------------------------------------------
# the other benchmarks


def _flatten(obj: Any, prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(_flatten(v, f"{prefix}/{k}" if prefix else str(k)))
    elif isinstance(obj, list) and len(obj) <= 50:
        for i, v in enumerate(obj):
            key = None
            if isinstance(v, dict):
                key = next(
                    (str(v[k]) for k in ("method", "name", "dataset", "case") if k in v), None
                )
            out.update(_flatten(v, f"{prefix}/{key or i}"))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out[prefix] = float(obj)
    return out


def _speed_rows(bench: str, doc: dict[str, Any]) -> list[dict[str, Any]]:
    flat = _flatten({k: v for k, v in doc.items() if k not in ("command", "date")})
    rows = []
    for key, value in flat.items():
        leaf = key.rsplit("/", 1)[-1].lower()
        if any(w in leaf for w in _SPEED_WORDS) and "seed" not in leaf:
            case, _, quantity = key.rpartition("/")
            rows.append({"benchmark": bench, "case": case, "quantity": quantity, "value": value})
    # ratio to the fastest time within one benchmark and case (explicit ratios are kept as given)
    by_case: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        if "ratio" not in r["quantity"] and "speedup" not in r["quantity"]:
            by_case.setdefault((r["benchmark"], r["case"].rsplit("/", 1)[0]), []).append(r)
    for group in by_case.values():
        best = min((r["value"] for r in group if r["value"] > 0), default=None)
        for r in group:
            r["ratio"] = r["value"] / best if best else None
    return rows


def run_other(name: str, quick: bool) -> list[dict[str, Any]]:
    args = ARGS.get(name, ([], []))[0 if quick else 1]
    started = time.time()
    proc = subprocess.run([PY, str(ROOT / "benchmarks" / name), *args], cwd=ROOT,
                          capture_output=True, text=True)  # fmt: skip
    wall = time.time() - started
    rows = [{"benchmark": name, "case": "(script)", "quantity": "wall_s", "value": wall,
             "ratio": None}]  # fmt: skip
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["?"]
        rows[0]["quantity"] = f"FAILED (exit {proc.returncode}): {tail[0][:120]}"
        return rows
    for path in sorted(RESULTS.glob("*.json")):
        if path.stat().st_mtime >= started:
            with contextlib.suppress(json.JSONDecodeError):
                rows += _speed_rows(f"{name}:{path.name}", json.loads(path.read_text()))
    return rows


# --------------------------------------------------------------------------------------------
# the compare part


def _cli(args: list[str], **kw: Any) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "benchmarks"),
                                                        os.environ.get("PYTHONPATH", "")])}  # fmt: skip
    return subprocess.run([PY, "-m", "slamkit.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, check=True, **kw)  # fmt: skip


def _rows(out: Path) -> list[dict[str, Any]]:
    from slamkit.experiments.store import ResultsStore

    return ResultsStore(out).rows()


def _timed(args: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    p = _cli(args)
    return time.perf_counter() - t0, p.stdout


def bench_compare(quick: bool, tmp: Path) -> dict[str, Any]:
    from slamkit.experiments.store import comparable

    runs = 10 if quick else 50
    methods = "dead-reckoning,ekf,sam"
    sweep = ["compare", "--dataset", "sim-floor", "--methods", methods, "--runs", str(runs),
             "--seed", "0", "--no-progress", "--no-figures"]  # fmt: skip
    res: dict[str, Any] = {"runs": runs, "methods": methods}
    t1, _ = _timed([*sweep, "--workers", "1", "--out", str(tmp / "inproc")])
    t2, _ = _timed([*sweep, "--workers", "2", "--out", str(tmp / "pool")])
    t3, _ = _timed([*sweep, "--workers", "2", "--backend", "dask", "--out", str(tmp / "dask")])
    rows = {k: _rows(tmp / k) for k in ("inproc", "pool", "dask")}
    res.update({
        "sweep_inprocess_s": t1, "sweep_pool2_s": t2, "sweep_dask2_s": t3,
        "pool2_speedup": t1 / t2, "dask2_speedup": t1 / t3,
        "rows": len(rows["pool"]),
        "pool_rows_equal_dask_rows": comparable(rows["pool"]) == comparable(rows["dask"]),
        "inprocess_rows_equal_pool_rows": comparable(rows["inproc"]) == comparable(rows["pool"]),
    })  # fmt: skip
    # killed halfway, then resumed
    out = tmp / "killed"
    env = {**os.environ}
    proc = subprocess.Popen([PY, "-m", "slamkit.cli", *sweep, "--workers", "2", "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    total = 3 * runs
    csv_path = out / "results.csv"
    while proc.poll() is None:
        n = max(0, len(csv_path.read_text().splitlines()) - 1) if csv_path.exists() else 0
        if n >= total // 2:
            os.killpg(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.2)
    proc.wait()
    before = len(_rows(out))
    t_resume, text = _timed([*sweep, "--workers", "2", "--out", str(out)])
    executed = int(text.split(" run(s) executed")[0].rsplit("\n", 1)[-1])
    res.update({
        "killed_after_rows": before, "resume_executed": executed, "resume_s": t_resume,
        "resume_ran_only_missing": executed == total - before,
        "resumed_rows_equal_pool_rows": comparable(_rows(out)) == comparable(rows["pool"]),
    })  # fmt: skip
    # an injected failing method beside a working one
    out = tmp / "flaky"
    _cli(["compare", "--dataset", "sim-floor", "--methods", "demo-flaky,dead-reckoning",
          "--runs", str(runs), "--workers", "2", "--import", "run_all", "--no-figures",
          "--no-progress", "--out", str(out)])  # fmt: skip
    fr = _rows(out)
    res.update({
        "flaky_failed_runs": sum(r["status"] != "ok" for r in fr if r["method"] == "demo-flaky"),
        "flaky_ok_runs": sum(r["status"] == "ok" for r in fr if r["method"] == "demo-flaky"),
        "dead_reckoning_ok_runs": sum(r["status"] == "ok" for r in fr
                                      if r["method"] == "dead-reckoning"),
    })  # fmt: skip
    # the main command
    plaza = ["compare", "--dataset", "plaza1", "--no-progress", "--out", str(tmp / "plaza1")]
    if quick:
        plaza += ["--steps", "2000"]
    t_plaza, text = _timed(plaza)
    res["plaza1_compare_s"] = t_plaza
    res["plaza1_table"] = text
    res["plaza1_runtime_s"] = {
        r["method"]: r["runtime_s"] for r in _rows(tmp / "plaza1") if r["status"] == "ok"
    }
    return res


# --------------------------------------------------------------------------------------------


def _table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| benchmark | case | quantity | value | ratio to fastest |",
        "|---|---|---|---:|---:|",
    ]
    for r in rows:
        v = r["value"]
        ratio = r.get("ratio")
        lines.append(f"| {r['benchmark']} | {r['case']} | {r['quantity']} | {v:.4g} | "
                     f"{'' if ratio is None else f'{ratio:.2f}'} |")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs of every part")
    ap.add_argument("--only", nargs="*", default=None,
                    help="parts to run: compare and/or bench_*.py names")  # fmt: skip
    ap.add_argument("--tmp", default=None, help="where the compare sweeps write (default: tmp)")
    args = ap.parse_args(argv)
    import tempfile

    date = dt.datetime.now().isoformat(timespec="seconds")
    cmd = " ".join(["python", "benchmarks/run_all.py", *(argv or sys.argv[1:])])
    parts = args.only or [
        "compare",
        *sorted(p.name for p in (ROOT / "benchmarks").glob("bench_*.py")),
    ]
    rows: list[dict[str, Any]] = []
    RESULTS.mkdir(exist_ok=True)
    for part in parts:
        if part == "compare":
            tmp = Path(args.tmp or tempfile.mkdtemp(prefix="slamkit-bench-"))
            res = bench_compare(args.quick, tmp)
            doc = {"command": cmd, "date": date, **res}
            (RESULTS / f"compare-{date[:10]}.json").write_text(json.dumps(doc, indent=1))
            md = [f"# compare benchmark (issue 8)\n\ncommand: `{cmd}`  \ndate: {date}  \n"
                  f"machine: {os.cpu_count()} cores, shared\n", "| quantity | value |", "|---|---|"]  # fmt: skip
            md += [f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
                   for k, v in res.items() if k not in ("plaza1_table", "plaza1_runtime_s")]  # fmt: skip
            md += ["", "`slamkit compare --dataset plaza1`:", "", "```", res["plaza1_table"], "```"]
            (RESULTS / f"compare-{date[:10]}.md").write_text("\n".join(md) + "\n")
            sp = {
                k: v
                for k, v in res.items()
                if isinstance(v, float) and (k.endswith("_s") or k.endswith("speedup"))
            }
            for k, v in sp.items():
                rows.append({"benchmark": "compare", "case": f"sim-floor {res['runs']} runs × 3"
                             if k.startswith(("sweep", "pool", "dask", "resume")) else "plaza1",
                             "quantity": k, "value": v,
                             "ratio": v / res["sweep_pool2_s"] if k.startswith("sweep") else None})  # fmt: skip
            for m, v in res["plaza1_runtime_s"].items():
                if v is not None:
                    rows.append({"benchmark": "compare", "case": "plaza1 per method",
                                 "quantity": f"{m} runtime_s", "value": v, "ratio": None})  # fmt: skip
        else:
            rows += run_other(part, args.quick)
    table = _table(rows)
    print(table)
    head = f"# all benchmarks\n\ncommand: `{cmd}`  \ndate: {date}\n\n"
    (RESULTS / f"compare-all-{date[:10]}.md").write_text(head + table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
