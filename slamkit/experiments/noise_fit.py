"""``slamkit noise-fit``: the truth-free σ multipliers of a dataset's Q and R, and what they mean.

:func:`fit_dataset_noise` runs :func:`slamkit.smoothing.noise_fit.fit_noise_scales` on the graph
the dataset's runs are made on (the dataset's settings for its smoothers,
:func:`~slamkit.experiments.methods.smoother_graph_options`), on the Log's ids or on those a front
end found (``ids``, an estimate whose per-row ids are taken and from which the first solve
starts), and reads the result: the options to pass on, and two warnings where the data break the
fit's model — residuals correlated from one observation to the next (:data:`LAG_ONE_WARN`), and
more rows beyond the χ² gate than Gaussian errors give (:data:`TAIL_WARN`) — plus the descriptor's
within-landmark scatter on those ids where the Log measures one.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from slamkit.errors import EvaluationError, SlamkitError
from slamkit.experiments.methods import get_method, make_config, smoother_graph_options
from slamkit.types import Estimate, Log

if TYPE_CHECKING:
    from slamkit.smoothing.noise_fit import NoiseFit, NoiseFitStep

__all__ = [
    "LAG_ONE_WARN",
    "TAIL_WARN",
    "DatasetNoiseFit",
    "descriptor_scatter_of",
    "fit_dataset_noise",
    "interpret",
    "noise_fit_config",
]

#: |lag-one correlation| of the measurement residuals above which the fit's white-noise model is
#: flagged (white errors give ≈ 0 or slightly negative; Victoria's trunks +0.35, Plaza −0.04)
LAG_ONE_WARN = 0.2
#: share of measurement rows beyond χ²(0.999) at the fitted scale above which heavy tails are
#: flagged (Gaussian errors: ≤ 0.1 %; Victoria's trunks 2.7 % at the fitted R)
TAIL_WARN = 0.01


@dataclass(frozen=True, eq=False)
class DatasetNoiseFit:
    """What :func:`fit_dataset_noise` found: the fit, the SAM options it was made with, the ids'
    estimate it started from, the wall time, and the descriptor's pooled within-landmark SD and
    its dof (None without one)."""

    log_name: str
    fit: NoiseFit
    options: dict[str, Any]
    ids: str | None
    wall_s: float
    descriptor: tuple[float, int] | None
    descriptor_name: str = "the measured descriptor"
    dataset_options: Mapping[str, str] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The record ``slamkit noise-fit --out`` writes (every solve of the fit included)."""
        from slamkit import __version__

        return {
            "dataset": self.log_name,
            "dataset_options": dict(self.dataset_options or {}),
            "options": self.options,
            "ids": self.ids,
            "wall_s": self.wall_s,
            "slamkit": __version__,
            **self.fit.to_dict(),
            "descriptor_sigma": None if self.descriptor is None else self.descriptor[0],
        }


def noise_fit_config(sets: Mapping[str, str] | None = None) -> tuple[dict[str, Any], Any]:
    """The SAM options and config a fit runs with: no marginals, the Log's ids, ``sets`` on top
    (refused here, before any data is loaded, if SAM has no such option)."""
    options = {"covariances": "none", **dict(sets or {}), "association": "known"}
    return options, make_config(get_method("sam"), options)


def descriptor_scatter_of(log: Log) -> tuple[float, int] | None:
    """The pooled within-landmark SD of the Log's descriptors on its ids and its dof
    (:func:`slamkit.association.descriptor_scatter`), or None when it has none to pool."""
    from slamkit.association import descriptor_scatter

    m = log.measurements
    if m.descriptor is None:
        return None
    try:
        return descriptor_scatter(m.landmark_id, m.descriptor)
    except EvaluationError:
        return None


def interpret(result: DatasetNoiseFit, config: Any, max_iterations: int) -> list[str]:
    """The lines that say what the fit found and whether its model fits the data: the scales,
    the pass offsets, the residuals' lag-one correlation and tail, the options to use, the
    descriptor σ."""
    fit = result.fit
    passes = config.pass_offset_sigma > 0
    state = "converged" if fit.converged else f"NOT converged in {max_iterations} solves"
    lines = [
        "",
        f"{state}: control_scale={fit.control_scale:.4g} meas_scale={fit.meas_scale:.4g} "
        f"(σ multipliers of the Log's Q and R; {result.wall_s:.1f} s)",
    ]
    if passes:
        lines.append(
            f"pass_offset_sigma={fit.pass_offset_sigma:.4g} m: a landmark's offset from "
            f"pass to pass (passes split at gaps > {config.pass_gap:g} s); meas_scale is "
            "then the scatter within a pass"
        )
    lag = fit.steps[-1].lag_one.get("measurement")
    if lag is not None:
        lines.append(f"lag-one correlation of the measurement residuals: {lag:+.3f}")
        if abs(lag) > LAG_ONE_WARN:
            lines.append(
                f"warning: |lag-one| > {LAG_ONE_WARN}: the errors persist from one "
                "observation to the next, which the fit's white-noise model does not "
                "describe; the scales are then not the noise that scores best "
                "(docs/methods/smoothers.md, 'Noise levels the data choose')"
            )
    tail = fit.steps[-1].tail.get("measurement")
    if tail is not None:
        lines.append(
            f"measurement rows beyond the χ²(0.999) gate: {100 * tail:.2f} % (Gaussian ≤ 0.1 %)"
        )
        if tail > TAIL_WARN:
            lines.append(
                f"warning: more than {100 * TAIL_WARN:g} %: the errors have heavier tails "
                "than the fit's Gaussian model; an association gate at the fitted R "
                "(assoc_accept_scale) would reject about that share of the right "
                "pairings"
            )
    use = " ".join(f"--set {k}={v:.4g}" for k, v in fit.as_options().items())
    lines.append(f"use: {use}" + (f" --set pass_gap={config.pass_gap:g}" if passes else ""))
    if result.descriptor is not None:
        sigma, dof = result.descriptor
        lines.append(
            f"{result.descriptor_name}: pooled within-landmark SD {sigma:.4g} ({dof} dof) on these ids; "
            f"to pair on it too: --set assoc_descriptor_sigma={sigma:.4g}"
        )
    return lines


def _progress_table(passes: bool, say: Callable[[str], None]) -> Callable[[NoiseFitStep], None]:
    """Print the table's header; return the function printing one solve's row."""
    head = [
        "solve",
        "control_scale",
        "meas_scale",
        "s2_odometry",
        "s2_measurement",
        "r_odometry",
        "r_measurement",
    ]
    if passes:  # the third group: per-pass landmark offsets
        head += ["pass_offset_sigma", "s2_pass", "r_pass"]
    say("  ".join(head))
    solves = itertools.count(1)

    def row(step: NoiseFitStep) -> None:
        cells = [
            next(solves),
            step.control_scale,
            step.meas_scale,
            step.variance_factor("odometry"),
            step.variance_factor("measurement"),
            step.redundancy["odometry"],
            step.redundancy["measurement"],
        ]
        if passes:
            cells += [step.pass_offset_sigma, step.variance_factor("pass"), step.redundancy["pass"]]
        say("  ".join(f"{c:.4g}".ljust(len(h)) for c, h in zip(cells, head, strict=True)))

    return row


def fit_dataset_noise(
    log: Log,
    *,
    sets: Mapping[str, str] | None = None,
    ids: str | Path | None = None,
    dataset: str | None = None,
    seed: int | None = None,
    max_iterations: int = 20,
    probes: int = 100,
    dataset_options: Mapping[str, str] | None = None,
    out: str | Path | None = None,
    say: Callable[[str], None] = print,
) -> DatasetNoiseFit:
    """Fit the σ multipliers of ``log``'s Q and R by variance components on SAM's batch graph,
    saying each solve and then what the fit means (:func:`interpret`) through ``say``.

    Parameters
    ----------
    sets : mapping, optional
        SAM options (``--set``), e.g. the starting ``control_scale`` or ``pass_offset_sigma``;
        they win over the dataset's graph settings.
    ids : path, optional
        An estimate (``slamkit run isam2 --association nn``) whose per-row ids to fit on, for
        data without landmark ids; the first solve starts from it.
    dataset : str, optional
        The dataset as the user named it (for the hint on data without ids).
    seed : int, optional
        Seed of the Hutchinson probes (default 0).
    max_iterations, probes : int
        Solves at most; probes of the trace estimator when the graph is too large for exact
        traces.
    dataset_options : mapping, optional
        The loader options ``log`` was made with, recorded in ``out``.
    out : path, optional
        Where to write the fit (every solve) as JSON.

    Raises
    ------
    SlamkitError
        For an option SAM does not have, ``ids`` of another dataset, or a Log without landmark
        ids and no ``ids``.
    """
    from slamkit.smoothing.frontend import associations, with_associations
    from slamkit.smoothing.noise_fit import fit_noise_scales

    options, config = noise_fit_config(sets)
    graph = {k: v for k, v in smoother_graph_options(log).items() if k not in options}
    if graph:  # the graph `run` gives the smoothers here, so the scales fit the runs they are for
        shown = ", ".join(f"{k}={v}" for k, v in graph.items())
        say(f"{log.name}: the dataset's settings {shown} (override with --set KEY=...)")
        options = {**graph, **options}
        config = make_config(get_method("sam"), options)
    front = Estimate.load(ids) if ids is not None else None
    if front is not None:
        row_ids = associations(front)
        if len(row_ids) != len(log.measurements) or len(front.poses) != log.num_poses:
            raise SlamkitError(
                f"--ids {ids}: {len(row_ids)} per-row ids and {len(front.poses)} poses for "
                f"{len(log.measurements)} measurements and {log.num_poses} poses of {log.name}: "
                "not an estimate of this dataset"
            )
        log = with_associations(log, row_ids)
    if not (log.measurements.landmark_id >= 0).any():
        raise SlamkitError(
            f"{log.name} has no landmark ids: fit on the ids a front end found, e.g. "
            f"`slamkit run isam2 --dataset {dataset or log.name} --association nn` then "
            f"--ids runs/{log.name}-isam2/estimate.npz"
        )
    start = f", from the estimate of {ids}" if front is not None else ""
    say(
        f"fitting the noise of {log.name} ({log.num_poses} poses, "
        f"{int((log.measurements.landmark_id >= 0).sum())} associated measurements{start})"
    )
    row = _progress_table(config.pass_offset_sigma > 0, say)
    t0 = time.perf_counter()
    fit = fit_noise_scales(
        log,
        config,
        rng=np.random.default_rng(seed or 0),
        max_iterations=max_iterations,
        probes=probes,
        start=front,
        progress=row,
    )
    result = DatasetNoiseFit(
        log_name=log.name,
        fit=fit,
        options=options,
        ids=None if ids is None else str(ids),
        wall_s=time.perf_counter() - t0,
        descriptor=descriptor_scatter_of(log),
        descriptor_name=str(log.meta.get("descriptor", "the measured descriptor")),
        dataset_options=dataset_options,
    )
    for line in interpret(result, config, max_iterations):
        say(line)
    if out is not None:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        say(f"wrote {path}")
    return result
