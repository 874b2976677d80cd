"""Figures of evaluation results; the only slamkit module that imports matplotlib.

Every function returns a :class:`matplotlib.figure.Figure` built without ``pyplot`` (no global
figure state, no window: safe under any backend, ``Agg`` included) and saves it when given
``path``. Inputs are :class:`~slamkit.evaluation.Metrics` records from
:func:`~slamkit.evaluation.evaluate`, whose :attr:`~slamkit.evaluation.Metrics.series` hold the
per-row arrays.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from slamkit.errors import EvaluationError
from slamkit.evaluation import Metrics, Series, chi2_bounds
from slamkit.types import Estimate, Log

__all__ = [
    "ErrorKind",
    "plot_anees",
    "plot_anees_panels",
    "plot_dataset_overview",
    "plot_error_cdf",
    "plot_error_over_time",
    "plot_estimates",
    "plot_nees",
    "plot_noise_adaptation",
    "plot_runtime_bars",
    "plot_trajectories",
    "save_dataset_overview",
    "save_figure",
]

ErrorKind = Literal["ate", "ate_abs", "rel_trans", "rel_rot"]
_ERROR_LABELS: dict[str, str] = {
    "ate": "absolute position error, aligned [m]",
    "ate_abs": "absolute position error, unaligned [m]",
    "rel_trans": "relative translation error, consecutive poses [m]",
    "rel_rot": "relative rotation error, consecutive poses [rad]",
}


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` (format from the suffix, e.g. ``.png``, ``.pdf``) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def _as_list(results: Metrics | Sequence[Metrics]) -> list[Metrics]:
    out = [results] if isinstance(results, Metrics) else list(results)
    if not out:
        raise EvaluationError("plotting: no results given")
    return out


def _series(m: Metrics) -> Series:
    if m.series is None:
        raise EvaluationError(
            f"plotting: the record of {m.values.get('method')} has no per-row series "
            "(records read back from JSON, or Monte Carlo summaries, carry numbers only)"
        )
    return m.series


def _labels(results: list[Metrics], labels: Sequence[str] | None) -> list[str]:
    if labels is not None:
        if len(labels) != len(results):
            raise EvaluationError(f"plotting: {len(labels)} labels for {len(results)} results")
        return list(labels)
    return [str(m.values.get("method")) for m in results]


def _figure(ax: Axes | None, size: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is not None:
        fig = ax.get_figure()
        assert isinstance(fig, Figure)
        return fig, ax
    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots()


def _finish(
    fig: Figure,
    ax: Axes,
    title: str,
    path: str | Path | None,
    *,
    legend: Literal["best", "lower right"] = "best",
    grid: Literal["major", "both"] = "major",
) -> Figure:
    """Grid, legend and title on ``ax``; ``fig`` saved to ``path`` when one is given."""
    ax.grid(True, alpha=0.3, which=grid)
    ax.legend(loc=legend, fontsize="small")
    ax.set_title(title)
    if path is not None:
        save_figure(fig, path)
    return fig


def _error_label(results: list[Metrics], kind: str) -> str:
    """Axis label; for ``ate`` it names the records' alignment (``none`` makes it unaligned)."""
    if kind != "ate":
        return _ERROR_LABELS[kind]
    used = sorted({str(m.values.get("alignment")) for m in results})
    return f"absolute position error, alignment {'/'.join(used)} [m]"


def _error_values(s: Series, kind: str) -> tuple[np.ndarray, np.ndarray]:
    if kind in ("ate", "ate_abs"):
        return s.times, s.ate if kind == "ate" else s.ate_abs
    if kind in ("rel_trans", "rel_rot"):
        if s.rel_times is None or s.rel_trans is None or s.rel_rot is None:
            raise EvaluationError(f"plotting: no relative error in this record ({kind})")
        return s.rel_times, s.rel_trans if kind == "rel_trans" else s.rel_rot
    raise EvaluationError(
        f"plotting: unknown error kind {kind!r}; use one of {list(_ERROR_LABELS)}"
    )


def _marker_size(n: int) -> float:
    """Landmark markers that stay legible from a beacon field (60 pt² up to 50) to a park of
    trees (Victoria: ~1000, 14 pt²)."""
    return float(60.0 * min(1.0, np.sqrt(50.0 / max(n, 1))))


def plot_trajectories(
    results: Metrics | Sequence[Metrics],
    *,
    labels: Sequence[str] | None = None,
    aligned: bool = True,
    title: str | None = None,
    ax: Axes | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Estimated trajectories and maps over the truth (in the truth's frame when ``aligned``).

    The true trajectory (and landmarks, if any) are taken from the first record.
    """
    rs = _as_list(results)
    names = _labels(rs, labels)
    fig, ax = _figure(ax, (7.0, 6.0))
    s0 = _series(rs[0])
    ax.plot(s0.true[:, 0], s0.true[:, 1], color="black", lw=1.5, label="truth")
    if s0.true_landmarks:
        lm = np.array(list(s0.true_landmarks.values()))
        ax.scatter(
            lm[:, 0], lm[:, 1], marker="*", s=140, color="black", label="true landmarks", zorder=3
        )
    for m, name in zip(rs, names, strict=True):
        s = _series(m)
        p = s.est_aligned if aligned else s.est
        (line,) = ax.plot(p[:, 0], p[:, 1], lw=1.0, label=name)
        if s.landmarks and aligned:
            e = np.array(list(s.landmarks.values()))
            ax.scatter(
                e[:, 0],
                e[:, 1],
                marker="x",
                s=_marker_size(len(e)),
                color=line.get_color(),
                label=f"{name} landmarks",
                zorder=3,
            )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    align = str(rs[0].values.get("alignment")) if aligned else "none"
    return _finish(
        fig, ax, title or f"{rs[0].values.get('dataset')}: trajectories (alignment: {align})", path
    )


def plot_error_over_time(
    results: Metrics | Sequence[Metrics],
    kind: ErrorKind = "ate",
    *,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    ax: Axes | None = None,
    path: str | Path | None = None,
) -> Figure:
    """One error (``ate``, ``ate_abs``, ``rel_trans``, ``rel_rot``) against time, per method."""
    rs = _as_list(results)
    names = _labels(rs, labels)
    fig, ax = _figure(ax, (8.0, 4.0))
    for m, name in zip(rs, names, strict=True):
        t, e = _error_values(_series(m), kind)
        ax.plot(t - t[0] if len(t) else t, e, lw=1.0, label=name)
    ax.set_xlabel("time since the first matched pose [s]")
    ax.set_ylabel(_error_label(rs, kind))
    error = _ERROR_LABELS[kind].split(" [")[0]
    return _finish(fig, ax, title or f"{rs[0].values.get('dataset')}: {error}", path)


def _bounds_per_row(dof: np.ndarray, runs: int, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    table = {int(n): chi2_bounds(runs, int(n), alpha) for n in np.unique(dof)}
    lo = np.array([table[int(n)][0] for n in dof])
    hi = np.array([table[int(n)][1] for n in dof])
    return lo, hi


def plot_anees(
    times: ArrayLike,
    values: ArrayLike,
    *,
    runs: int,
    dof: int | ArrayLike = 3,
    alpha: float = 0.05,
    label: str = "ANEES",
    title: str | None = None,
    log_scale: bool = True,
    ax: Axes | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Per-step (A)NEES over ``runs`` Monte Carlo runs against time, with the two-sided
    ``1 − α`` bounds ``χ²_{Mn}(α/2)/M``, ``χ²_{Mn}(1−α/2)/M`` (dashed) and the expected value
    ``n`` (dotted)."""
    t = np.asarray(times, dtype=float)
    v = np.asarray(values, dtype=float)
    d = np.broadcast_to(np.asarray(dof), t.shape)
    if v.shape != t.shape:
        raise EvaluationError(f"plot_anees: times {t.shape} and values {v.shape} differ")
    fig, ax = _figure(ax, (8.0, 4.0))
    rel = t - t[0] if len(t) else t
    ax.plot(rel, v, lw=1.0, label=label)
    lo, hi = _bounds_per_row(d, runs, alpha)
    ax.plot(rel, hi, "k--", lw=1.0, label=f"{100 * (1 - alpha):g} % χ² bounds (M={runs})")
    ax.plot(rel, lo, "k--", lw=1.0)
    ax.plot(rel, d.astype(float), "k:", lw=1.0, label="expected (state dimension)")
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("time since the first matched pose [s]")
    ax.set_ylabel("NEES [-]" if runs == 1 else f"ANEES over {runs} runs [-]")
    return _finish(fig, ax, title or "consistency: NEES against time", path, grid="both")


def plot_nees(
    results: Metrics | Sequence[Metrics],
    *,
    labels: Sequence[str] | None = None,
    alpha: float = 0.05,
    title: str | None = None,
    log_scale: bool = True,
    ax: Axes | None = None,
    path: str | Path | None = None,
) -> Figure:
    """NEES per pose against time for each record (a single run each), with the single-run χ²
    bounds of the first record's state dimension(s). Rows without a usable covariance are gaps."""
    rs = _as_list(results)
    names = _labels(rs, labels)
    fig, ax = _figure(ax, (8.0, 4.0))
    s0 = _series(rs[0])
    for m, name in zip(rs, names, strict=True):
        s = _series(m)
        if s.nees is None:
            raise EvaluationError(f"plot_nees: {name} has no pose covariances, so no NEES")
        ax.plot(s.times - s.times[0], s.nees, lw=1.0, label=name)
    if s0.nees_dof is None:
        raise EvaluationError("plot_nees: the first record has no NEES")
    rel = s0.times - s0.times[0]
    lo, hi = _bounds_per_row(s0.nees_dof, 1, alpha)
    ax.plot(rel, hi, "k--", lw=1.0, label=f"{100 * (1 - alpha):g} % χ² bounds (one run)")
    ax.plot(rel, lo, "k--", lw=1.0)
    ax.plot(rel, s0.nees_dof.astype(float), "k:", lw=1.0, label="expected (state dimension)")
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("time since the first matched pose [s]")
    ax.set_ylabel("NEES [-]")
    return _finish(
        fig, ax, title or f"{rs[0].values.get('dataset')}: NEES against time", path, grid="both"
    )


def plot_error_cdf(
    results: Metrics | Sequence[Metrics],
    kind: ErrorKind = "ate",
    *,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    ax: Axes | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Empirical CDFs of one error for several methods on one axis."""
    rs = _as_list(results)
    names = _labels(rs, labels)
    fig, ax = _figure(ax, (6.0, 4.5))
    for m, name in zip(rs, names, strict=True):
        _, e = _error_values(_series(m), kind)
        x = np.sort(e)
        ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", lw=1.2, label=name)
    ax.set_xlabel(_error_label(rs, kind))
    ax.set_ylabel("fraction of poses with a smaller error")
    ax.set_ylim(0, 1.02)
    return _finish(
        fig, ax, title or f"{rs[0].values.get('dataset')}: error CDF", path, legend="lower right"
    )


def plot_dataset_overview(log: Log, dead_reckoning: Estimate) -> Figure:
    """What ``slamkit show`` draws: the true path, dead reckoning and the landmarks (left), and
    every measurement's range over time, one colour per landmark (right)."""
    fig = Figure(figsize=(13.0, 5.5))
    ax_map, ax_rng = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.0]})
    truth = log.truth
    if truth is not None and truth.known.any():
        xy = truth.poses[truth.known, :2]
        ax_map.plot(xy[:, 0], xy[:, 1], color="black", lw=1.2, label="truth")
    p = dead_reckoning.poses
    ax_map.plot(p[:, 0], p[:, 1], lw=1.0, color="tab:red", label="dead reckoning")
    ax_map.plot(*log.initial_pose[:2], "o", color="tab:green", label="start")
    if truth is not None and truth.landmarks:
        ids = list(truth.landmarks)
        lm = np.array([truth.landmarks[i] for i in ids])
        ax_map.scatter(
            lm[:, 0], lm[:, 1], marker="*", s=120, color="black", zorder=3, label="true landmarks"
        )
        if len(ids) <= 30:
            for i, (x, y) in zip(ids, lm, strict=True):
                ax_map.annotate(str(i), (x, y), textcoords="offset points", xytext=(5, 5))
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.grid(True, alpha=0.3)
    ax_map.legend(loc="best", fontsize="small")
    ax_map.set_title(f"{log.name}: {log.num_poses} poses, {log.motion.kind} motion")
    m = log.measurements
    t0 = log.times[0]
    if len(m):
        seen = np.unique(m.landmark_id)
        if len(seen) <= 20:
            for i in seen:
                sel = m.landmark_id == i
                ax_rng.plot(
                    m.time[sel] - t0,
                    m.range[sel],
                    ".",
                    ms=2,
                    label="unknown id" if i < 0 else f"landmark {i}",
                )
            ax_rng.legend(loc="best", fontsize="small", markerscale=4)
        else:
            ax_rng.scatter(m.time - t0, m.range, c=m.landmark_id, s=1, cmap="tab20")
    ax_rng.set_xlabel(f"time since start [s] (t0 = {t0:.2f} s)")
    ax_rng.set_ylabel("measured range [m]")
    ax_rng.grid(True, alpha=0.3)
    kind = "range-only" if log.range_only else "bearing-range"
    ax_rng.set_title(f"{len(m)} {kind} measurements")
    fig.tight_layout()
    return fig


def save_dataset_overview(log: Log, dead_reckoning: Estimate, path: str | Path) -> Path:
    """Draw :func:`plot_dataset_overview` and write it to ``path``."""
    return save_figure(plot_dataset_overview(log, dead_reckoning), path)


# ---------------------------------------------------------------- comparisons (slamkit compare)


def plot_runtime_bars(
    per_method: Mapping[str, Mapping[str, Any]],
    *,
    title: str = "runtime per run",
    path: str | Path | None = None,
) -> Figure:
    """Mean runtime per method (``runtime_s``, the sum of the step times; ``wall_s`` where a
    method records no step times) with the standard deviation over runs as error bars, log scale.

    ``per_method`` is the ``methods`` part of a compare summary
    (:func:`slamkit.experiments.summary.summarise`).
    """
    names, means, stds, which = [], [], [], []
    for name, entry in per_method.items():
        metrics = entry.get("metrics", {})
        s = metrics.get("runtime_s") or metrics.get("wall_s")
        if s is None:
            continue
        names.append(name)
        means.append(s["mean"])
        stds.append(s["std"])
        which.append("runtime_s" if metrics.get("runtime_s") else "wall_s")
    fig = Figure(figsize=(max(4.0, 0.9 * len(names) + 2.0), 4.0))
    ax = fig.subplots()
    x = np.arange(len(names))
    ax.bar(x, means, yerr=stds, capsize=4, color="tab:blue", alpha=0.8)
    for xi, m, w in zip(x, means, which, strict=True):
        ax.annotate(
            f"{m:.3g} s" + ("*" if w == "wall_s" else ""),
            (xi, m),
            textcoords="offset points",
            xytext=(0, 4),
            ha="center",
            fontsize="small",
        )
    ax.set_xticks(x, names, rotation=30, ha="right")
    if means and min(means) > 0:
        ax.set_yscale("log")
    ax.set_ylabel("seconds per run (mean ± std over runs)")
    ax.set_title(title + (" (* wall time)" if "wall_s" in which else ""))
    ax.grid(True, axis="y", alpha=0.3, which="both")
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_anees_panels(
    curves: Mapping[str, Mapping[str, Any]],
    *,
    alpha: float = 0.05,
    path: str | Path | None = None,
) -> Figure:
    """One panel per method: the per-step ANEES over M runs with its two-sided χ² bounds.

    ``curves`` maps a method to ``{"times", "per_step", "dof", "runs"}`` (what
    ``compare._anees_over_runs`` returns).
    """
    n = len(curves)
    fig = Figure(figsize=(8.0, 2.6 * n))
    axes = np.atleast_1d(fig.subplots(n, 1, squeeze=False)[:, 0])
    for ax, (name, c) in zip(axes, curves.items(), strict=True):
        plot_anees(
            np.asarray(c["times"]),
            np.asarray(c["per_step"]),
            runs=int(c["runs"]),
            dof=np.asarray(c["dof"]),
            alpha=alpha,
            label=name,
            ax=ax,
            title=f"{name}: ANEES over {c['runs']} runs",
        )
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_estimates(
    estimates: Sequence[Estimate],
    *,
    title: str = "estimates",
    path: str | Path | None = None,
) -> Figure:
    """Trajectories and landmarks of several estimates in their own frame (no truth to align
    to)."""
    fig = Figure(figsize=(7.0, 6.0))
    ax = fig.subplots()
    for est in estimates:
        (line,) = ax.plot(est.poses[:, 0], est.poses[:, 1], lw=1.0, label=est.method)
        if est.landmarks:
            lm = np.array(list(est.landmarks.values()))
            ax.scatter(lm[:, 0], lm[:, 1], marker="x", s=20, color=line.get_color())
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    return _finish(fig, ax, title, path)


def plot_noise_adaptation(
    histories: Mapping[str, ArrayLike],
    true_diag: ArrayLike,
    *,
    times: ArrayLike | None = None,
    names: Sequence[str] = ("range variance [m²]", "bearing variance [rad²]"),
    title: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """An adapted measurement covariance against time: one panel per diagonal element of R.

    ``histories`` maps a label (e.g. "Hf SLAM, R₀ = 4 R") to its diagonal per step, ``(steps,
    m)`` for one run or ``(runs, steps, m)`` for several (then the median over the runs is drawn
    with the band of the 10th-90th percentiles); ``true_diag (m,)`` is marked as a dashed line;
    ``times (steps,)`` defaults to the step index. Log-scaled value axis.
    """
    true = np.asarray(true_diag, dtype=float).reshape(-1)
    m = len(true)
    if not histories:
        raise EvaluationError("plot_noise_adaptation: no histories given")
    if len(names) < m:
        raise EvaluationError(f"plot_noise_adaptation: {len(names)} names for {m} diagonals")
    fig = Figure(figsize=(5.0 * m, 3.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, m, squeeze=False)[0])
    for label, h in histories.items():
        arr = np.asarray(h, dtype=float)
        arr = arr[None] if arr.ndim == 2 else arr
        if arr.ndim != 3 or arr.shape[2] != m:
            raise EvaluationError(
                f"plot_noise_adaptation: history {label!r} has shape {np.shape(h)}; "
                f"expected (steps, {m}) or (runs, steps, {m})"
            )
        t = np.arange(arr.shape[1]) if times is None else np.asarray(times, dtype=float)
        if len(t) != arr.shape[1]:
            raise EvaluationError(
                f"plot_noise_adaptation: {len(t)} times for {arr.shape[1]} steps ({label!r})"
            )
        for i, ax in enumerate(axes):
            (line,) = ax.plot(t, np.median(arr[:, :, i], 0), lw=1.2, label=label)
            if len(arr) > 1:
                lo, hi = np.percentile(arr[:, :, i], [10, 90], axis=0)
                ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    for i, ax in enumerate(axes):
        ax.axhline(true[i], color="k", ls="--", lw=1.0, label="true")
        ax.set_yscale("log")
        ax.set_xlabel("time [s]" if times is not None else "step")
        ax.set_ylabel(names[i])
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    fig.suptitle(title or "adapted measurement noise R (diagonal) over time")
    if path is not None:
        save_figure(fig, path)
    return fig
