"""SAM's basin of convergence: from how many random starts does Levenberg-Marquardt reach the
minimum that SAM's default start reaches, and does the global strategy get there from any?

Per dataset (Plaza1, Plaza2, goats15, goats16 by default, each Log as the loader gives it):

- **reference**: SAM at its defaults (dead reckoning, beacons by grid vote), its final total error
  ``F₀`` and estimate;
- **plain LM from a random start** (``initial=random``, seed ``s``): every pose and beacon uniform
  over the site box, headings uniform, then SAM's optimiser as it is (100 iterations);
- **the global strategy** (``initial=global``, seed ``s``): the odometry chain with grid-voted
  beacons plus ``global_draws`` starts of the same chain with beacons drawn uniformly over the
  site, each solved, the lowest total error kept. Each draw is also scored on its own (the
  column "chain + random beacons"): how often the optimiser finds the minimum once the poses
  are the odometry chain but the beacons are anywhere.

A run *reaches the minimum* when its final error is within a relative ``--rtol`` of ``F₀`` and
its poses and beacons, after the rigid fit (Umeyama) onto the reference's, are within ``--atol``
metres of them everywhere (the largest distance over every kept pose and beacon). The tolerance:
LM stops when an iteration lowers the error by less than 1e-7 relative, so two runs that end in
one basin differ by about that; a different basin differs by whole units of χ² (a beacon's
mirror position, a twist of the trajectory). The table gives the largest relative difference
among the runs that matched and the smallest among those that did not, so the margin on either
side of the tolerance is visible.

Shares carry a 95 % Clopper-Pearson interval. Plain LM from a random start costs 30-100 s a start
on Plaza (10 000 / 4 000 poses, 100 iterations), so ``--plain-starts`` can limit it there.

Every run is stored in ``--cache`` as it finishes (one ``.npz`` per run) and a run already there
is not repeated, so an interrupted sweep resumes; runs go seed by seed across the datasets, and
``--report`` writes the table from whatever the cache holds (the counts say how many).

Run: ``nice -n 10 .venv/bin/python benchmarks/bench_sam_basin.py [--starts 50] [--plain-starts
plaza1=N,...] [--datasets plaza1,...] [--jobs 2] [--cache DIR] [--report]
> benchmarks/results/sam-basin.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.stats import beta

from slamkit.datasets import load
from slamkit.experiments.benchstamp import stamp
from slamkit.geometry import align_se2
from slamkit.smoothing import SamConfig, sam

_LOGS: dict[str, Any] = {}


def _log(name: str) -> Any:
    if name not in _LOGS:
        _LOGS[name] = load(name)
    return _LOGS[name]


def points(est: Any) -> tuple[np.ndarray, list[int]]:
    """Every pose position and beacon of ``est`` (beacons in id order)."""
    ids = sorted(est.landmarks)
    lm = np.array([est.landmarks[i] for i in ids]).reshape(-1, 2)
    return np.vstack([est.poses[:, :2], lm]), ids


def distance(est: Any, ref: Any) -> float:
    """Largest distance [m] of ``est``'s poses and beacons from ``ref``'s after the rigid fit
    (inf when the beacon sets differ)."""
    p, ids = points(est)
    q, ref_ids = points(ref)
    if ids != ref_ids:
        return float("inf")
    fit = align_se2(p, q).apply_points(p)
    return float(np.linalg.norm(fit - q, axis=1).max())


def cache_file(cache: Path, task: tuple[str, str, int, int]) -> Path:
    name, kind, seed, draws = task
    return cache / f"{name}-{kind}-s{seed}-d{draws}.npz"


def store(path: Path, row: dict[str, Any]) -> None:
    est = row.pop("estimate")
    ids = sorted(est.landmarks)
    lm = np.array([est.landmarks[i] for i in ids]).reshape(-1, 2)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, poses=est.poses, ids=np.array(ids), lm=lm, meta=json.dumps(row))
    tmp.replace(path)


def restore(path: Path) -> dict[str, Any]:
    with np.load(path) as z:
        row: dict[str, Any] = json.loads(str(z["meta"]))
        landmarks = {int(i): m for i, m in zip(z["ids"], z["lm"], strict=True)}
        row["estimate"] = SimpleNamespace(poses=z["poses"], landmarks=landmarks)
    return row


def run_cached(job: tuple[tuple[str, str, int, int], str]) -> None:
    task, cache = job
    path = cache_file(Path(cache), task)
    if not path.exists():
        store(path, run_one(task))


def run_one(task: tuple[str, str, int, int]) -> dict[str, Any]:
    """One SAM run: ``(dataset, kind, seed, draws)`` with kind ``default``, ``random`` or
    ``global``; the estimate's final errors, poses and beacons, and its wall time."""
    name, kind, seed, draws = task
    log = _log(name)
    initial = {"default": "auto", "random": "random", "global": "global"}[kind]
    cfg = SamConfig(covariances="none", initial=initial, global_draws=draws)
    t0 = time.perf_counter()
    est = sam(log, cfg, rng=np.random.default_rng(seed))
    seconds = time.perf_counter() - t0
    return {
        "dataset": name,
        "kind": kind,
        "seed": seed,
        "final_error": float(est.params["final_error"]),
        "candidates": est.params["global_candidates"],
        "start": est.params["global_start"],
        "iterations": est.params["iterations"],
        "seconds": seconds,
        "estimate": est,
    }


def share(k: int, n: int) -> str:
    """``k/n (p %, 95 % CI lo-hi %)``, Clopper-Pearson."""
    if n == 0:
        return "–"
    lo = 0.0 if k == 0 else beta.ppf(0.025, k, n - k + 1)
    hi = 1.0 if k == n else beta.ppf(0.975, k + 1, n - k)
    return f"{k}/{n} ({100 * k / n:.0f} %, {100 * lo:.0f}-{100 * hi:.0f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--datasets", default="plaza1,plaza2,goats15,goats16")
    ap.add_argument("--starts", type=int, default=50, help="random starts per dataset")
    ap.add_argument(
        "--plain-starts", default="", help="per-dataset limit on plain-LM starts, e.g. plaza1=10"
    )
    ap.add_argument("--draws", type=int, default=SamConfig().global_draws)
    ap.add_argument("--rtol", type=float, default=1e-5)
    ap.add_argument("--atol", type=float, default=0.05)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cache", default="/tmp/bench-sam-basin")
    ap.add_argument("--report", action="store_true", help="only write the table from the cache")
    args = ap.parse_args()
    names = [n for n in args.datasets.split(",") if n]
    limit = {k: int(v) for k, v in (p.split("=") for p in args.plain_starts.split(",") if p)}
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    tasks: list[tuple[str, str, int, int]] = [(n, "default", 0, 0) for n in names]
    for s in range(args.starts):  # seed by seed, so a partial sweep covers every dataset
        for name in names:
            tasks.append((name, "global", s, args.draws))
            if s < limit.get(name, args.starts):
                tasks.append((name, "random", s, 0))
    if not args.report:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            list(pool.map(run_cached, [(t, str(cache)) for t in tasks]))
    rows = [restore(cache_file(cache, t)) for t in tasks if cache_file(cache, t).exists()]
    print(stamp(sys.argv).header() + "\n")
    print("# SAM's basin of convergence: random starts and the global strategy\n")
    print(
        f"Match: final error within {args.rtol:g} relative of the default start's and every pose "
        f"and beacon within {args.atol:g} m of its estimate after a rigid fit. Seeds "
        f"from 0 (`numpy.random.default_rng(seed)`); the strategy with "
        f"`global_draws={args.draws}`. Runtimes are wall seconds per start on 2 shared cores "
        f"({args.jobs} runs at a time), comparable only within this table.\n"
    )
    print(
        "| dataset | F₀ (default) | plain LM from random | its runtime [s] | "
        "chain + random beacons | global strategy | its runtime [s] | default runtime [s] |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    notes = []
    for name in names:
        mine = [r for r in rows if r["dataset"] == name]
        ref = next((r for r in mine if r["kind"] == "default"), None)
        if ref is None:
            continue
        f0, e0 = ref["final_error"], ref["estimate"]

        def match(err: float, est: Any, f0: float = f0, e0: Any = e0) -> bool:
            if abs(err - f0) > args.rtol * f0:
                return False
            return est is None or distance(est, e0) <= args.atol

        plain = [r for r in mine if r["kind"] == "random"]
        glob = [r for r in mine if r["kind"] == "global"]
        k_plain = sum(match(r["final_error"], r["estimate"]) for r in plain)
        k_glob = sum(match(r["final_error"], r["estimate"]) for r in glob)
        # each random-beacon draw scored by its final error (its estimate is not kept)
        draw_err = [
            c["final_error"]
            for r in glob
            for c in r["candidates"]
            if c["start"].startswith("chain+random")
        ]
        k_draw = sum(match(e, None) for e in draw_err)
        rel = [abs(r["final_error"] - f0) / f0 for r in plain + glob] + [
            abs(e - f0) / f0 for e in draw_err
        ]
        matched = [x for x in rel if x <= args.rtol]
        missed = [x for x in rel if x > args.rtol]
        dist = [
            distance(r["estimate"], e0)
            for r in plain + glob
            if abs(r["final_error"] - f0) <= args.rtol * f0
        ]
        kept = sorted({r["start"] for r in glob})

        def secs(rs: list[dict[str, Any]]) -> str:
            return f"{np.median([r['seconds'] for r in rs]):.3g}" if rs else "–"

        print(
            f"| {name} | {f0:.6g} | {share(k_plain, len(plain))} | {secs(plain)} | "
            f"{share(k_draw, len(draw_err))} | {share(k_glob, len(glob))} | {secs(glob)} | "
            f"{ref['seconds']:.3g} |"
        )
        worst_plain = max((r["final_error"] / f0 for r in plain), default=float("nan"))
        notes.append(
            f"- {name}: matched runs differ from F₀ by at most {max(matched, default=0):.1e} "
            f"relative and {max(dist, default=0):.3g} m; the closest miss is "
            f"{min(missed, default=float('nan')):.2e} relative above F₀; plain LM's worst end "
            f"{worst_plain:.3g}× F₀; the strategy kept the {', '.join(kept)} start(s); any "
            f"candidate below F₀ by more than the tolerance: "
            f"{any(e < f0 * (1 - args.rtol) for e in draw_err)}."
        )
    print("\nMargins of the tolerance and what the strategy kept:\n")
    print("\n".join(notes))


if __name__ == "__main__":
    main()
