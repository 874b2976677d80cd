"""Victoria Park: the trunk's diameter as an association cue (issue 7, session 12).

The preprocessed detections give each trunk's diameter as well as its range and bearing. The
front ends paired on range and bearing alone; with ``assoc_descriptor_sigma`` a pair's test
also carries ``(d − d̄_j)² / (σ_d² + σ_d²/n_j)`` against the landmark's mean diameter so far,
and its gates one more degree of freedom (:func:`slamkit.association.descriptor_d2`).

The rule, fixed before any run with the cue: ``σ_d`` is the pooled within-landmark SD of the
diameters on the ids of the loader-noise iSAM2-NN run (the reference; the joint laser
calibration, ``bench_realworld``'s configuration), :func:`slamkit.association
.descriptor_scatter`. No GPS is read to choose it. Each estimator then runs once without and
once with the cue at that ``σ_d``, and is scored against the cleaned GPS (ATE after SE(2)
alignment), over the whole run and over the top-of-map stretch 1285-1329 s that carries most of
iSAM2's squared error (docs/design.md, "iSAM2's worst Victoria stretch"). The agreement of the
two runs' ids is ``score_association`` of one against the other (the share of rows whose
landmark corresponds under the best one-to-one matching).

``--veto`` runs the cue in its second form, ``assoc_descriptor_new=False``: the diameter enters
the acceptance test only, so a row whose diameter alone disagrees is rejected rather than made
a new landmark. It was added after the first full run (session 12), whose iSAM2 made 397
landmarks for the reference's 340 (a count read without the GPS); that run's GPS scores had
been seen.

Also reported, to judge the cue: the within-landmark robust SD (1.4826 × MAD) over range bins,
the SD between the landmarks' mean diameters, and the share of paired rows whose diameter lies
beyond 3 σ_d of their landmark's mean (the cue's tail).

Also measured on the reference, no GPS (session 13): whether the range carries the diameter's
error. The ACFR detector's range is to the trunk's centre, the nearest return plus the
radius ρ = d/2 it estimates from the trunk's angular width; if so, a row's range residual (at
the reference's smoothed poses and landmarks) rises with its ρ's deviation from its landmark's
mean, with slope 1, and the cue's range and diameter are not independent. Reported: the
within-landmark least-squares slope of the range residual on ρ, with the range as a covariate,
overall and per range bin, its SE clustered by landmark, and the share of the within-landmark
residual variance the ρ term explains.

Run: ``/work/venv/bin/python benchmarks/bench_victoria_descriptor.py [--methods isam2 ekf]
[--cache PATH] [--tag T] [--quick] [--veto]`` (``--cache``: the reference iSAM2 estimate pickled to / read from
PATH; it takes minutes). Writes ``benchmarks/results/victoria-descriptor-<date>[-T].md/.json``.
"""

from __future__ import annotations

import argparse
import itertools
import pickle
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.association import descriptor_scatter, score_association
from slamkit.evaluation import evaluate
from slamkit.experiments.runner import head_seconds
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.models.sensors import BearingRangeSensor
from slamkit.smoothing import Isam2Config, isam2
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_realworld as br
import bench_realworld_filters as brf
from _revision import run_record, write_result

STRETCH = (1285.0, 1329.0)
RANGE_BINS = (0.0, 10.0, 20.0, 30.0)
#: the EKF as bench_realworld_filters runs it on Victoria (``ekf-nn``)
EKF_VICTORIA = dict(brf.SETTINGS["victoria-park"]["ekf-nn"])


def scatter_by_range(ids: np.ndarray, d: np.ndarray, r: np.ndarray) -> dict[str, Any]:
    """Robust within-landmark SD per range bin, the SD between landmark means, and the tail."""
    ok = (ids >= 0) & np.isfinite(d)
    u, g, n = np.unique(ids[ok], return_inverse=True, return_counts=True)
    mean = np.bincount(g, d[ok]) / n
    dev = d[ok] - mean[g]
    sigma, _ = descriptor_scatter(ids, d)
    bins = []
    for lo, hi in itertools.pairwise(RANGE_BINS):
        sel = (r[ok] >= lo) & (r[ok] < hi)
        mad = 1.4826 * float(np.median(np.abs(dev[sel]))) if sel.any() else float("nan")
        bins.append({"range": [lo, hi], "rows": int(sel.sum()), "robust_sd": mad})
    return {
        "robust_sd": 1.4826 * float(np.median(np.abs(dev))),
        "by_range": bins,
        "between_sd": float(np.std(mean[n >= 5])),
        "landmarks": len(u),
        "beyond_3sigma": float(np.mean(np.abs(dev) > 3 * sigma)),
    }


def range_on_radius(est: Estimate, log: Log) -> dict[str, Any]:
    """The within-landmark regression of the range residual at ``est`` on the row's radius
    ``ρ = d/2`` (module docstring): slope, clustered SE and explained share, overall (with the
    range as a covariate) and per :data:`RANGE_BINS` bin (ρ alone)."""
    m = log.measurements
    assert m.descriptor is not None
    ids = np.asarray(est.params["association_ids"])
    ok = (ids >= 0) & np.isfinite(m.descriptor) & np.isin(ids, list(est.landmarks))
    lm = np.array([est.landmarks[int(i)] for i in ids[ok]])
    pose = np.asarray(est.poses)[m.pose_index[ok]]
    res = m.range[ok] - BearingRangeSensor(log.sensor_offset).h(pose, lm)[:, 0]
    _, g = np.unique(ids[ok], return_inverse=True)

    def within(x: np.ndarray, sel: np.ndarray) -> np.ndarray:
        n = np.bincount(g[sel], minlength=g.max() + 1)
        mean = np.bincount(g[sel], x[sel], minlength=len(n)) / np.maximum(n, 1)
        return x[sel] - mean[g[sel]]

    def fit(sel: np.ndarray, covariate: bool) -> dict[str, Any]:
        y = within(res, sel)
        X = np.column_stack([within(m.descriptor[ok] / 2, sel)]
                            + ([within(m.range[ok], sel)] if covariate else []))  # fmt: skip
        beta, *_ = np.linalg.lstsq(X, y, rcond=None)
        e = y - X @ beta
        bread = np.linalg.inv(X.T @ X)
        score = np.stack([np.bincount(g[sel], X[:, k] * e, minlength=g.max() + 1)
                          for k in range(X.shape[1])], 1)  # fmt: skip
        cov = bread @ (score.T @ score) @ bread  # clustered by landmark
        rho = X[:, 0] * beta[0]
        return {"rows": int(sel.sum()), "slope": float(beta[0]), "se": float(np.sqrt(cov[0, 0])),
                "explained": float(rho @ rho / (y @ y)), "sd_residual": float(y.std()),
                "sd_radius": float(X[:, 0].std())}  # fmt: skip

    r = m.range[ok]
    out = {"all": fit(np.ones(len(r), bool), True), "by_range": []}
    for lo, hi in itertools.pairwise(RANGE_BINS):
        out["by_range"].append({"range": [lo, hi], **fit((r >= lo) & (r < hi), False)})
    return out


def stretch_rmse(est: Estimate, log: Log) -> tuple[float, float | None]:
    """ATE over the whole run and over :data:`STRETCH` (the same whole-run alignment; None when
    the Log ends before it)."""
    m = evaluate(est, log)
    s = m.series
    assert s is not None
    sel = (s.times >= STRETCH[0]) & (s.times <= STRETCH[1])
    return float(m.ate_rmse), float(np.sqrt(np.mean(s.ate[sel] ** 2))) if sel.any() else None


def run(method: str, log: Log, sigma: float | None, new: bool = True) -> tuple[Estimate, float]:
    """``method`` on ``log`` with the cue at ``sigma`` (None: off), ``new``: in the new-landmark
    test too; process CPU seconds."""
    t0 = time.process_time()
    cue = {"assoc_descriptor_sigma": sigma, "assoc_descriptor_new": new}
    if method == "isam2":
        est = isam2(log, Isam2Config(**br.CONFIGS["victoria-park"], **cue))
    else:
        est = run_ekf(log, np.random.default_rng(0), EKFConfig(**EKF_VICTORIA, **cue))
    return est, time.process_time() - t0


def reference(log: Log, cache: Path | None) -> tuple[Estimate, float]:
    if cache is not None and cache.exists():
        with cache.open("rb") as f:
            d = pickle.load(f)
        return d["est"], float(d["cpu"])
    est, cpu = run("isam2", log, None)
    if cache is not None:
        with cache.open("wb") as f:
            pickle.dump({"est": est, "cpu": cpu}, f)
    return est, cpu


def summary(method: str, cue: str, est: Estimate, log: Log, cpu: float,
            ref_ids: np.ndarray | None) -> dict[str, Any]:  # fmt: skip
    ate, stretch = stretch_rmse(est, log)
    ids = np.asarray(est.params["association_ids"])
    out = {"method": method, "cue": cue, "ate_rmse": ate, "stretch_rmse": stretch,
           "ate_max": float(evaluate(est, log).ate_max), "landmarks": len(est.landmarks),
           "rows_paired": int((ids >= 0).sum()), "rows_rejected": int((ids == -2).sum()),
           "cpu_s": cpu}  # fmt: skip
    if ref_ids is not None:
        both = (ids >= 0) & (ref_ids >= 0)
        out["agreement_with_reference"] = score_association(ids[both], ref_ids[both]).accuracy
    return out


def fmt(x: float | None) -> str:
    return "–" if x is None else f"{x:.3f}"


def markdown(header: dict[str, Any], res: dict[str, Any]) -> str:
    sc = res["scatter"]
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ", f"Date: "
             f"{header['date']}  ", f"Revision: {header['revision']}", "", header["note"], "",
             "## The cue's σ (rule: pooled within-landmark SD on the reference's ids)", "",
             f"- σ_d = **{res['sigma_d']:.4f} m** ({res['sigma_dof']} degrees of freedom, "
             f"{sc['landmarks']} landmarks)",
             f"- robust SD (1.4826 MAD) {sc['robust_sd']:.4f} m; by range: " + ", ".join(
                 f"{b['range'][0]:g}-{b['range'][1]:g} m {b['robust_sd']:.3f} ({b['rows']} rows)"
                 for b in sc["by_range"]),
             f"- SD between the landmarks' mean diameters (≥ 5 rows): {sc['between_sd']:.3f} m",
             f"- paired rows beyond 3 σ_d of their landmark's mean: "
             f"{100 * sc['beyond_3sigma']:.2f} % (a Gaussian: 0.27 %)", ""]  # fmt: skip
    rr = res.get("range_on_radius")
    if rr is not None:
        a = rr["all"]
        lines += ["## Does the range carry the radius's error? (module docstring)", "",
                  f"Within-landmark slope of the range residual on ρ = d/2, range as covariate: "
                  f"**{a['slope']:.3f} ± {a['se']:.3f}** (SE clustered by landmark; {a['rows']} "
                  f"rows); the ρ term explains {100 * a['explained']:.1f} % of the "
                  f"within-landmark residual variance (SD {a['sd_residual']:.3f} m).", "",
                  "| range [m] | rows | slope | SE | explained | SD residual [m] | SD ρ [m] |",
                  "|---|---|---|---|---|---|---|"]  # fmt: skip
        lines += [f"| {b['range'][0]:g}-{b['range'][1]:g} | {b['rows']} | {b['slope']:.3f} | "
                  f"{b['se']:.3f} | {100 * b['explained']:.1f} % | {b['sd_residual']:.3f} | "
                  f"{b['sd_radius']:.3f} |" for b in rr["by_range"]]  # fmt: skip
        lines.append("")
    lines += ["## Runs", "",
              "| method | cue | ATE [m] | stretch 1285-1329 s [m] | max [m] | landmarks | rows "
              "paired | rows rejected | ids agree with reference | CPU [s] |",
              "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in res["runs"]:
        agree = r.get("agreement_with_reference")
        lines.append(
            f"| {r['method']} | {r['cue']} | {r['ate_rmse']:.3f} | {fmt(r['stretch_rmse'])} | "
            f"{r['ate_max']:.2f} | {r['landmarks']} | {r['rows_paired']} | {r['rows_rejected']} "
            f"| {'–' if agree is None else f'{100 * agree:.2f} %'} | {r['cpu_s']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--methods",
        nargs="*",
        default=["isam2", "ekf"],
        choices=["isam2", "ekf"],
        help="the runs (none: the σ and the range-radius regression only)",
    )
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--tag", default="")
    ap.add_argument("--quick", action="store_true", help="the first 300 s only (a smoke run)")
    ap.add_argument(
        "--veto",
        action="store_true",
        help="the cue in the acceptance test only (assoc_descriptor_new=False)",
    )
    args = ap.parse_args()
    path, header = run_record("victoria-descriptor", args.tag)
    log = br.victoria_log("laser", "laser")
    if args.quick:
        log = head_seconds(log, 300.0)
    header |= {
        "title": "Victoria Park: the trunk diameter as an association cue",
        "note": ("Method and rule: module docstring. Joint laser calibration; iSAM2 as "
                 "bench_realworld (NN, 30 m, prune off), the EKF NN with a 30 m association "
                 "range. ATE against the cleaned GPS after SE(2) alignment; the stretch's RMSE "
                 "uses the whole run's alignment. " + br.steering_note(log)
                 + (" QUICK: the first 300 s only." if args.quick else "")),
    }  # fmt: skip
    m = log.measurements
    assert m.descriptor is not None
    ref, ref_cpu = reference(log, args.cache)
    ref_ids = np.asarray(ref.params["association_ids"])
    sigma, dof = descriptor_scatter(ref_ids, m.descriptor)
    res: dict[str, Any] = {"sigma_d": sigma, "sigma_dof": dof,
                           "scatter": scatter_by_range(ref_ids, m.descriptor, m.range),
                           "range_on_radius": range_on_radius(ref, log), "runs": []}  # fmt: skip
    print(f"sigma_d {sigma:.4f} m; range on radius {res['range_on_radius']['all']}", flush=True)
    write_result(path, markdown(header, res), {**header, **res})
    for method in args.methods:
        for cue in (None, sigma):
            if method == "isam2" and cue is None:
                est, cpu = ref, ref_cpu
            else:
                est, cpu = run(method, log, cue, not args.veto)
            form = ", acceptance test only" if args.veto else ""
            label = "none" if cue is None else f"diameter, σ_d {cue:.4f} m{form}"
            row = summary(method, label, est, log, cpu, None if est is ref else ref_ids)
            res["runs"].append(row)
            print(row, flush=True)
            write_result(path, markdown(header, res), {**header, **res})


if __name__ == "__main__":
    main()
