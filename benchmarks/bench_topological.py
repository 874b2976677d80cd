"""Benchmark of topological HMM SLAM (seed 004) on sim-home: the kidnapped robot and a
catastrophic odometry event (seed 004 §5.2, §5.5).

Run: ``/work/venv/bin/python benchmarks/bench_topological.py [--runs N]``; writes
``benchmarks/results/topological-<date>.md`` and ``.json`` with the command and date inside.

Protocol. One model is trained (:class:`~slamkit.topological.method.HMMConfig` defaults: 40
states, 32 symbols per code book, 5 exploration runs of 15 random rooms, seeds 10000-10004, truth
labels). The evaluation runs are seeds 0..N−1 (random start place and heading, random route of 3
rooms, ~300-450 steps); none of them is used in training and nothing is tuned on them. Every run
is localised with no initial state (uniform π): the online forward decoder (filter), and the
whole-run Viterbi path (smoother), for the single k-means HMM, the single affinity-propagation
HMM and the dual HMM (trusted where both agree).

Reported:
- the share of runs whose online state is correct at step s (the true state is the centroid
  nearest the true pose), and the share *locked* within s steps (correct from some step ≤ s for
  the next 10 steps);
- for the dual HMM, how often it is trusted and how often a trusted state is correct;
- absolute position error over time (no alignment: the map frame is the world frame) of the
  corrected online poses against wheel odometry started at the true pose (known initial
  conditions) and at the centre of the flat (no initial information);
- the same after a catastrophic odometry event: ω reads +1.5 rad/s too high and v half for
  8 steps (2 s) at a third of the run (:func:`~slamkit.datasets.home.catastrophic_event`).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.datasets.home import catastrophic_event, load_home
from slamkit.models import motion_model
from slamkit.topological.localise import correct_odometry, localise
from slamkit.topological.method import HMMConfig, trained_home_model
from slamkit.topological.training import TrainingConfig

STEPS = (1, 5, 10, 20, 40, 80, 160)
BINS = ((0, 25), (25, 50), (50, 100), (100, 200), (200, 10_000))
LOCK = 10


def locked_at(correct: np.ndarray) -> int | None:
    """First step from which the state is correct for ``LOCK`` consecutive steps."""
    run = np.convolve(correct.astype(int), np.ones(LOCK, dtype=int), mode="valid")
    hit = np.flatnonzero(run == LOCK)
    return int(hit[0]) if len(hit) else None


def odometry(log: Any, start: np.ndarray) -> np.ndarray:
    return motion_model(log.motion).integrate(start, log.controls, log.dt)


def binned(err: np.ndarray) -> list[float]:
    return [float(err[a:b].mean()) if len(err[a:b]) else float("nan") for a, b in BINS]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--rooms", type=int, default=3)
    args = ap.parse_args()
    started = _dt.datetime.now().isoformat(timespec="seconds")
    cmd = " ".join([Path(sys.executable).name, *sys.argv])
    cfg = HMMConfig()
    tcfg = TrainingConfig(n_states=cfg.n_states, n_symbols=cfg.n_symbols,
                          theta_scale=cfg.theta_scale, quantisers=("kmeans", "affinity"),
                          labels=cfg.labels)  # fmt: skip
    t0 = time.perf_counter()
    model = trained_home_model(
        tcfg, cfg.n_training_runs, cfg.training_rooms, cfg.training_seed, None
    )
    train_s = time.perf_counter() - t0
    centre = np.array([6.0, 4.5, 0.0])
    names = ("kmeans", "affinity", "dual")
    per_run: list[dict[str, Any]] = []
    loc_s = 0.0
    for seed in range(args.runs):
        run = load_home(seed, n_rooms=args.rooms)
        log = run.log
        truth = log.truth.poses
        true_states = model.states_of(truth)
        t1 = time.perf_counter()
        loc = localise(log, run.scans, model, n_hmms=2)
        loc_s += time.perf_counter() - t1
        on = {"kmeans": loc.online_states[0], "affinity": loc.online_states[1]}
        sm = {"kmeans": loc.smoothed_states[0], "affinity": loc.smoothed_states[1]}
        correct = {k: v == true_states for k, v in on.items()}
        correct["dual"] = loc.online_trusted & correct["kmeans"]
        # single-HMM corrected poses (every estimate trusted)
        single_poses, _ = correct_odometry(log, on["kmeans"], np.ones(log.num_poses, bool), model)
        err = {
            "dual-hmm": np.hypot(*(loc.online_poses[:, :2] - truth[:, :2]).T),
            "hmm": np.hypot(*(single_poses[:, :2] - truth[:, :2]).T),
            "odometry-known-start": np.hypot(*(odometry(log, truth[0])[:, :2] - truth[:, :2]).T),
            "odometry-unknown-start": np.hypot(*(odometry(log, centre)[:, :2] - truth[:, :2]).T),
        }
        # catastrophic event at a third of the run
        k_ev = log.num_steps // 3
        bad = catastrophic_event(log, k_ev, 8, 1.5, 0.5)
        loc_bad = localise(bad, run.scans, model, n_hmms=2)
        after = slice(k_ev + 8, None)
        err_ev = {
            "dual-hmm": np.hypot(*(loc_bad.online_poses[after, :2] - truth[after, :2]).T),
            "odometry-known-start": np.hypot(
                *(odometry(bad, truth[0])[after, :2] - truth[after, :2]).T
            ),
        }
        per_run.append({
            "seed": seed,
            "steps": log.num_steps,
            "correct_at": {k: [bool(c[s]) if s < len(c) else None for s in STEPS]
                           for k, c in correct.items()},
            "locked_at": {k: locked_at(c) for k, c in correct.items()},
            "online_acc": {k: float(c.mean()) for k, c in correct.items() if k != "dual"},
            "smoothed_acc": {k: float((v == true_states).mean()) for k, v in sm.items()},
            "dual_trusted": float(loc.online_trusted.mean()),
            "dual_precision": float(correct["dual"].sum() / max(loc.online_trusted.sum(), 1)),
            "smoothed_dual_precision": float(
                ((sm["kmeans"] == true_states) & loc.smoothed_trusted).sum()
                / max(loc.smoothed_trusted.sum(), 1)
            ),
            "err_bins": {k: binned(e) for k, e in err.items()},
            "err_mean": {k: float(e.mean()) for k, e in err.items()},
            "event_err_mean": {k: float(e.mean()) for k, e in err_ev.items()},
            "event_err_last50": {k: float(e[-50:].mean()) for k, e in err_ev.items()},
        })  # fmt: skip
    n = len(per_run)
    res: dict[str, Any] = {"train_seconds": train_s, "localise_seconds_per_run": loc_s / n,
                           "runs": n, "config": cfg.__dict__}  # fmt: skip

    def share(key: str, name: str, i: int) -> float:
        v = [r[key][name][i] for r in per_run if r[key][name][i] is not None]
        return float(np.mean(v)) if v else float("nan")

    res["correct_at"] = {k: [share("correct_at", k, i) for i in range(len(STEPS))] for k in names}
    res["locked_within"] = {
        k: [float(np.mean([r["locked_at"][k] is not None and r["locked_at"][k] <= s
                           for r in per_run])) for s in STEPS]
        for k in names
    }  # fmt: skip
    res["never_locked"] = {k: sum(r["locked_at"][k] is None for r in per_run) for k in names}
    res["online_acc"] = {k: float(np.mean([r["online_acc"][k] for r in per_run]))
                         for k in ("kmeans", "affinity")}  # fmt: skip
    res["smoothed_acc"] = {k: float(np.mean([r["smoothed_acc"][k] for r in per_run]))
                           for k in ("kmeans", "affinity")}  # fmt: skip
    for k in ("dual_trusted", "dual_precision", "smoothed_dual_precision"):
        res[k] = float(np.mean([r[k] for r in per_run]))
    errs = per_run[0]["err_bins"].keys()
    res["err_bins"] = {k: np.nanmean([r["err_bins"][k] for r in per_run], axis=0).tolist()
                       for k in errs}  # fmt: skip
    res["err_mean"] = {k: float(np.mean([r["err_mean"][k] for r in per_run])) for k in errs}
    for key in ("event_err_mean", "event_err_last50"):
        res[key] = {k: float(np.mean([r[key][k] for r in per_run]))
                    for k in per_run[0][key]}  # fmt: skip
    doc = {"command": cmd, "date": started, "results": res, "per_run": per_run}
    outdir = Path(__file__).parent / "results"
    outdir.mkdir(exist_ok=True)
    stem = outdir / f"topological-{started[:10]}"
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=2, default=float))

    def row(label: str, vals: list[float], fmt: str = "{:.2f}") -> str:
        return f"| {label} | " + " | ".join(fmt.format(v) for v in vals) + " |"

    lines = [
        "# Topological HMM SLAM on sim-home (seed 004): kidnapped robot and odometry event",
        "",
        f"Command: `{cmd}`  ",
        f"Date: {started}  ",
        f"Runs: {n} (seeds 0..{n - 1}, {args.rooms} random rooms each, unknown start); training: "
        f"{cfg.n_training_runs} runs × {cfg.training_rooms} rooms (seeds {cfg.training_seed}..), "
        f"{cfg.n_states} states, {cfg.n_symbols} symbols; train {train_s:.1f} s, localise "
        f"{loc_s / n:.2f} s per run (both HMMs, online + Viterbi).",
        "",
        "## Share of runs whose online (forward) state is correct at step s",
        "",
        "| HMM | " + " | ".join(f"s={s}" for s in STEPS) + " |",
        "|---|" + "---|" * len(STEPS),
        *[row(k if k != "dual" else "dual (agree and correct)", res["correct_at"][k])
          for k in names],
        "",
        f"## Share of runs locked within s steps (correct for {LOCK} consecutive steps)",
        "",
        "| HMM | " + " | ".join(f"s={s}" for s in STEPS) + " | never |",
        "|---|" + "---|" * (len(STEPS) + 1),
        *[row(k, res["locked_within"][k]) + f" {res['never_locked'][k]} |" for k in names],
        "",
        "## Per-step state accuracy over whole runs",
        "",
        "| | k-means | affinity |",
        "|---|---|---|",
        row("online (forward)", list(res["online_acc"].values())),
        row("smoothed (Viterbi)", list(res["smoothed_acc"].values())),
        "",
        f"Dual HMM online: trusted on {res['dual_trusted']:.2f} of the steps; a trusted state is "
        f"correct {res['dual_precision']:.2f} of the time (k-means alone: "
        f"{res['online_acc']['kmeans']:.2f}); smoothed trusted precision "
        f"{res['smoothed_dual_precision']:.2f}.",
        "",
        "## Absolute position error [m] over time (online poses, mean over runs)",
        "",
        "| estimate | " + " | ".join(f"steps {a}-{b if b < 10_000 else 'end'}" for a, b in BINS)
        + " | whole run |",
        "|---|" + "---|" * (len(BINS) + 1),
        *[row(k, [*res["err_bins"][k], res["err_mean"][k]]) for k in errs],
        "",
        "## After a catastrophic odometry event (ω +1.5 rad/s, v × 0.5 for 2 s at K/3)",
        "",
        "| estimate | mean error after the event [m] | last 50 steps [m] |",
        "|---|---|---|",
        *[f"| {k} | {res['event_err_mean'][k]:.2f} | {res['event_err_last50'][k]:.2f} |"
          for k in res["event_err_mean"]],
    ]  # fmt: skip
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
