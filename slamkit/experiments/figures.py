"""Figures of a comparison that :mod:`slamkit.plotting` does not draw: runtime bars, ANEES panels
(one per method, each with its χ² bounds), estimates without truth.

This module imports matplotlib, like :mod:`slamkit.plotting` (built without ``pyplot``, saved
with :func:`slamkit.plotting.save_figure`); it is only imported when figures are written. It
belongs beside the other figure functions and may move into :mod:`slamkit.plotting`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from slamkit.plotting import plot_anees, save_figure
from slamkit.types import Estimate

__all__ = ["plot_anees_panels", "plot_estimates", "plot_runtime_bars"]


def plot_runtime_bars(
    per_method: Mapping[str, Mapping[str, Any]],
    *,
    title: str = "runtime per run",
    path: str | Path | None = None,
) -> Figure:
    """Mean runtime per method (``runtime_s``, the sum of the step times; ``wall_s`` where a
    method records no step times) with the standard deviation over runs as error bars, log scale.

    ``per_method`` is the ``methods`` part of a compare summary
    (:func:`slamkit.experiments.compare.summarise`).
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
        ax.annotate(f"{m:.3g} s" + ("*" if w == "wall_s" else ""), (xi, m),
                    textcoords="offset points", xytext=(0, 4), ha="center", fontsize="small")  # fmt: skip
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
        plot_anees(np.asarray(c["times"]), np.asarray(c["per_step"]), runs=int(c["runs"]),
                   dof=np.asarray(c["dof"]), alpha=alpha, label=name, ax=ax,
                   title=f"{name}: ANEES over {c['runs']} runs")  # fmt: skip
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
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax.set_title(title)
    if path is not None:
        save_figure(fig, path)
    return fig
