"""Real-world runs with unknown data association: Victoria Park and the Sydney Car Park.

For each dataset: dead reckoning, iSAM2 with the online association front end (with the pruning counter as configured and the
other way round, both reported)
(:mod:`slamkit.smoothing.frontend`, nearest neighbour on joint marginals) and batch SAM on the
front end's ids. Trajectory error against GPS after SE(2) alignment (and unaligned); on the Car
Park also the map error against the 15 surveyed beacons (after the trajectory's alignment).

Noise: the loaders' hand-chosen defaults (Victoria σ_v 0.5 m/s, σ_α 0.05 rad, σ_r 1 m,
σ_b 3°), nothing fitted to the GPS of the evaluation run. The smoother's own choices (decimation,
the 1 mm odometry floor, the association range, pruning off on both) are fixed below before
the run and written into the output; the pruning switch was decided on the first 300 s of
Victoria (measured: with Montemerlo's counter 447 of 478 landmarks were pruned — the tree
detector misses trunks that are in range, so "predicted visible, not seen" is not evidence of a
spurious landmark there — 1.41 m RMSE on that prefix without pruning, 3.27 m with it); that
prefix choice looked at its GPS error, which is stated here as a limitation.

GPS: the loader drops physically impossible fixes (``slamkit.datasets.victoria.gps_jumps``: one
Victoria fix, t = 1223.284 s, 141 m off; none on the Car Park); ``*_raw`` columns score the same
estimate against the raw GPS (``gps_outliers="keep"``).

Run: ``/work/venv/bin/python benchmarks/bench_realworld.py [--quick] [--tag TAG]
[--steering-offset laser|RAD]`` (``--quick``: the first 300 s of Victoria; ``--steering-offset``:
the Victoria loader's ``steering_offset``, default 0 = raw data). Writes ``benchmarks/results/realworld-<date>[-TAG][-quick].md/json``.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.datasets as ds
from slamkit.association import score_association
from slamkit.evaluation import evaluate, map_errors, match_landmarks_by_distance
from slamkit.experiments.runner import head_seconds
from slamkit.filtering.dead_reckoning import dead_reckoning
from slamkit.geometry import SE2Alignment
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
from slamkit.types import Log, Truth

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import revision  # the benchmarks import it from here too

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SLAMKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
OUT = ROOT / "benchmarks" / "results"
DATE = _dt.date.today().isoformat()


def raw_truth(name: str) -> Truth | None:
    """The raw GPS of ``name`` (Victoria: ``gps_outliers="keep"``); None where nothing is dropped."""
    if name != "victoria-park":
        return None
    from slamkit.datasets.acfr import VICTORIA_FILES
    from slamkit.datasets.victoria import load_victoria_preprocessed

    files = [DATA / f for f in VICTORIA_FILES]
    return load_victoria_preprocessed(*files, gps_outliers="keep").truth


RAW: dict[str, Truth | None] = {}


def victoria_log(steering: str = "0", laser_yaw: str = "0") -> Log:
    """``victoria-park`` with the loader's ``steering_offset`` and ``laser_yaw``: ``"laser"``
    (calibrated from the run's own detections, no GPS; ``laser_yaw="laser"`` jointly with the
    steering) or radians (``"0"``: the raw data). The Log keeps the name ``victoria-park``; its
    meta records what was used (``steering_offset_rad``, ``laser_yaw_rad``)."""
    from slamkit.datasets.acfr import VICTORIA_FILES
    from slamkit.datasets.victoria import load_victoria_preprocessed

    def value(text: str) -> float | str:
        return text if text == "laser" else float(text)

    return load_victoria_preprocessed(
        *[DATA / f for f in VICTORIA_FILES],
        name="victoria-park",
        steering_offset=value(steering),  # type: ignore[arg-type]  # checked by the loader
        laser_yaw=value(laser_yaw),  # type: ignore[arg-type]
    )


def steering_note(log: Log) -> str:
    """One sentence for a result file: which steering offset the Victoria Log carries."""
    src = log.meta.get("steering_offset", "none")
    yaw = log.meta.get("laser_yaw_rad")
    how_yaw = "calibrated jointly from the laser, no GPS" if log.meta.get("laser_yaw") == "laser" \
        else "given"  # fmt: skip
    extra = f" Every bearing + {yaw:+.4f} rad (laser yaw, {how_yaw})." if yaw else ""
    if src == "none":
        return "Victoria steering: raw readings (no offset)." + extra
    how = "calibrated from the run's own laser detections, no GPS" if src == "laser" else "given"
    return (
        f"Victoria steering: offset {log.meta['steering_offset_rad']:+.4f} rad added ({how})."
        + extra
    )


def raw_metrics(name: str, est: Any, log: Log) -> dict[str, Any]:
    """``ate_rmse_raw``/``ate_max_raw``: the estimate against the raw GPS (up to the log's end)."""
    if name not in RAW:
        RAW[name] = raw_truth(name)
    raw = RAW[name]
    if raw is None:
        return {}
    keep = raw.times <= log.times[-1]
    d = evaluate(est, Truth(raw.times[keep], raw.poses[keep], raw.landmarks)).to_dict()
    return {"ate_rmse_raw": d["ate_rmse"], "ate_max_raw": d["ate_max"]}


COMMON: dict[str, Any] = {
    "association": "nn",
    "covariances": "none",
    "decimation": "measurements",
    "odometry_floor_sigma": 1e-3,
}
CONFIGS: dict[str, dict[str, Any]] = {
    "victoria-park": {**COMMON, "decimate_every": 40, "assoc_max_range": 30.0,
                      "assoc_prune": False},
    "carpark": {**COMMON, "decimate_every": 40, "assoc_prune": False},
}  # fmt: skip
SAM_EXTRA = {"initial": "incremental", "initial_chunk": 400}


def sam_on_ids_config(name: str) -> SamConfig:
    """Batch SAM as ``run`` solves it, on ids held fixed (a front end's, ``with_associations``)."""
    cfg = SamConfig(**CONFIGS[name], **SAM_EXTRA)  # type: ignore[arg-type]
    return dataclasses.replace(cfg, association="known")


#: ``--steering-walk`` of the filter benchmarks (``bench_victoria_steering_walk.chosen_walk``)
STEERING_WALK_HELP = (
    "a control offset per particle (control_bias_sigmas = (0, SIGMA) [rad/√s], with TAU [s] "
    "Gauss-Markov): SIGMA or SIGMA,TAU, or a bench_victoria_steering_walk result, FILE.json "
    "(its random-walk choice) or FILE.json:markov (its Gauss-Markov choice)"
)


#: ``--descriptor-sigma`` of the filter benchmarks (:func:`descriptor_sigma`)
DESCRIPTOR_SIGMA_HELP = (
    "Victoria's ML filters also pair on the trunk diameter (assoc_descriptor_sigma): S [m], or a "
    "bench_victoria_descriptor result FILE.json (its sigma_d, the rule's choice)"
)


def descriptor_sigma(spec: str) -> float:
    """``--descriptor-sigma SPEC``: a σ in metres, or the ``sigma_d`` of a
    ``bench_victoria_descriptor`` result file."""
    if spec.endswith(".json"):
        return float(json.loads(Path(spec).read_text())["sigma_d"])
    return float(spec)


def offset_columns(params: dict[str, Any]) -> dict[str, float]:
    """The steering offset a filter's particles carried (``params["control_bias_mean"]``, the
    weighted mean per step), in mrad: at the end, its least and its largest; {} without one."""
    if "control_bias_mean" not in params:
        return {}
    b = 1e3 * np.asarray(params["control_bias_mean"])[:, 1]
    return {"offset_final_mrad": float(b[-1]), "offset_min_mrad": float(b.min()),
            "offset_max_mrad": float(b.max())}  # fmt: skip


def row(name: str, method: str, est: Any, log: Log, seconds: float) -> dict[str, Any]:
    d = evaluate(est, log).to_dict()
    out = {
        "dataset": name,
        "method": method,
        "ate_rmse": d["ate_rmse"],
        "ate_mean": d["ate_mean"],
        "ate_max": d["ate_max"],
        "ate_abs_rmse": d["ate_abs_rmse"],
        "map_mean": d["map_mean"],
        "map_n": d["map_n"],
        "landmarks": len(est.landmarks),
        "wall_s": seconds,
        **raw_metrics(name, est, log),
    }
    if log.truth is not None and log.truth.landmarks and est.landmarks:
        out.update(map_error(est, log, d))
    for k in ("landmarks_created", "landmarks_pruned", "rows_rejected", "num_pose_variables"):
        if k in est.params:
            out[k] = est.params[k]
    if log.truth is not None and log.truth.association is not None and "association_ids" in (
        est.params
    ):  # fmt: skip
        s = score_association(est.params["association_ids"], log.truth.association)
        out["association_accuracy"] = s.accuracy
    return out


def map_error(est: Any, log: Log, d: dict[str, Any]) -> dict[str, Any]:
    """Map error when the estimated ids are the front end's own: the estimated landmarks, moved by
    the trajectory's SE(2) alignment, matched one-to-one to the surveyed ones (Hungarian on the
    distances, :func:`slamkit.evaluation.match_landmarks_by_distance`, as ``evaluate`` pairs
    them where no row has a true id); mean distance of the matched pairs, and how many are
    matched within 5 m."""
    assert log.truth is not None
    T = SE2Alignment(d["align_theta"], (d["align_tx"], d["align_ty"]))
    relabel = match_landmarks_by_distance(est.landmarks, log.truth.landmarks, T)
    paired = {relabel[k]: v for k, v in est.landmarks.items() if k in relabel}
    dd = map_errors(paired, log.truth.landmarks, T).errors
    return {"map_mean": float(dd.mean()), "map_n": len(dd), "map_within_5m": int((dd < 5).sum())}


def run(name: str, log: Log, emit: Callable[[dict[str, Any]], None]) -> None:
    """Every row of ``name``, each handed to ``emit`` as soon as it is measured."""
    t0 = time.perf_counter()
    dr = dead_reckoning(log)
    emit(row(name, "dead-reckoning", dr, log, time.perf_counter() - t0))
    cfg = Isam2Config(**CONFIGS[name])
    for prune in (cfg.assoc_prune, not cfg.assoc_prune):
        t0 = time.perf_counter()
        est = isam2(log, dataclasses.replace(cfg, assoc_prune=prune))
        label = f"isam2 (nn, prune {'on' if prune else 'off'})"
        emit({**row(name, label, est, log, time.perf_counter() - t0),
              "failure": est.params.get("failure")})  # fmt: skip
    scfg = SamConfig(**CONFIGS[name], **SAM_EXTRA)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    try:
        s = sam(log, scfg)
        emit(row(name, "sam (nn ids from the iSAM2 front end)", s, log, time.perf_counter() - t0))
    except Exception as exc:  # reported, not hidden
        emit({"dataset": name, "method": "sam", "failure": str(exc)})


def md_table(cols: list[str], rows: list[dict[str, Any]], digits: int = 3) -> list[str]:
    """Markdown table lines: a header of ``cols``, then one line per row (floats to ``digits``
    places, a missing cell as "–")."""
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = (f"{r[c]:.{digits}f}" if isinstance(r.get(c), float) else str(r.get(c, "–"))
                 for c in cols)  # fmt: skip
        out.append("| " + " | ".join(cells) + " |")
    return out


def fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def main() -> None:
    quick = "--quick" in sys.argv
    tag = sys.argv[sys.argv.index("--tag") + 1] if "--tag" in sys.argv else ""
    steer = sys.argv[sys.argv.index("--steering-offset") + 1] if (
        "--steering-offset" in sys.argv) else "0"  # fmt: skip
    logs = {
        "carpark": ds.load("carpark", data_dir=DATA),
        "victoria-park": victoria_log(steer),
    }
    NOTE.append(steering_note(logs["victoria-park"]))
    if quick:
        logs["victoria-park"] = head_seconds(logs["victoria-park"], 300.0)
    rows: list[dict[str, Any]] = []

    def emit(r: dict[str, Any]) -> None:
        rows.append(r)
        write(rows, quick, tag)  # after every row: a partial table survives a kill

    for name, log in logs.items():
        run(name, log, emit)
    print((OUT / f"realworld-{DATE}{suffix(quick, tag)}.md").read_text())


NOTE: list[str] = []


def suffix(quick: bool, tag: str) -> str:
    return (f"-{tag}" if tag else "") + ("-quick" if quick else "")


def write(rows: list[dict[str, Any]], quick: bool, tag: str) -> None:
    cols = ["dataset", "method", "ate_rmse", "ate_mean", "ate_max", "ate_abs_rmse", "ate_rmse_raw",
            "ate_max_raw", "map_mean",
            "map_n", "map_within_5m", "landmarks", "landmarks_created", "landmarks_pruned", "rows_rejected",
            "num_pose_variables", "wall_s", "failure"]  # fmt: skip
    cmd = "/work/venv/bin/python benchmarks/bench_realworld.py " + " ".join(sys.argv[1:])
    lines = [
        f"# Real-world runs with unknown association ({DATE})",
        "",
        f"Command: `{cmd}`; run at {_dt.datetime.now().isoformat(timespec='seconds')} at code "
        f"revision {revision()} on the shared 2-core machine (wall times under load from other "
        "sessions). " + " ".join(NOTE),
        "",
        "ATE after SE(2) alignment onto GPS without its impossible fixes (`ate_*`), unaligned "
        "(`ate_abs_rmse`), aligned onto the raw GPS (`*_raw`); map error "
        "against the 15 surveyed beacons (Car Park only; estimated landmarks matched one-to-one to the surveyed ones after the trajectory's alignment, Hungarian on distance). Seed 000 Table 3 (Victoria, 30 "
        "particles): FastSLAM 6.523 m, UFastSLAM 4.418 m, Hf SLAM 2.712 m; no smoother row.",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    cfgs = {n: {"isam2": c, "sam": {**c, **SAM_EXTRA}} for n, c in CONFIGS.items()}
    lines += ["", "Configs:", "", "```json", json.dumps(cfgs, indent=1), "```", ""]
    lines += [(__doc__ or "").split("Run:")[0].strip(), ""]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"realworld-{DATE}{suffix(quick, tag)}.md").write_text("\n".join(lines))
    (OUT / f"realworld-{DATE}{suffix(quick, tag)}.json").write_text(
        json.dumps({"command": cmd, "date": DATE, "configs": cfgs, "rows": rows}, indent=1)
    )


if __name__ == "__main__":
    main()
