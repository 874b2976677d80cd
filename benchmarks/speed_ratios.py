"""Every speed ratio slamkit promises, each against its baseline measured in the same command.

1. **Whole processes** against PythonRobotics' ``SLAM/FastSLAM1/fast_slam1.py`` (100 particles,
   50 s at DT = 0.1 s, run headless: ``show_animation`` False, ``MPLBACKEND=Agg``), each its own
   process, interleaved round by round so a busy spell of a shared machine falls on all of them:
   ``slamkit --help``, ``slamkit methods``, ``slamkit run fastslam1 --dataset
   sim-pythonrobotics`` (the same scenario: 100 particles, 500 steps, 8 landmarks; it also scores
   the run), the same with ``--plot`` (its figure drawn), and the README's main command
   ``slamkit compare --dataset plaza1`` (every method at its defaults, one run, two workers).
   Each runs once before the rounds with bytecode caching on, so the rounds are second runs with
   warm caches, as a user's are. Reported: median wall and CPU (user + system of the child and
   its workers) seconds, and PythonRobotics' over each (the main command: each over
   PythonRobotics'). With ``--importtime`` the slowest imports of each ``slamkit`` command
   (``python -X importtime``, cumulative) are listed too.
2. **iSAM2 against a bare GTSAM loop** on Plaza1, in this process: slamkit's ``isam2`` at its
   defaults, then :func:`slamkit.smoothing.isam2.replay_bare` on the very updates it made (one
   ``ISAM2.update`` per batch, GTSAM's default ``ISAM2Params``); CPU seconds, interleaved, and
   how far the final estimate is from batch SAM's.
3. **Hf SLAM against UFastSLAM** on sim-floor at 30 particles, in this process, interleaved
   runs on the same Log and seeds; CPU seconds.

Usage::

    python benchmarks/speed_ratios.py PATH/TO/fast_slam1.py [--rounds 3] [--importtime]
                                      [--out benchmarks/results/speed-ratios.md]

``PATH/TO/fast_slam1.py`` is a copy of the script; the folder holding its ``utils`` package (the
repository's root, or the script's own folder) is found upwards from it and put on the child's
``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from slamkit.experiments.benchstamp import repository_root, stamp

ROOT = repository_root()

#: runs PythonRobotics' script headless: imported as a module, animation off, then main()
PR_DRIVER = (
    "import importlib.util, sys\n"
    "spec = importlib.util.spec_from_file_location('fast_slam1', sys.argv[1])\n"
    "m = importlib.util.module_from_spec(spec)\n"
    "spec.loader.exec_module(m)\n"
    "m.show_animation = False\n"
    "print(f'N_PARTICLE={m.N_PARTICLE} SIM_TIME={m.SIM_TIME} DT={m.DT}', file=sys.stderr)\n"
    "m.main()\n"
)


def _utils_root(script: Path) -> Path:
    for folder in [script.parent, *script.parents]:
        if (folder / "utils" / "angle.py").is_file():
            return folder
    raise SystemExit(f"{script}: no utils/angle.py in its folder or above (PythonRobotics' root)")


def _timed(argv: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """Wall and CPU seconds of one child process, and its stderr (which must succeed)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(
        argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}):\n{done.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stderr


def _importtime(argv: list[str], env: dict[str, str], top: int) -> list[tuple[float, str]]:
    """The ``top`` largest cumulative import times [s] of ``argv`` (a Python command)."""
    done = subprocess.run(
        [argv[0], "-X", "importtime", *argv[1:]],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    rows = []
    for line in done.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            _, cumulative, name = line[len("import time:") :].split("|")
            if cumulative.strip().isdigit():
                rows.append((int(cumulative) / 1e6, name.rstrip()))
    return sorted(rows, reverse=True)[:top]


def _cpu(fn: Callable[[], Any]) -> tuple[float, Any]:
    """CPU seconds of ``fn()`` in this process, and its value."""
    c0 = time.process_time()
    out = fn()
    return time.process_time() - c0, out


def processes(script: Path, rounds: int, importtime: bool) -> list[str]:
    """Section 1: the whole-process commands against PythonRobotics' script."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["MPLBACKEND"] = "Agg"
    pr_env = {
        **env,
        "PYTHONPATH": os.pathsep.join(
            p for p in (str(_utils_root(script)), env.get("PYTHONPATH", "")) if p
        ),
    }
    out = Path(tempfile.mkdtemp(prefix="bench-speed-"))
    slamkit = [sys.executable, "-m", "slamkit.cli"]
    run = "slamkit run fastslam1 --dataset sim-pythonrobotics"
    main_cmd = "slamkit compare --dataset plaza1"
    pr = "PythonRobotics fast_slam1.py"
    run_args = [*run.split()[1:], "--out", str(out / "run")]
    commands = {
        "slamkit --help": ([*slamkit, "--help"], env),
        "slamkit methods": ([*slamkit, "methods"], env),
        run: ([*slamkit, *run_args], env),
        f"{run} --plot": ([*slamkit, *run_args, "--plot"], env),
        main_cmd: ([*slamkit, *main_cmd.split()[1:], "--no-progress", "--out", ""], env),
        pr: ([sys.executable, "-c", PR_DRIVER, str(script)], pr_env),
    }
    scenario = ""
    wall: dict[str, list[float]] = {name: [] for name in commands}
    cpu: dict[str, list[float]] = {name: [] for name in commands}
    for r in range(rounds + 1):  # round 0 warms the caches
        for name, (argv, e) in commands.items():
            if name == main_cmd:  # a fresh folder each time: a rerun would find its runs done
                argv = [*argv[:-1], str(out / f"compare-{r}")]
            w, c, err = _timed(argv, e)
            if name == pr and not scenario:
                scenario = err.strip().splitlines()[0]
            if r:
                wall[name].append(w)
                cpu[name].append(c)
    lines = [
        "## 1. Whole processes against PythonRobotics' FastSLAM 1.0",
        "",
        f"PythonRobotics: {scenario}; slamkit run: 100 particles, 500 steps (defaults). "
        f"{rounds} interleaved rounds after one warm-up run of each; medians; output to pipes "
        "(no progress bar), bytecode cached.",
        "",
        "| command | wall s | CPU s | PythonRobotics / this (wall) | (CPU) |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in commands:
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        rw = statistics.median(wall[pr]) / w
        rc = statistics.median(cpu[pr]) / c
        lines.append(f"| `{name}` | {w:.2f} | {c:.2f} | {rw:.2f}× | {rc:.2f}× |")
    per_round = [m / p for m, p in zip(wall[main_cmd], wall[pr], strict=True)]
    lines += [
        "",
        f"`{main_cmd}` over one PythonRobotics run (wall), per round: "
        + ", ".join(f"{x:.2f}×" for x in per_round),
        f"PythonRobotics over `{run}` (wall), per round: "
        + ", ".join(f"{p / s:.1f}×" for p, s in zip(wall[pr], wall[run], strict=True)),
    ]
    if importtime:
        for name, (argv, e) in commands.items():
            if name.startswith("slamkit") and name != main_cmd:
                lines += ["", f"slowest imports of `{name}` (cumulative s, one run):", ""]
                lines += [f"    {sec:6.3f}  {mod}" for sec, mod in _importtime(argv, e, 12)]
    return lines


def isam2_against_bare(rounds: int) -> list[str]:
    """Section 2: slamkit's iSAM2 against GTSAM alone on the same updates (Plaza1)."""
    import numpy as np

    from slamkit.datasets import load
    from slamkit.evaluation import evaluate
    from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
    from slamkit.smoothing.isam2 import Update, replay_bare

    log = load("plaza1")
    ours: list[float] = []
    bare: list[float] = []
    est = None
    for _ in range(rounds):
        updates: list[Update] = []
        c, est = _cpu(lambda u=updates: isam2(log, Isam2Config(), record=u))
        ours.append(c)
        c, _ = _cpu(lambda u=updates: replay_bare(u))
        bare.append(c)
        del updates
    assert est is not None
    ref = sam(log, SamConfig())
    apart = float(np.linalg.norm(est.poses[:, :2] - ref.poses[:, :2], axis=1).max())
    assert est.online_poses is not None
    now = dataclasses.replace(est, poses=est.online_poses, pose_covariances=None)
    online = evaluate(now, log).values["ate_mean"]
    ratio = statistics.median(ours) / statistics.median(bare)
    return [
        "## 2. iSAM2 against a bare GTSAM loop (Plaza1, in this process)",
        "",
        "slamkit's `isam2` at its defaults, then GTSAM alone on the updates it made (one "
        "`ISAM2.update` per batch, default `ISAM2Params`); CPU seconds, medians of "
        f"{rounds} interleaved rounds.",
        "",
        "| | CPU s |",
        "|---|---:|",
        f"| slamkit isam2 | {statistics.median(ours):.2f} |",
        f"| bare GTSAM loop | {statistics.median(bare):.2f} |",
        f"| **ratio** | **{ratio:.2f}×** |",
        "",
        f"Final estimate against batch SAM's: every pose within {100 * apart:.3f} cm; online "
        f"(each pose as its update left it) ATE mean {online:.3f} m.",
    ]


def hfslam_against_ufastslam(rounds: int) -> list[str]:
    """Section 3: Hf SLAM against UFastSLAM on sim-floor at 30 particles."""
    from slamkit.datasets import load
    from slamkit.experiments.methods import run_method

    log = load("sim-floor", seed=0)
    cpu: dict[str, list[float]] = {"ufastslam": [], "hfslam": []}
    for r in range(rounds + 1):  # round 0 compiles the kernels
        for name in cpu:
            c, _ = _cpu(lambda n=name, s=r: run_method(n, log, s, {"particles": 30}))
            if r:
                cpu[name].append(c)
    med = {k: statistics.median(v) for k, v in cpu.items()}
    return [
        "## 3. Hf SLAM against UFastSLAM (sim-floor, 30 particles, in this process)",
        "",
        f"Defaults otherwise; CPU seconds, medians of {rounds} interleaved rounds (seeds 1..) "
        "after one that compiles the kernels.",
        "",
        "| | CPU s |",
        "|---|---:|",
        f"| ufastslam | {med['ufastslam']:.2f} |",
        f"| hfslam | {med['hfslam']:.2f} |",
        f"| **ratio** | **{med['hfslam'] / med['ufastslam']:.2f}×** |",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("script", type=Path, help="PythonRobotics' SLAM/FastSLAM1/fast_slam1.py")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--importtime", action="store_true", help="list the slowest imports too")
    ap.add_argument("--only", nargs="*", default=["processes", "isam2", "hfslam"])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "speed-ratios.md")
    args = ap.parse_args()
    header = stamp(["python", *sys.argv], ROOT).header()
    lines = [
        header,
        "",
        "# Speed ratios, each against its baseline in the same command",
        "",
        f"Python {platform.python_version()}, {os.cpu_count()} cores; load average "
        f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} at the start.",
    ]
    sections = {
        "processes": lambda: processes(args.script.resolve(), args.rounds, args.importtime),
        "isam2": lambda: isam2_against_bare(args.rounds),
        "hfslam": lambda: hfslam_against_ufastslam(args.rounds),
    }
    for name in args.only:
        lines += ["", *sections[name]()]
        print("\n".join(lines), flush=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
