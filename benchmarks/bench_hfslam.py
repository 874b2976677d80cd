"""Hf SLAM's measured claims: where its noise adaptation takes R, which weight after the cuckoo
search, its cost against UFastSLAM's, and Victoria Park.

Run: ``python benchmarks/bench_hfslam.py --part PART [--seeds 0 1 ...]``, one part a
call, each writing ``benchmarks/results/hfslam-PART.md`` (``--out`` another file):

- ``r-scales``: the final R over the Log's R (the ``r_scale_final_*`` metrics) on sim-floor,
  sim-large and sim-webmap, started from the Log's R × 0.25 and × 4 (30 particles, the
  defaults): the range over the seeds per dataset and start.
- ``cso-weight``: ``cso_weight="paper"`` against ``"corrected"`` on sim-floor (30 particles):
  ATE RMSE and pose NEES per seed, their means, the paired wins.
- ``speed``: Hf SLAM's time per run over UFastSLAM's on sim-floor at 30 particles, runs
  alternated in one process (median of ``--repeats`` pairs), for the compiled (default) and
  the numpy backends; and the share of the run inside the cuckoo search.
- ``victoria``: Hf SLAM on the raw Victoria Park Log (30 particles, per-particle ML
  association, the defaults otherwise): ATE RMSE against the GPS per seed and their mean,
  against the Hf SLAM paper's 2.712 m. Long (minutes a seed): run under ``nice -n 10``.
  ``--append`` adds the seeds to an existing file's (its JSON block).

Seeds seed the dataset (simulations) and the filter (``default_rng(1000 + seed)``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.datasets import load
from slamkit.evaluation import evaluate
from slamkit.experiments.benchstamp import stamp
from slamkit.filtering.hfslam import HfSLAMConfig, HfSLAMRunner, run_hfslam
from slamkit.filtering.ufastslam import UFastSLAMConfig, run_ufastslam

RESULTS = Path(__file__).resolve().parent / "results"
PAPER_VICTORIA_ATE = 2.712


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(1000 + seed)


def _scales(est: Any) -> tuple[float, float]:
    m = est.params["metrics"]
    return float(m["r_scale_final_range"]), float(m["r_scale_final_bearing"])


def part_r_scales(seeds: list[int], data_dir: str | None) -> tuple[str, list[dict]]:
    rows = []
    for ds in ("sim-floor", "sim-large", "sim-webmap"):
        for start in (0.25, 4.0):
            for seed in seeds:
                log = load(ds, seed=seed, data_dir=data_dir)
                cfg = HfSLAMConfig(particles=30, meas_cov_scale=start)
                est = run_hfslam(log, _rng(seed), cfg)
                r, b = _scales(est)
                ate = evaluate(est, log).ate_rmse
                rows.append(
                    {
                        "dataset": ds,
                        "start": start,
                        "seed": seed,
                        "range": r,
                        "bearing": b,
                        "ate_rmse": ate,
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
    lines = [
        "Final R over the Log's R (the true R of these simulations) after Hf SLAM at its "
        "defaults (30 particles, untrained covariance-matching IFLS, differenced gated "
        f"innovations, cuckoo search), started from the Log's R × 0.25 or × 4; seeds {_span(seeds)}.",
        "",
        "| dataset | start | seeds | range scale min-max | bearing scale min-max | ATE RMSE mean [m] |",
        "|---|---|---|---|---|---|",
    ]
    for ds in ("sim-floor", "sim-large", "sim-webmap"):
        for start in (0.25, 4.0):
            sel = [x for x in rows if x["dataset"] == ds and x["start"] == start]
            r = [x["range"] for x in sel]
            b = [x["bearing"] for x in sel]
            a = np.mean([x["ate_rmse"] for x in sel])
            lines.append(
                f"| {ds} | × {start:g} | {len(sel)} | {min(r):.2f}-{max(r):.2f} | "
                f"{min(b):.2f}-{max(b):.2f} | {a:.3f} |"
            )
    logs = np.log([[x["range"], x["bearing"]] for x in rows])
    inside = np.mean((logs > np.log(0.5)) & (logs < np.log(2.0)))
    lines += [
        "",
        f"All {logs.size} values: {100 * inside:.0f} % inside [0.5, 2]; log-scale mean "
        f"{logs.mean():.3f}, sd {logs.std(ddof=1):.3f}.",
    ]
    return "\n".join(lines), rows


def _nees_mean(est: Any, log: Any) -> float:
    v = evaluate(est, log).nees_mean
    return float("nan") if v is None else float(v)


def part_cso_weight(seeds: list[int], data_dir: str | None) -> tuple[str, list[dict]]:
    rows = []
    for seed in seeds:
        log = load("sim-floor", seed=seed, data_dir=data_dir)
        row: dict[str, Any] = {"seed": seed}
        for w in ("paper", "corrected"):
            est = run_hfslam(log, _rng(seed), HfSLAMConfig(particles=30, cso_weight=w))  # type: ignore[arg-type]
            row[f"{w}_ate"] = evaluate(est, log).ate_rmse
            row[f"{w}_nees"] = _nees_mean(est, log)
        rows.append(row)
        print(json.dumps(row), flush=True)
    lines = [
        "Hf SLAM on sim-floor (30 particles, the defaults otherwise) with the weight after the "
        "cuckoo search as eq. 56 prints it (`paper`: w p(z|x'), the observation counted twice "
        "with UFastSLAM's proposal) or the importance weight (`corrected`: × p(x'|x)/q(x')); "
        f"seeds {_span(seeds)}, the same random numbers for both. Pose NEES: 3 degrees of "
        "freedom, mean over the run (ANEES = its mean over the seeds; 3 is consistent).",
        "",
        "| seed | ATE paper [m] | ATE corrected [m] | NEES paper | NEES corrected |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['paper_ate']:.4f} | {r['corrected_ate']:.4f} | "
            f"{r['paper_nees']:.2f} | {r['corrected_nees']:.2f} |"
        )
    pa = np.array([r["paper_ate"] for r in rows])
    ca = np.array([r["corrected_ate"] for r in rows])
    pn = np.array([r["paper_nees"] for r in rows])
    cn = np.array([r["corrected_nees"] for r in rows])
    lines += [
        "",
        f"ATE RMSE mean: paper {pa.mean():.4f} ± {pa.std(ddof=1):.4f} m, corrected "
        f"{ca.mean():.4f} ± {ca.std(ddof=1):.4f} m (± sd over seeds); corrected lower on "
        f"{int((ca < pa).sum())} of {len(rows)} seeds.",
        f"ANEES: paper {np.nanmean(pn):.2f}, corrected {np.nanmean(cn):.2f}.",
    ]
    return "\n".join(lines), rows


class _TimedRunner(HfSLAMRunner):
    """Hf SLAM's runner timing its cuckoo search."""

    search_seconds: float = 0.0

    def _cuckoo(self, *args: Any) -> Any:
        t = time.perf_counter()
        out = super()._cuckoo(*args)
        type(self).search_seconds += time.perf_counter() - t
        return out


def part_speed(seeds: list[int], data_dir: str | None, repeats: int) -> tuple[str, list[dict]]:
    import slamkit.filtering.hfslam as hf

    log = load("sim-floor", seed=seeds[0], data_dir=data_dir)
    rows = []
    for backend in ("numba", "numpy"):
        hc = HfSLAMConfig(particles=30, backend=backend)
        uc = UFastSLAMConfig(particles=30, backend=backend)
        run_hfslam(log, _rng(0), hc)  # compile / warm up
        run_ufastslam(log, _rng(0), uc)
        th, tu, share = [], [], []
        for r in range(repeats):
            t = time.perf_counter()
            run_ufastslam(log, _rng(r), uc)
            tu.append(time.perf_counter() - t)
            real = hf.HfSLAMRunner
            hf.HfSLAMRunner = _TimedRunner  # type: ignore[misc]
            _TimedRunner.search_seconds = 0.0
            try:
                t = time.perf_counter()
                run_hfslam(log, _rng(r), hc)
                th.append(time.perf_counter() - t)
            finally:
                hf.HfSLAMRunner = real  # type: ignore[misc]
            share.append(_TimedRunner.search_seconds / th[-1])
        ratios = np.array(th) / np.array(tu)
        row = {
            "backend": backend,
            "ratio_median": float(np.median(ratios)),
            "ratio_min": float(ratios.min()),
            "ratio_max": float(ratios.max()),
            "search_share": float(np.median(share)),
            "repeats": repeats,
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    lines = [
        f"Time per run of Hf SLAM over UFastSLAM's on sim-floor (seed {seeds[0]}, 399 poses, "
        f"30 particles, the defaults), {repeats} runs of each alternated in one process after a "
        "warm-up run; the ratio per pair, its median and range (ratios only: the machine is "
        "shared). Search share: the part of Hf SLAM's run inside the cuckoo search.",
        "",
        "| backend | Hf SLAM / UFastSLAM median | min-max | search share |",
        "|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['backend']} | {r['ratio_median']:.2f} | {r['ratio_min']:.2f}-"
            f"{r['ratio_max']:.2f} | {100 * r['search_share']:.0f} % |"
        )
    return "\n".join(lines), rows


def part_victoria(
    seeds: list[int], data_dir: str | None, old: list[dict]
) -> tuple[str, list[dict]]:
    log = load("victoria-park", data_dir=data_dir)
    rows = [r for r in old if r["seed"] not in seeds]
    for seed in seeds:
        t = time.process_time()
        est = run_hfslam(log, _rng(seed), HfSLAMConfig(particles=30, association="ml"))
        r, b = _scales(est)
        row = {
            "seed": seed,
            "ate_rmse": evaluate(est, log).ate_rmse,
            "landmarks": len(est.landmarks),
            "range": r,
            "bearing": b,
            "cpu_s": time.process_time() - t,
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    rows.sort(key=lambda r: r["seed"])
    ate = np.array([r["ate_rmse"] for r in rows])
    lines = [
        "Hf SLAM on the raw Victoria Park Log (30 particles, per-particle ML association, the "
        "defaults otherwise: untrained covariance-matching IFLS, cuckoo search); ATE RMSE "
        "against the GPS after SE(2) alignment; the Hf SLAM paper reports 2.712 m.",
        "",
        "| seed | ATE RMSE [m] | landmarks | R final / Log's R (range, bearing) | CPU s |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['ate_rmse']:.3f} | {r['landmarks']} | "
            f"{r['range']:.2f}, {r['bearing']:.2f} | {r['cpu_s']:.0f} |"
        )
    lines += [
        "",
        f"Mean over {len(rows)} seeds: {ate.mean():.3f} m (sd {ate.std(ddof=1) if len(ate) > 1 else 0:.3f}, "
        f"min {ate.min():.3f}, max {ate.max():.3f}); the paper's figure {PAPER_VICTORIA_ATE} m.",
    ]
    return "\n".join(lines), rows


def _span(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(map(str, seeds))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--part", required=True, choices=["r-scales", "cso-weight", "speed", "victoria"]
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--data-dir", default=None)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--append", action="store_true")
    args = ap.parse_args(argv)
    out = args.out or RESULTS / f"hfslam-{args.part}.md"
    header = stamp([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]).header()
    if args.part == "r-scales":
        text, rows = part_r_scales(args.seeds, args.data_dir)
    elif args.part == "cso-weight":
        text, rows = part_cso_weight(args.seeds, args.data_dir)
    elif args.part == "speed":
        text, rows = part_speed(args.seeds, args.data_dir, args.repeats)
    else:
        old: list[dict] = []
        if args.append and out.exists():
            body = out.read_text()
            old = json.loads(body.split("```json\n", 1)[1].split("\n```", 1)[0])
        text, rows = part_victoria(args.seeds, args.data_dir, old)
    title = {
        "r-scales": "Hf SLAM: where the noise adaptation takes R",
        "cso-weight": "Hf SLAM: the weight after the cuckoo search",
        "speed": "Hf SLAM's cost against UFastSLAM's",
        "victoria": "Hf SLAM on Victoria Park",
    }[args.part]
    body = f"{header}\n\n# {title}\n\n{text}\n\n```json\n{json.dumps(rows, indent=1)}\n```\n"
    out.write_text(body)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
