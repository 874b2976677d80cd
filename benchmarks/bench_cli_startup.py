"""The ``slamkit`` command as a whole process against PythonRobotics' FastSLAM 1.0 script.

Times, each as its own process and interleaved round by round (so a busy spell of a shared
machine falls on all of them): ``slamkit --help``, ``slamkit methods``, ``slamkit run fastslam1
--dataset sim-pythonrobotics`` (100 particles, 500 steps of 0.1 s, 8 landmarks; it also scores
the run), the same with ``--plot`` (which draws its figure), and PythonRobotics'
``SLAM/FastSLAM1/fast_slam1.py`` (the same scenario: N_PARTICLE = 100, SIM_TIME = 50 s at
DT = 0.1 s), run headless (``show_animation`` False, ``MPLBACKEND=Agg``).

Each command runs once before the rounds, with bytecode caching on (``PYTHONDONTWRITEBYTECODE``
is left out of the children's environment), so the rounds are second runs with warm file and
bytecode caches, as a user's are. Reported: the median wall and CPU (user + system, of the
child) seconds per command, and PythonRobotics' over each. With ``--importtime`` the slowest
imports of each ``slamkit`` command (``python -X importtime``, cumulative) are listed too.

Usage::

    python benchmarks/bench_cli_startup.py PATH/TO/fast_slam1.py [--rounds 5] [--importtime]

``PATH/TO/fast_slam1.py`` is a copy of the script; the folder holding its ``utils`` package (the
repository's root, or the script's own folder) is found upwards from it and put on the child's
``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def _revision() -> str:
    here = Path(__file__).resolve().parent
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=here
    ).stdout.strip()
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "slamkit"], cwd=here)
    return (head or "unknown") + ("+dirty" if dirty.returncode else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("script", type=Path, help="PythonRobotics' SLAM/FastSLAM1/fast_slam1.py")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    ap.add_argument("--importtime", action="store_true", help="list the slowest imports too")
    args = ap.parse_args()
    script = args.script.resolve()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["MPLBACKEND"] = "Agg"
    pr_env = {
        **env,
        "PYTHONPATH": os.pathsep.join(
            p for p in (str(_utils_root(script)), env.get("PYTHONPATH", "")) if p
        ),
    }
    out = Path(tempfile.mkdtemp(prefix="bench-cli-"))
    slamkit = [sys.executable, "-m", "slamkit.cli"]
    run = "slamkit run fastslam1 --dataset sim-pythonrobotics"
    pr = "PythonRobotics fast_slam1.py"
    run_args = [*run.split()[1:], "--out", str(out / "run")]
    commands = {
        "slamkit --help": ([*slamkit, "--help"], env),
        "slamkit methods": ([*slamkit, "methods"], env),
        run: ([*slamkit, *run_args], env),
        f"{run} --plot": ([*slamkit, *run_args, "--plot"], env),
        pr: ([sys.executable, "-c", PR_DRIVER, str(script)], pr_env),
    }
    scenario = ""
    for name, (argv, e) in commands.items():  # warm-up
        _, _, err = _timed(argv, e)
        if name == pr:
            scenario = err.strip().splitlines()[0]
    wall: dict[str, list[float]] = {name: [] for name in commands}
    cpu: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(args.rounds):
        for name, (argv, e) in commands.items():
            w, c, _ = _timed(argv, e)
            wall[name].append(w)
            cpu[name].append(c)

    print("# slamkit start-up and PythonRobotics FastSLAM 1.0, whole processes\n")
    print(
        f"- command: `python benchmarks/bench_cli_startup.py {args.script} "
        f"--rounds {args.rounds}{' --importtime' if args.importtime else ''}`"
    )
    print(
        f"- date: {dt.datetime.now().isoformat(timespec='seconds')}; revision {_revision()}; "
        f"Python {platform.python_version()}; load average "
        f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} at the end"
    )
    print(f"- PythonRobotics: {scenario}; slamkit: 100 particles, 500 steps (defaults)")
    print(
        f"- {args.rounds} interleaved rounds after one warm-up run of each; medians; output to "
        "pipes (no progress bar), bytecode cached\n"
    )
    print("| command | wall s | CPU s | PythonRobotics / this (wall) | (CPU) |")
    print("|---|---:|---:|---:|---:|")
    for name in commands:
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        rw = statistics.median(wall[pr]) / w
        rc = statistics.median(cpu[pr]) / c
        print(f"| `{name}` | {w:.2f} | {c:.2f} | {rw:.1f}× | {rc:.1f}× |")
    ratios = [p / s for p, s in zip(wall[pr], wall[run], strict=True)]
    print(
        f"\nPer round, PythonRobotics / slamkit run (wall): "
        f"{', '.join(f'{r:.1f}×' for r in ratios)}"
    )
    if args.importtime:
        for name, (argv, e) in commands.items():
            if not name.startswith("slamkit"):
                continue
            print(f"\nslowest imports of `{name}` (cumulative s, one run):\n")
            for seconds, module in _importtime(argv, e, 12):
                print(f"    {seconds:6.3f}  {module}")


if __name__ == "__main__":
    main()
