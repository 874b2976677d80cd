"""How the topological HMM is trained, compared over kidnapped-robot runs on sim-home.

Run: ``python benchmarks/bench_topological_training.py [--runs 100] [--first-seed 0]
[--out benchmarks/results/topological-training.md]``.

Trainings (Fuentes, Savage & Contreras, §4.1, §5.2), each for the single k-means HMM and the
dual HMM (k-means and affinity propagation sharing A):

- ``truth 5x15``: counts on the simulator's true poses of 5 runs of 15 rooms (the training data
  of the ``hmm`` / ``dual-hmm`` defaults with ``training="truth"``);
- ``truth``, ``odometry``, ``baum-welch``: the same 25 runs of 3 rooms (seeds 10000..10024),
  labelled by truth, by each run's odometry from its known start, or by that odometry and then
  Baum-Welch on the runs' symbols;
- ``baum-welch + online``: the ``baum-welch`` model refined online
  (:func:`~slamkit.topological.training.refine_online`) on 25 new episodes of 3 rooms (seeds
  10025..10049, odometry labels), one at a time.

Every evaluation run (seeds ``first_seed..first_seed + runs − 1``, 3 random rooms, random start
place and heading) is localised with no initial state (uniform π) by the online forward decoder.
Per run: *relocalised* = the online state is correct (the dual HMM: trusted and correct) for 10
consecutive steps somewhere in the run, at the first such step (*steps to relocalise*); the
per-step state accuracy (single: the state; dual: the trusted share and the share of trusted
steps that are correct), of the online decoder and of the whole-run Viterbi path; the mean
position error of the corrected online poses (and, for scale, of odometry started at the centre of
the flat). Success rates carry Clopper-Pearson 95% intervals;
means over runs carry 95% t intervals; the paired comparisons a two-sided sign test over runs.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from slamkit.datasets.home import load_home
from slamkit.models import motion_model
from slamkit.topological.localise import localise
from slamkit.topological.training import TopologicalModel, TrainingConfig, refine_online, train

LOCK = 10
FLAT_CENTRE = np.array([6.0, 4.5, 0.0])  # odometry with no initial information starts here
ROOT = Path(__file__).resolve().parents[1]


def revision() -> str:
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "slamkit"], cwd=ROOT)
    return head + ("+dirty" if dirty.returncode else "")


def locked_at(correct: np.ndarray) -> int | None:
    """First step from which ``correct`` holds for ``LOCK`` consecutive steps."""
    run = np.convolve(correct.astype(int), np.ones(LOCK, dtype=int), mode="valid")
    hit = np.flatnonzero(run == LOCK)
    return int(hit[0]) if len(hit) else None


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    a = (1 - level) / 2
    lo = float(stats.beta.ppf(a, k, n - k + 1)) if k > 0 else 0.0
    hi = float(stats.beta.ppf(1 - a, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def t_interval(x: list[float], level: float = 0.95) -> tuple[float, float, float]:
    v = np.asarray(x, dtype=float)
    m = float(v.mean())
    h = float(stats.t.ppf(0.5 + level / 2, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)))
    return m, m - h, m + h


def score_run(model: TopologicalModel, seed: int, rooms: int, dual: bool) -> dict[str, Any]:
    run = load_home(seed, n_rooms=rooms)
    truth = model.states_of(run.log.truth.poses)
    loc = localise(run.log, run.scans, model, n_hmms=2 if dual else 1)
    on, sm = loc.online_states[0] == truth, loc.smoothed_states[0] == truth
    ok_on = loc.online_trusted
    ok_sm = loc.smoothed_trusted
    hit = on & ok_on
    err = np.hypot(*(loc.online_poses[:, :2] - run.log.truth.poses[:, :2]).T)
    log = run.log
    odo = motion_model(log.motion).integrate(FLAT_CENTRE, log.controls, log.dt)
    odo_err = np.hypot(*(odo[:, :2] - log.truth.poses[:, :2]).T)
    return {
        "seed": seed,
        "steps": run.log.num_steps,
        "locked_at": locked_at(hit),
        "online_acc": float(on.mean()),
        "smoothed_acc": float(sm.mean()),
        "trusted": float(ok_on.mean()),
        "trusted_precision": float(hit.sum() / max(ok_on.sum(), 1)),
        "smoothed_trusted_precision": float((sm & ok_sm).sum() / max(ok_sm.sum(), 1)),
        "pose_err": float(err.mean()),
        "odometry_err": float(odo_err.mean()),
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    k = sum(r["locked_at"] is not None for r in rows)
    steps = [r["locked_at"] for r in rows if r["locked_at"] is not None]
    out: dict[str, Any] = {
        "runs": n,
        "relocalised": k,
        "relocalised_rate": k / n,
        "relocalised_ci": clopper_pearson(k, n),
        "steps_median": float(np.median(steps)) if steps else float("nan"),
        "steps_iqr": [float(np.quantile(steps, q)) for q in (0.25, 0.75)] if steps else [],
    }
    for key in (
        "online_acc",
        "smoothed_acc",
        "trusted",
        "trusted_precision",
        "smoothed_trusted_precision",
        "pose_err",
        "odometry_err",
    ):
        out[key] = t_interval([r[key] for r in rows])
    return out


def sign_test(a: list[dict[str, Any]], b: list[dict[str, Any]], key: str) -> dict[str, Any]:
    d = np.array([x[key] - y[key] for x, y in zip(a, b, strict=True)])
    wins, losses = int((d > 0).sum()), int((d < 0).sum())
    p = float(stats.binomtest(wins, wins + losses, 0.5).pvalue) if wins + losses else 1.0
    return {"wins": wins, "losses": losses, "ties": len(d) - wins - losses, "p": p}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--rooms", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=25, help="training runs of the 25x3 set")
    ap.add_argument("--episode-rooms", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="write .md and .json here")
    args = ap.parse_args()
    started = _dt.datetime.now().isoformat(timespec="seconds")
    command = " ".join(["python", "benchmarks/" + Path(sys.argv[0]).name, *sys.argv[1:]])
    base = TrainingConfig(n_states=40, n_symbols=32)
    long_runs = [load_home(10_000 + i, n_rooms=15) for i in range(5)]
    episodes = [load_home(10_000 + i, n_rooms=args.episode_rooms) for i in range(args.episodes)]
    first_new = 10_000 + args.episodes
    new_episodes = [
        load_home(first_new + i, n_rooms=args.episode_rooms) for i in range(args.episodes)
    ]
    trainings = {
        "truth 5x15": (long_runs, replace(base, labels="truth")),
        "truth": (episodes, replace(base, labels="truth")),
        "odometry": (episodes, replace(base, labels="odometry")),
        "baum-welch": (episodes, replace(base, labels="odometry", fit="baum-welch")),
    }
    seeds = range(args.first_seed, args.first_seed + args.runs)
    results: dict[str, dict[str, Any]] = {}
    per_run: dict[str, list[dict[str, Any]]] = {}
    train_s: dict[str, float] = {}
    for name, (runs, cfg) in trainings.items():
        for dual in (False, True):
            label = f"{name} {'dual' if dual else 'single'}"
            q = ("kmeans", "affinity") if dual else ("kmeans",)
            t0 = time.perf_counter()
            model = train(runs, replace(cfg, quantisers=q), np.random.default_rng(10_000))
            train_s[label] = time.perf_counter() - t0
            per_run[label] = [score_run(model, s, args.rooms, dual) for s in seeds]
            print(label, f"{train_s[label]:.1f} s", flush=True)
            if name == "baum-welch":  # the same model refined on new episodes, one at a time
                online_label = f"baum-welch + online {'dual' if dual else 'single'}"
                t0 = time.perf_counter()
                refined = refine_online(model, new_episodes)
                train_s[online_label] = time.perf_counter() - t0
                per_run[online_label] = [score_run(refined, s, args.rooms, dual) for s in seeds]
                print(online_label, f"{train_s[online_label]:.1f} s", flush=True)
    for label, rows in per_run.items():
        results[label] = summarise(rows)
    paired = {}
    for kind in ("single", "dual"):
        key = "online_acc" if kind == "single" else "trusted_precision"
        for other in ("truth 5x15", "truth", "odometry", "baum-welch + online"):
            paired[f"baum-welch vs {other} ({kind}, {key})"] = sign_test(
                per_run[f"baum-welch {kind}"], per_run[f"{other} {kind}"], key
            )
    doc = {
        "command": command,
        "date": started,
        "revision": revision(),
        "results": results,
        "paired": paired,
        "train_seconds": train_s,
        "per_run": per_run,
    }
    text = render(doc, args)
    print(text)
    if args.out is not None:
        args.out.with_suffix(".md").write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=float))


def render(doc: dict[str, Any], args: argparse.Namespace) -> str:
    res = doc["results"]

    def ci(v: tuple[float, float, float] | list[float]) -> str:
        return f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"

    lines = [
        "# Training the topological HMM: supervised counts vs Baum-Welch (kidnapped robot)",
        "",
        f"Command: `{doc['command']}`  ",
        f"Date: {doc['date']}  ",
        f"Revision: {doc['revision']}  ",
        f"Evaluation: {args.runs} sim-home runs, seeds {args.first_seed}.."
        f"{args.first_seed + args.runs - 1}, {args.rooms} random rooms each, unknown start "
        "(uniform π), online forward decoder. 40 states, 32 symbols per code book. "
        f"Training sets: 5 runs × 15 rooms (seeds 10000..10004) and {args.episodes} runs × "
        f"{args.episode_rooms} rooms (seeds 10000..{10_000 + args.episodes - 1}); online "
        f"refinement on {args.episodes} new ones (seeds {10_000 + args.episodes}.."
        f"{10_000 + 2 * args.episodes - 1}).",
        "",
        "Relocalised: correct (dual: trusted and correct) for 10 consecutive steps; rate with "
        "Clopper-Pearson 95% interval; steps: median [IQR] over the relocalised runs. "
        "Accuracies and errors: mean over runs [95% t interval].",
        "",
        "| training | HMM | relocalised | steps to relocalise | online state acc. | "
        "Viterbi state acc. | trusted share | trusted precision (online) | "
        "position error [m] | train [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, r in res.items():
        name, kind = label.rsplit(" ", 1)
        lo, hi = r["relocalised_ci"]
        iqr = r["steps_iqr"]
        steps = f"{r['steps_median']:.0f} [{iqr[0]:.0f}, {iqr[1]:.0f}]" if iqr else "–"
        trusted = ci(r["trusted"]) if kind == "dual" else "1 (all)"
        prec = ci(r["trusted_precision"]) if kind == "dual" else "–"
        train_s = doc["train_seconds"].get(label)
        lines.append(
            f"| {name} | {kind} | {r['relocalised']}/{r['runs']} = {r['relocalised_rate']:.2f} "
            f"[{lo:.2f}, {hi:.2f}] | {steps} | {ci(r['online_acc'])} | "
            f"{ci(r['smoothed_acc'])} | {trusted} | {prec} | {ci(r['pose_err'])} | "
            f"{'–' if train_s is None else f'{train_s:.1f}'} |"
        )
    odo = next(iter(res.values()))["odometry_err"]
    lines += [
        "",
        f"Odometry with no initial information (started at the centre of the flat): "
        f"position error {ci(odo)} m.",
        "",
    ]
    lines += [
        "",
        "Paired over runs (two-sided sign test; wins = Baum-Welch higher):",
        "",
        "| comparison | wins | losses | ties | p |",
        "|---|---|---|---|---|",
    ]
    for k, v in doc["paired"].items():
        lines.append(f"| {k} | {v['wins']} | {v['losses']} | {v['ties']} | {v['p']:.3g} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
