"""The ``slamkit`` command.

``slamkit datasets``             what data there is, and whether it is here
``slamkit methods``              the estimators and their options
``slamkit show NAME``            a dataset's summary and a picture of its truth and dead reckoning
``slamkit convert SOURCE PATH... -o OUT.npz``   a recorded dataset (e.g. cmu: a Djugash .mat) to a Log
``slamkit run METHOD --dataset NAME``     run an estimator; writes the Estimate and its metrics
``slamkit evaluate ESTIMATE --dataset NAME``  score a saved Estimate against a dataset's truth
``slamkit compare --dataset NAME``  every applicable method × seeded runs: table, CSV, JSON, figures
``slamkit noise-fit --dataset NAME``  truth-free σ multipliers of Q and R from the batch graph

Errors a user can cause print one line (``slamkit: error: ...``) and exit with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from slamkit import __version__
from slamkit.errors import SlamkitError
from slamkit.experiments.calibration import RangeCalibration, calibrated_options, range_calibration
from slamkit.experiments.methods import (
    describe_associations,
    get_method,
    smoother_graph_options,
    unknown_association_options,
)
from slamkit.progress import reporting
from slamkit.types import Estimate, Log

if TYPE_CHECKING:
    from slamkit.evaluation import Metrics

__all__ = ["main"]


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


def _dataset_options(args: argparse.Namespace) -> dict[str, str]:
    from slamkit.datasets.registry import parse_options

    return parse_options(getattr(args, "dataset_option", None))


def _load(args: argparse.Namespace) -> Log:
    from slamkit.datasets import load

    return load(args.dataset, data_dir=args.data_dir, seed=args.seed,
                options=_dataset_options(args))  # fmt: skip


def summarise_log(log: Log) -> dict[str, Any]:
    """The facts ``slamkit show`` prints about a Log."""
    m = log.measurements
    out: dict[str, Any] = {
        "name": log.name,
        "poses": log.num_poses,
        "duration_s": float(log.times[-1] - log.times[0]),
        "motion": log.motion.kind,
        "measurements": len(m),
        "range_only": log.range_only,
        "landmarks_observed": len(m.landmark_ids),
        "unknown_association": int((m.landmark_id < 0).sum()),
    }
    if log.truth is not None:
        known = log.truth.known
        xy = log.truth.poses[known, :2]
        out["truth_rows"] = len(log.truth.times)
        out["truth_landmarks"] = len(log.truth.landmarks)
        out["truth_path_length_m"] = (
            float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0
        )
    return out


# ---------------------------------------------------------------------------- subcommands


def cmd_datasets(args: argparse.Namespace) -> int:
    from slamkit.datasets import list_datasets

    rows = [
        [d.name, d.kind, d.size, d.source, "yes" if d.available(args.data_dir) else "no"]
        for d in list_datasets()
    ]
    print(_table(rows, ["name", "kind", "size", "source", "available"]))
    with_options = [d for d in list_datasets() if d.options]
    if with_options:
        print("\ndataset options (--dataset-option KEY=VALUE):")
        for d in with_options:
            for key, what in d.options.items():
                print(f"  {d.name} {key}: {what}")
    return 0


def cmd_methods(args: argparse.Namespace) -> int:
    from slamkit.experiments.methods import list_methods

    rows = []
    for m in list_methods():
        opts = ", ".join(f"{f.name}={f.default!r}" for f in dataclasses.fields(m.config_type))
        rows.append([m.name, m.family, m.description, opts or "-"])
    print(_table(rows, ["name", "family", "description", "options (--set key=value)"]))
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

    if args.name and args.dataset and args.name != args.dataset:
        raise SlamkitError(f"show: two datasets named, {args.name!r} and {args.dataset!r}")
    args.dataset = args.name or args.dataset
    if not args.dataset:
        raise SlamkitError(
            "show: name a dataset (`slamkit show NAME`; `slamkit datasets` lists them)"
        )
    log = _load(args)
    for key, value in summarise_log(log).items():
        print(f"{key:>22}: {value:.3f}" if isinstance(value, float) else f"{key:>22}: {value}")
    for key, value in log.meta.items():
        print(f"{'meta.' + key:>22}: {value}")
    out = Path(args.out) if args.out else Path(f"{log.name}.png")
    dr = dead_reckoning(log, DeadReckoningConfig(covariance=False))
    from slamkit import plotting

    plotting.save_dataset_overview(log, dr, out)
    print(f"{'figure':>22}: {out}")
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from slamkit.datasets.converters import CONVERTERS

    conv = CONVERTERS[args.source]
    if len(args.paths) != len(conv.inputs):
        raise SlamkitError(
            f"convert {conv.name} takes {len(conv.inputs)} input(s): {' '.join(conv.inputs)}"
        )
    log = conv.run([Path(p) for p in args.paths], args.name)
    written = log.save(args.output)
    s = summarise_log(log)
    print(
        f"wrote {written}: {s['poses']} poses, {s['measurements']} measurements, "
        f"{s['landmarks_observed']} landmarks observed"
    )
    return 0


def _parse_sets(pairs: Sequence[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SlamkitError(f"--set expects key=value, got {pair!r}")
        out[key.strip().replace("-", "_")] = value.strip()
    return out


def _evaluate(
    est: Estimate, log: Log, alignment: str = "se2", poses: str = "poses"
) -> dict[str, Any] | None:
    """Metrics of ``est`` against ``log``'s truth (None when the log has no truth)."""
    record = _record(est, log, alignment, poses)
    return None if record is None else record.to_dict()


def _record(
    est: Estimate, log: Log, alignment: str = "se2", poses: str = "poses"
) -> Metrics | None:
    """The evaluator's record of ``est`` against ``log``'s truth, with its per-row series (None
    when the log has no truth)."""
    if log.truth is None:
        return None
    from slamkit.evaluation import evaluate

    return evaluate(est, log, alignment, poses=poses, dataset=log.name)  # type: ignore[arg-type]


def _trajectory_figure(est: Estimate, log: Log, record: Metrics | None, path: Path) -> Path:
    """``run``'s picture: the estimate and its map over the truth after the evaluator's
    alignment, or in its own frame when the log has no truth."""
    from slamkit import plotting

    if record is None:
        return plotting.save_figure(
            plotting.plot_estimates([est], title=f"{log.name}: {est.method} (no truth)"), path
        )
    fig = plotting.plot_trajectories(record, labels=[est.method])
    return plotting.save_figure(fig, path)


def _calibration(args: argparse.Namespace, evaluated: Log) -> RangeCalibration:
    from slamkit.datasets import load

    calibration = load(args.calibrate_on, data_dir=args.data_dir, seed=args.seed)
    return range_calibration(calibration, evaluated)


class _StageBars:
    """A progress bar on stderr for each stage an estimator reports (:mod:`slamkit.progress`):
    a new bar when the stage changes or starts again (iSAM2 redone by QR)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bar: Any = None
        self.stage = ""

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None or stage != self.stage or done <= self.bar.n:
            from tqdm import tqdm

            self.close()
            self.bar = tqdm(total=total, desc=stage, unit="step", mininterval=0.5, disable=None)
            self.stage = stage
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> _StageBars:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def cmd_run(args: argparse.Namespace) -> int:
    from slamkit.datasets.io import write_tum
    from slamkit.experiments.methods import make_config

    info = get_method(args.method)
    options = _parse_sets(args.set or [])
    if args.particles is not None:
        options["particles"] = str(args.particles)
    if args.association is not None:
        options["association"] = args.association
    if args.no_ifls:
        options["ifls"] = "false"
    if args.no_cso:
        options["cso"] = "false"
    make_config(info, options)  # reject bad options before loading data
    log = _load(args)
    by_method, chosen = unknown_association_options(log, [info.name], {info.name: options})
    if by_method.get(info.name, {}) != options:  # an association, or the dataset's settings
        print(describe_associations(log, chosen, {info.name: options}, by_method))
        options = by_method[info.name]
    if args.calibrate_on:
        cal = _calibration(args, log)
        calibrated, took = calibrated_options(cal, [info.name], {info.name: options})
        if not took:
            raise SlamkitError(f"--calibrate-on: {info.name} has no range_scale option to take it")
        options = calibrated[info.name]
        print(cal.describe())
    out = Path(args.out) if args.out else Path("runs") / f"{log.name}-{info.name}"
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"running {info.name} on {log.name} ({log.num_poses} poses, {len(log.measurements)} measurements)"
    )
    from slamkit.experiments.methods import run_method

    t0 = time.perf_counter()
    with _StageBars(enabled=not args.no_progress) as bars, reporting(bars):
        est = run_method(info.name, log, seed=args.seed, options=options)
    wall = time.perf_counter() - t0
    est.save(out / "estimate.npz")
    write_tum(out / "trajectory.tum", est.times, est.poses)
    config = {"method": info.name, "dataset": log.name, "dataset_options": _dataset_options(args),
              "seed": args.seed, "params": dict(est.params),
              "wall_s": wall, "slamkit": __version__}  # fmt: skip
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    failure = est.params.get("failure")
    if failure:  # the estimate up to a numerical failure: kept for a look, not scored
        raise SlamkitError(
            f"{info.name} failed: {failure}; the estimate up to the failure (dead reckoning "
            f"after it) is in {out}, not scored"
        )
    if est.params.get("cholesky_failure"):  # iSAM2's factorization="auto"
        print(f"note: {est.params['cholesky_failure']}; the run was redone by QR "
              f"(factorization=auto; --set factorization=qr skips the Cholesky attempt)")  # fmt: skip
    if est.params.get("front_end_cholesky_failure"):  # SAM's association front end
        print(f"note: {est.params['front_end_cholesky_failure']}; the association front end "
              f"(iSAM2) was redone by QR")  # fmt: skip
    if est.params.get("start_warning"):  # SAM stuck above its front end's solution
        print(f"warning: {est.params['start_warning']}")
    if est.params.get("marginals_factorization") == "qr":
        print("note: the marginal covariances were computed by QR (Cholesky could not factor)")
    print(f"wall time {wall:.2f} s; wrote {out / 'estimate.npz'}, {out / 'trajectory.tum'}")
    record = _record(est, log, args.alignment)
    figure = _trajectory_figure(est, log, record, out / "trajectory.png")
    if record is None:
        print(f"{log.name} has no truth: no metrics written; the estimate is drawn in {figure}")
    else:
        metrics = record.to_dict()
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        _print_metrics(metrics)
        print(f"wrote {out / 'metrics.json'}, {figure}")
    return 0


def _print_metrics(metrics: dict[str, Any]) -> None:
    reasons = metrics.get("reasons") or {}
    for key in ("ate_mean", "ate_rmse", "ate_p90", "ate_abs_mean", "rel_trans_mean", "rel_rot_mean",
                "map_mean", "nees_mean", "ci_mean", "runtime_s"):  # fmt: skip
        value = metrics.get(key)
        if value is None:
            text = f"- ({reasons.get(key, 'not computed')})"
        else:
            text = f"{value:.4f}" if isinstance(value, float) else str(value)
            if key == "map_mean" and metrics.get("map_matching") == "distance":
                text += " (paired with the true landmarks by distance: no row has a true id)"
        print(f"{key:>16}: {text}")


def cmd_evaluate(args: argparse.Namespace) -> int:
    est = Estimate.load(args.estimate)
    log = _load(args)
    if log.truth is None:
        raise SlamkitError(f"dataset {log.name!r} has no truth to evaluate against")
    metrics = _evaluate(est, log, args.alignment, args.poses)
    assert metrics is not None
    _print_metrics(metrics)
    if args.out:
        Path(args.out).write_text(json.dumps(metrics, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


def _compare_options(
    pairs: Sequence[str], particles: int | None, methods: Sequence[str]
) -> dict[str, dict[str, str]]:
    """``--set METHOD.KEY=VALUE`` for one method, ``--set KEY=VALUE`` for every method that has
    the option (at least one must), ``--particles`` for every method with a ``particles`` option."""
    fields = {m: {f.name for f in dataclasses.fields(get_method(m).config_type)} for m in methods}
    out: dict[str, dict[str, str]] = {}
    for key, value in _parse_sets(pairs).items():
        method, dot, opt = key.rpartition(".")
        if dot:
            method = method.replace("_", "-")
            if method not in fields:
                raise SlamkitError(f"--set {key}: {method!r} is not among the methods compared")
            out.setdefault(method, {})[opt] = value
            continue
        having = [m for m in methods if key in fields[m]]
        if not having:
            raise SlamkitError(f"--set {key}: none of the methods compared has this option")
        for m in having:
            out.setdefault(m, {})[key] = value
    if particles is not None:
        for m in methods:
            if "particles" in fields[m]:
                out.setdefault(m, {})["particles"] = str(particles)
    return out


def cmd_compare(args: argparse.Namespace) -> int:
    from slamkit.experiments.compare import (
        CompareConfig,
        default_workers,
        load_first_log,
        resolve_methods,
        run_compare,
        summary_table,
    )
    from slamkit.experiments.runner import Backend, import_modules

    import_modules(args.imports or [])
    backend: Backend = "dask" if args.scheduler else args.backend
    names = [m.strip() for m in (args.methods or "").split(",") if m.strip()]
    base = CompareConfig(
        dataset=args.dataset, methods=tuple(names) or None,
        runs=args.runs, seed=args.seed, data_dir=args.data_dir, alignment=args.alignment,
        steps=args.steps, backend=backend, workers=args.workers or default_workers(),
        scheduler=args.scheduler, keep_estimates=args.keep_estimates,
        retry_failed=args.retry_failed, imports=tuple(args.imports or ()),
        figures=not args.no_figures, dataset_options=_dataset_options(args),
    )  # fmt: skip
    log = load_first_log(base)
    methods = resolve_methods(base, log)
    options = _compare_options(args.set or [], args.particles, methods)
    filled, chosen = unknown_association_options(log, methods, options)
    if filled != options:  # an association, or the dataset's settings
        print(describe_associations(log, chosen, options, filled), flush=True)
    options = filled
    if args.calibrate_on:
        cal = _calibration(args, log)
        options, took = calibrated_options(cal, methods, options)
        print(f"{cal.describe()}; taken by {', '.join(took) or 'no method'}", flush=True)
    cfg = dataclasses.replace(base, methods=tuple(methods), options=options)
    out = Path(args.out) if args.out else Path("runs") / f"compare-{log.name}"
    where = args.scheduler or (f"{cfg.workers} worker(s)" if backend == "local" else
                               f"a local Dask cluster of {cfg.workers} worker(s)")  # fmt: skip
    print(f"comparing {', '.join(methods)} on {log.name} ({log.num_poses} poses, "
          f"{len(log.measurements)} measurements), {cfg.runs} run(s), seed {cfg.seed}, on {where}",
          flush=True)  # fmt: skip
    t0 = time.perf_counter()
    res = run_compare(cfg, out, progress=not args.no_progress)
    wall = time.perf_counter() - t0
    print(summary_table(res.summary))
    print(f"\n{len(res.executed)} run(s) executed, {res.skipped} already in {out}; {wall:.1f} s")
    print(f"wrote {out / 'results.csv'}, {out / 'summary.json'}"
          + (f", {len(res.figures)} figures in {out / 'figures'}" if res.figures else ""))  # fmt: skip
    return 0


#: |lag-one correlation| of the measurement residuals above which the fit's white-noise model is
#: flagged (white errors give ≈ 0 or slightly negative; Victoria's trunks +0.35, Plaza −0.04)
LAG_ONE_WARN = 0.2
#: share of measurement rows beyond χ²(0.999) at the fitted scale above which heavy tails are
#: flagged (Gaussian errors: ≤ 0.1 %; Victoria's trunks 2.7 % at the fitted R)
TAIL_WARN = 0.01


def _descriptor_scatter(log: Log) -> tuple[float, int] | None:
    """The pooled within-landmark SD of the Log's descriptors on its ids
    (:func:`slamkit.association.descriptor_scatter`), or None when it has none to pool."""
    from slamkit.association import descriptor_scatter
    from slamkit.errors import EvaluationError

    m = log.measurements
    if m.descriptor is None:
        return None
    try:
        return descriptor_scatter(m.landmark_id, m.descriptor)
    except EvaluationError:
        return None


def cmd_noise_fit(args: argparse.Namespace) -> int:
    from slamkit.experiments.methods import make_config
    from slamkit.smoothing.frontend import associations, with_associations
    from slamkit.smoothing.noise_fit import NoiseFitStep, fit_noise_scales

    options = {"covariances": "none", **_parse_sets(args.set or []), "association": "known"}
    config = make_config(get_method("sam"), options)  # reject bad options before loading data
    log = _load(args)
    graph = {k: v for k, v in smoother_graph_options(log).items() if k not in options}
    if graph:  # the graph `run` gives the smoothers here, so the scales fit the runs they are for
        shown = ", ".join(f"{k}={v}" for k, v in graph.items())
        print(f"{log.name}: the dataset's settings {shown} (override with --set KEY=...)")
        options = {**graph, **options}
        config = make_config(get_method("sam"), options)
    front = Estimate.load(args.ids) if args.ids else None
    if front is not None:
        ids = associations(front)
        if len(ids) != len(log.measurements) or len(front.poses) != log.num_poses:
            raise SlamkitError(
                f"--ids {args.ids}: {len(ids)} per-row ids and {len(front.poses)} poses for "
                f"{len(log.measurements)} measurements and {log.num_poses} poses of {log.name}: "
                "not an estimate of this dataset"
            )
        log = with_associations(log, ids)
    if not (log.measurements.landmark_id >= 0).any():
        raise SlamkitError(
            f"{log.name} has no landmark ids: fit on the ids a front end found, e.g. "
            f"`slamkit run isam2 --dataset {args.dataset} --association nn` then "
            f"--ids runs/{log.name}-isam2/estimate.npz"
        )
    start = f", from the estimate of {args.ids}" if front is not None else ""
    print(f"fitting the noise of {log.name} ({log.num_poses} poses, "
          f"{int((log.measurements.landmark_id >= 0).sum())} associated measurements{start})",
          flush=True)  # fmt: skip
    head = ["solve", "control_scale", "meas_scale", "s2_odometry", "s2_measurement",
            "r_odometry", "r_measurement"]  # fmt: skip
    passes = config.pass_offset_sigma > 0  # the third group: per-pass landmark offsets
    if passes:
        head += ["pass_offset_sigma", "s2_pass", "r_pass"]
    print("  ".join(head), flush=True)

    solves = itertools.count(1)

    def show(step: NoiseFitStep) -> None:
        cells = [next(solves), step.control_scale, step.meas_scale,
                 step.variance_factor("odometry"), step.variance_factor("measurement"),
                 step.redundancy["odometry"], step.redundancy["measurement"]]  # fmt: skip
        if passes:
            cells += [step.pass_offset_sigma, step.variance_factor("pass"), step.redundancy["pass"]]
        print("  ".join(f"{c:.4g}".ljust(len(h)) for c, h in zip(cells, head, strict=True)),
              flush=True)  # fmt: skip

    t0 = time.perf_counter()
    fit = fit_noise_scales(log, config, rng=np.random.default_rng(args.seed or 0),
                           max_iterations=args.max_iterations, probes=args.probes,
                           start=front, progress=show)  # fmt: skip
    wall = time.perf_counter() - t0
    state = "converged" if fit.converged else f"NOT converged in {args.max_iterations} solves"
    print(f"\n{state}: control_scale={fit.control_scale:.4g} meas_scale={fit.meas_scale:.4g} "
          f"(σ multipliers of the Log's Q and R; {wall:.1f} s)")  # fmt: skip
    if passes:
        print(f"pass_offset_sigma={fit.pass_offset_sigma:.4g} m: a landmark's offset from pass to "
              f"pass (passes split at gaps > {config.pass_gap:g} s); meas_scale is then the "
              "scatter within a pass")  # fmt: skip
    lag = fit.steps[-1].lag_one.get("measurement")
    if lag is not None:
        print(f"lag-one correlation of the measurement residuals: {lag:+.3f}")
        if abs(lag) > LAG_ONE_WARN:
            print(f"warning: |lag-one| > {LAG_ONE_WARN}: the errors persist from one observation "
                  "to the next, which the fit's white-noise model does not describe; the scales "
                  "are then not the noise that scores best (docs/design.md, 'Noise levels the "
                  "data choose')")  # fmt: skip
    tail = fit.steps[-1].tail.get("measurement")
    if tail is not None:
        print(f"measurement rows beyond the χ²(0.999) gate: {100 * tail:.2f} % (Gaussian ≤ 0.1 %)")
        if tail > TAIL_WARN:
            print(f"warning: more than {100 * TAIL_WARN:g} %: the errors have heavier tails than "
                  "the fit's Gaussian model; an association gate at the fitted R "
                  "(assoc_accept_scale) would reject about that share of the right pairings")  # fmt: skip
    use = " ".join(f"--set {k}={v:.4g}" for k, v in fit.as_options().items())
    print(f"use: {use}" + (f" --set pass_gap={config.pass_gap:g}" if passes else ""))
    scatter = _descriptor_scatter(log)
    if scatter is not None:
        what = log.meta.get("descriptor", "the measured descriptor")
        print(f"{what}: pooled within-landmark SD {scatter[0]:.4g} ({scatter[1]} dof) on these "
              f"ids; to pair on it too: --set assoc_descriptor_sigma={scatter[0]:.4g}")  # fmt: skip
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        record = {"dataset": log.name, "dataset_options": _dataset_options(args),
                  "options": options, "ids": args.ids, "wall_s": wall, "slamkit": __version__,
                  **fit.to_dict(),
                  "descriptor_sigma": None if scatter is None else scatter[0]}  # fmt: skip
        out.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {out}")
    return 0


# ---------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="slamkit", description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"slamkit {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def dataset_option_arg(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--dataset-option", action="append", metavar="KEY=VALUE",
                        help="a dataset loader option (repeatable; `slamkit datasets` lists them)")  # fmt: skip

    def data_args(sp: argparse.ArgumentParser, dataset: bool = True) -> None:
        if dataset:
            sp.add_argument("--dataset", required=True, help="a name from `slamkit datasets`")
        sp.add_argument(
            "--data-dir", default=None, help="folder with data files (else $SLAMKIT_DATA)"
        )
        dataset_option_arg(sp)
        sp.add_argument("--seed", type=int, default=None, help="seed of a simulated run / a method")

    def alignment_arg(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--alignment", choices=["se2", "first", "none"], default="se2",
                        help="how the estimate is aligned to the truth for ate_* and map_*")  # fmt: skip

    sp = sub.add_parser("datasets", help="list datasets and whether they are available")
    sp.add_argument("--data-dir", default=None)
    sp.set_defaults(func=cmd_datasets)

    sp = sub.add_parser("methods", help="list estimators and their options")
    sp.set_defaults(func=cmd_methods)

    sp = sub.add_parser("show", help="summary and a PNG of truth and dead reckoning")
    sp.add_argument("name", metavar="NAME", nargs="?", help="a name from `slamkit datasets`")
    sp.add_argument("--dataset", default=None, help="the same, as `run` and `compare` take it")
    data_args(sp, dataset=False)
    sp.add_argument("--out", default=None, help="PNG to write (default NAME.png)")
    sp.set_defaults(func=cmd_show)

    from slamkit.datasets.converters import CONVERTERS

    sp = sub.add_parser(
        "convert",
        help="convert a recorded dataset to a Log .npz",
        epilog="sources: "
        + "; ".join(f"{c.name} {' '.join(c.inputs)}: {c.description}" for c in CONVERTERS.values()),
    )
    sp.add_argument("source", choices=sorted(CONVERTERS), help="the kind of input")
    sp.add_argument("paths", nargs="+", metavar="PATH", help="input file(s), in the order listed")
    sp.add_argument("-o", "--output", required=True, help="output .npz")
    sp.add_argument("--name", default=None, help="name of the Log (default: from the input)")
    sp.set_defaults(func=cmd_convert)

    sp = sub.add_parser("run", help="run an estimator on a dataset")
    sp.add_argument("method", help="a name from `slamkit methods`")
    data_args(sp)
    sp.add_argument("--out", default=None, help="output folder (default runs/DATASET-METHOD)")
    sp.add_argument("--particles", type=int, default=None, help="particle count (particle filters)")
    sp.add_argument("--calibrate-on", metavar="DATASET", default=None,
                    help="fit the range model (scale, sigma) on this other run's truth and give it to every "
         "method with a range_scale option (never the run being scored)")  # fmt: skip
    sp.add_argument(
        "--association",
        choices=["known", "nn", "jcbb", "ml"],
        default=None,
        help="data association, where the method has the option (default: the method's)",
    )
    sp.add_argument("--no-ifls", action="store_true", help="hfslam: no fuzzy noise adaptation")
    sp.add_argument("--no-cso", action="store_true", help="hfslam: no cuckoo search")
    sp.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="a method option (repeatable)"
    )
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    alignment_arg(sp)
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("evaluate", help="score a saved estimate against a dataset's truth")
    sp.add_argument("estimate", help="estimate.npz written by `slamkit run`")
    data_args(sp)
    sp.add_argument("--out", default=None, help="write the metrics as JSON here")
    alignment_arg(sp)
    sp.add_argument("--poses", choices=["poses", "online"], default="poses",
                    help="score the final (smoothed) poses or the online ones")  # fmt: skip
    sp.set_defaults(func=cmd_evaluate)

    sp = sub.add_parser(
        "compare", help="run many methods × seeded runs on one dataset; table, CSV, figures"
    )
    sp.add_argument("--dataset", required=True, help="a name from `slamkit datasets`")
    sp.add_argument("--data-dir", default=None, help="folder with data files (else $SLAMKIT_DATA)")
    dataset_option_arg(sp)
    sp.add_argument("--methods", default=None,
                    help="comma-separated names (default: every method that applies)")  # fmt: skip
    sp.add_argument("--runs", type=int, default=1, help="Monte Carlo runs per method")
    sp.add_argument("--seed", type=int, default=0,
                    help="base seed; run i of method m is seeded from (seed, m, i)")  # fmt: skip
    sp.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: CPU count; 1 = in this process)")  # fmt: skip
    sp.add_argument("--backend", choices=["local", "dask"], default="local",
                    help="local process pool, or Dask (a LocalCluster on 127.0.0.1 of --workers "
                    "workers unless --scheduler is given)")  # fmt: skip
    sp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a Dask scheduler, e.g. tcp://10.0.0.5:8786 (implies --backend dask)")  # fmt: skip
    sp.add_argument("--out", default=None, help="output folder (default runs/compare-DATASET); "
                    "rerunning into it resumes the sweep")  # fmt: skip
    sp.add_argument("--set", action="append", metavar="[METHOD.]KEY=VALUE",
                    help="a method option, for one method or every method having it (repeatable)")  # fmt: skip
    sp.add_argument("--calibrate-on", metavar="DATASET", default=None,
                    help="fit the range model (scale, sigma) on this other run's truth and give it to every "
         "method with a range_scale option (never the run being scored)")  # fmt: skip
    sp.add_argument("--particles", type=int, default=None,
                    help="particle count of every particle filter")  # fmt: skip
    sp.add_argument("--steps", type=int, default=None, help="use only the first N steps")
    sp.add_argument("--keep-estimates", choices=["all", "first", "none"], default="all",
                    help="which runs' estimates to store (figures and ANEES need them)")  # fmt: skip
    sp.add_argument("--retry-failed", action="store_true", help="rerun runs recorded as failed")
    sp.add_argument("--no-figures", action="store_true", help="skip the figures")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument("--import", dest="imports", action="append", metavar="MODULE",
                    help="import MODULE first, here and on every worker (extra methods)")  # fmt: skip
    alignment_arg(sp)
    sp.set_defaults(func=cmd_compare)

    sp = sub.add_parser(
        "noise-fit", help="truth-free σ multipliers of Q and R (variance components, batch SAM)"
    )
    data_args(sp)
    sp.add_argument("--ids", default=None, metavar="ESTIMATE",
                    help="estimate.npz of a front end (e.g. `slamkit run isam2 --association nn`) "
                    "whose per-row ids to fit on, for data without landmark ids; the first "
                    "solve starts from its estimate")  # fmt: skip
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="a sam option (repeatable), e.g. the starting control_scale")  # fmt: skip
    sp.add_argument("--max-iterations", type=int, default=20, help="solves at most")
    sp.add_argument("--probes", type=int, default=100,
                    help="Hutchinson probes when the graph is too large for exact traces")  # fmt: skip
    sp.add_argument("--out", default=None, help="write the fit (every solve) as JSON here")
    sp.set_defaults(func=cmd_noise_fit)
    return p


def _terminated(signum: int, frame: object) -> None:
    # SIGTERM unwinds like Ctrl-C, so a sweep stops its workers and keeps what it stored
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if in_main_thread else None
    try:
        return int(args.func(args))
    except SlamkitError as exc:
        print(f"slamkit: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("slamkit: interrupted; finished runs are kept (rerun to resume)", file=sys.stderr)
        return 130
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
