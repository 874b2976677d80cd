"""Benchmark of the unscented filters against FastSLAM 2.0 (issue 6).

Parts (each writes ``benchmarks/results/unscented-<part>.md`` and ``.json`` with the command and
date):

- ``floor``: sim-floor, FastSLAM 2.0 / UFastSLAM / IUFastSLAM / Hf SLAM at 10, 30, 50 particles,
  ATE RMSE and wall time per run (seed 000 Table 2); ``--extra`` adds the ablation rows.
- ``speed``: UFastSLAM / IUFastSLAM / Hf SLAM now (compiled kernels, ``backend="numba"``, and the
  numpy reference, ``backend="numpy"``) against the code at ``--baseline`` (loaded from
  ``git show``), interleaved in one process: speed-up ratios, absolute wall and CPU seconds, and
  the largest pose difference between the two backends of the current code.
- ``profile``: where the CPU time of one sim-floor run goes (Hf SLAM, IUFastSLAM; the functions
  the filters call, wrapped with ``time.process_time``), and the proposal and the cuckoo-search
  fitness alone, compiled against numpy on the same inputs (minimum of repeats).
- ``webmap``: sim-webmap, first 20 s, 100 particles, base noise and noise inflated 1.5-4×
  (seed 001 Table I, Fig. 2).
- ``misspec``: Hf SLAM and UFastSLAM started with R × 4 and R / 4 on sim-floor; R over the run.
- ``anees``: ANEES over time, UFastSLAM and IUFastSLAM, 100 and 500 particles (seed 001 Fig. 3).

``--train-ifls`` trains the Hf SLAM fuzzy systems on sim-floor runs with seeds 1000-1001 (never
evaluation seeds, which are 0..runs-1) and writes ``slamkit/filtering/data/ifls_sim_floor.npz``.

``--tag`` is appended to the result file names (``unscented-<part><tag>.md``) so that a run does
not overwrite another's.

Usage: ``python benchmarks/bench_unscented.py --part floor --runs 10``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

from slamkit.datasets import load
from slamkit.datasets.simulator import SimConfig, simulate
from slamkit.datasets.worlds import webmap_world
from slamkit.evaluation import anees, chi2_bounds, evaluate
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head as log_head
from slamkit.filtering.hfslam import DEFAULT_IFLS_FILE, HfSLAMConfig, train_hfslam_ifls
from slamkit.filtering.ifls import save_ifls
from slamkit.plotting import plot_noise_adaptation
from slamkit.types import Log

RESULTS = Path(__file__).parent / "results"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
METHODS = ("fastslam2", "ufastslam", "iufastslam", "hfslam")
#: Extra rows: (label, method, options) — the non-default joint proposal, Hf SLAM ablations.
FLOOR_EXTRA: tuple[tuple[str, str, dict[str, object]], ...] = (
    ("ufastslam joint", "ufastslam", {"proposal_mode": "joint"}),
    ("hfslam no-cso", "hfslam", {"cso": False}),
    ("hfslam no-ifls", "hfslam", {"ifls": False}),
)
TRAIN_SEEDS = (1000, 1001)
#: suffix of the result files (``--tag``)
TAG = ""


#: the git revision of the code this process imported (read once, at the start)
CODE_REV = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parents[1],
                          capture_output=True, text=True).stdout.strip() + (
    " (+ uncommitted changes)" if subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "slamkit"],
                                                 cwd=Path(__file__).resolve().parents[1]).returncode else ""
)  # fmt: skip


def _stamp() -> dict[str, str]:
    return {"command": " ".join(["python", *sys.argv]), "date": dt.datetime.now().isoformat(),
            "code": CODE_REV}  # fmt: skip


def _write(part: str, md: str, data: dict) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    head = _stamp()
    (RESULTS / f"unscented-{part}{TAG}.md").write_text(
        f"# unscented benchmark: {part}\n\nCommand: `{head['command']}`  \nDate: {head['date']}  \n"
        f"Code: git {head['code']}\n\n" + md
    )
    (RESULTS / f"unscented-{part}{TAG}.json").write_text(json.dumps({**head, **data}, indent=1))


def train(out: Path = DEFAULT_IFLS_FILE) -> None:
    logs = [load("sim-floor", seed=s) for s in TRAIN_SEEDS]
    systems, costs = train_hfslam_ifls(logs, np.random.default_rng(7), HfSLAMConfig(particles=10))
    save_ifls(systems, out)
    print(f"wrote {out}; cost first/last epoch: {[(c[0], c[-1]) for c in costs]}")


def _run(name: str, log: Log, seed: int, opts: dict) -> tuple[dict, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    est = run_method(name, log, seed=seed, options=opts)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return evaluate(est, log).to_dict() | {"params": est.params, "cpu_s": cpu}, wall


def _warmup() -> None:
    """Load (or compile) the numba kernels and import everything the runs touch, untimed."""
    log = load("sim-floor", seed=0)
    for m in METHODS:
        run_method(m, log, seed=0, options={"particles": 2})


def _summary(vals: list[float]) -> str:
    a = np.asarray(vals, dtype=float)
    return f"{a.mean():.4f} ± {a.std(ddof=1) if len(a) > 1 else 0:.4f}"


def part_floor(runs: int, particles: tuple[int, ...], extra: bool = False) -> None:
    """Seeds in the outer loop, so that the table holds the same number of runs in every cell
    when the sweep is cut short (it is rewritten after every seed)."""
    labels: list[tuple[str, str, dict[str, object]]] = [(m, m, {}) for m in METHODS]
    if extra:
        labels += list(FLOOR_EXTRA)
    data: dict[str, dict[str, list[float]]] = {
        f"{label}/{n}": {"ate_rmse": [], "wall_s": [], "cpu_s": []}
        for n in particles
        for label, _, _ in labels
    }
    _warmup()
    load0 = os.getloadavg()
    for s in range(runs):
        log = load("sim-floor", seed=s)
        for n in particles:
            for label, m, opts in labels:
                r, w = _run(m, log, s, {"particles": n, **opts})
                data[f"{label}/{n}"]["ate_rmse"].append(r["ate_rmse"])
                data[f"{label}/{n}"]["wall_s"].append(w)
                data[f"{label}/{n}"]["cpu_s"].append(r["cpu_s"])
        rows = []
        for n in particles:
            for label, _, _ in labels:
                d = data[f"{label}/{n}"]
                rmse, walls, cpus = d["ate_rmse"], d["wall_s"], d["cpu_s"]
                rows.append(f"| {n} | {label} | {len(rmse)} | {_summary(rmse)} | "
                            f"{np.median(rmse):.4f} | {_summary(walls)} | {max(walls):.2f} | "
                            f"{_summary(cpus)} | {max(cpus):.2f} |")  # fmt: skip
        loads = f"load average (1 min) at the start {load0[0]:.1f}, now {os.getloadavg()[0]:.1f}"
        _write("floor", _floor_md(s + 1, rows, loads), {"runs_done": s + 1, **data})
        print(f"seed {s} done", flush=True)


def _floor_md(runs: int, rows: list[str], loads: str) -> str:
    return (f"sim-floor, {runs} seeded runs per cell (seeds 0..{runs - 1}), aligned ATE RMSE of "
            "position; wall = the whole run in this process (`run_method`), on the shared 2-core "
            f"machine ({loads}; other sessions were running); CPU = the process's CPU time over "
            "the run (`time.process_time`), which the other sessions' load inflates far less "
            "than the wall time.\n"
            "Paper (seed 000 Table 2, 30 particles): FastSLAM 0.735, UFastSLAM 0.519, Hf SLAM "
            "0.198 m; runtimes 38.2 / 36.7 / 35.2 s.\n\n"
            "| particles | method | runs | ATE RMSE [m] mean ± sd | median | wall [s] mean ± sd | "
            "max wall | CPU [s] mean ± sd | max CPU |\n|---|---|---|---|---|---|---|---|---|\n"
            + "\n".join(rows) + "\n")  # fmt: skip


def _load_baseline(rev: str) -> dict[str, types.ModuleType]:
    """The unscented filters at git revision ``rev`` as separate modules (their imports of each
    other redirected), for a speed ratio in the same process."""
    mods: dict[str, types.ModuleType] = {}
    root = Path(__file__).resolve().parents[1]
    for name in ("unscented", "cuckoo", "_ukf_kernels", "ufastslam", "hfslam"):
        if subprocess.run(["git", "cat-file", "-e", f"{rev}:slamkit/filtering/{name}.py"],
                          cwd=root, capture_output=True).returncode:  # fmt: skip
            continue  # not in that revision
        src = subprocess.run(["git", "show", f"{rev}:slamkit/filtering/{name}.py"], cwd=root,
                             capture_output=True, text=True, check=True).stdout  # fmt: skip
        for dep in mods:
            src = src.replace(f"slamkit.filtering.{dep} import", f"_baseline_{dep} import")
        mod = types.ModuleType(f"_baseline_{name}")
        mod.__file__ = str(root / "slamkit" / "filtering" / f"{name}.py")
        sys.modules[mod.__name__] = mod  # dataclasses look their module up
        exec(compile(src, f"{name}.py@{rev}", "exec"), mod.__dict__)
        mods[name] = mod
    return mods


def part_speed(runs: int, particles: tuple[int, ...], rev: str) -> None:
    """Current code, compiled kernels and numpy reference, against the code at ``rev``,
    interleaved per seed in one process."""
    from slamkit.filtering import hfslam as cur_hf
    from slamkit.filtering import ufastslam as cur_uf

    base = _load_baseline(rev)
    buf, bhf = base["ufastslam"], base["hfslam"]
    variants = {
        "ufastslam": (lambda mod, n, **kw: mod.UFastSLAMConfig(particles=n, **kw), buf, cur_uf,
                      "run_ufastslam"),
        "iufastslam": (lambda mod, n, **kw: mod.UFastSLAMConfig(particles=n, iterations=3, **kw),
                       buf, cur_uf, "run_ufastslam"),
        "hfslam": (lambda mod, n, **kw: mod.HfSLAMConfig(particles=n, **kw), bhf, cur_hf,
                   "run_hfslam"),
    }  # fmt: skip
    logs = [load("sim-floor", seed=s) for s in range(runs)]
    kinds = ("baseline", "numpy", "numba")
    rows, data = [], {}
    _warmup()
    load0 = os.getloadavg()
    for n in particles:
        for name, (make, bmod, cmod, fn) in variants.items():
            rec: dict[str, dict[str, list[float]]] = {
                k: {"wall_s": [], "cpu_s": [], "ate_rmse": []} for k in kinds
            }
            diffs = []
            for s, log in enumerate(logs):  # interleaved: all three see the same machine load
                poses = {}
                for kind in kinds:
                    mod = bmod if kind == "baseline" else cmod
                    cfg = make(mod, n) if kind == "baseline" else make(mod, n, backend=kind)
                    t0, c0 = time.perf_counter(), time.process_time()
                    est = getattr(mod, fn)(log, np.random.default_rng(s), cfg)
                    rec[kind]["wall_s"].append(time.perf_counter() - t0)
                    rec[kind]["cpu_s"].append(time.process_time() - c0)
                    rec[kind]["ate_rmse"].append(float(evaluate(est, log).to_dict()["ate_rmse"]))
                    poses[kind] = est.poses
                diffs.append(float(np.abs(poses["numba"] - poses["numpy"]).max()))
            data[f"{name}/{n}"] = {**rec, "max_pose_diff_numba_numpy": diffs}
            w = {k: np.asarray(rec[k]["wall_s"]) for k in kinds}
            c = {k: np.asarray(rec[k]["cpu_s"]) for k in kinds}
            rows.append(f"| {n} | {name} | {np.median(c['baseline']):.2f} | "
                        f"{np.median(c['numpy']):.2f} | {np.median(c['numba']):.2f} | "
                        f"{np.median(c['numpy'] / c['numba']):.2f}× | "
                        f"{np.median(c['baseline'] / c['numba']):.2f}× | "
                        f"{np.median(w['numpy']):.2f} | {np.median(w['numba']):.2f} | "
                        f"{w['numba'].max():.2f} | {np.median(w['numpy'] / w['numba']):.2f}× | "
                        f"{max(diffs):.1e} | {_summary(rec['numpy']['ate_rmse'])} | "
                        f"{_summary(rec['numba']['ate_rmse'])} |")  # fmt: skip
            print(rows[-1], flush=True)
    md = (f"sim-floor seeds 0..{runs - 1}; three variants run interleaved per seed in one process "
          f"on the shared 2-core machine: baseline = the unscented filters at git {rev}; numpy = "
          "the working tree with `backend=\"numpy\"` (the reference path); numba = the working "
          "tree with `backend=\"numba\"` (compiled per-particle kernels, the default). Wall "
          "times were taken under load from other sessions (load average (1 min) at the start "
          f"{load0[0]:.1f}, at the end {os.getloadavg()[0]:.1f}); CPU s = `time.process_time` of "
          "the run, less inflated by the load; ratios are medians of per-seed ratios. The kernels "
          "are compiled (cached on disk) before the first timed run. max |Δpose| = the largest "
          "difference of the trajectories of numba and numpy on the same random numbers (Hf "
          "SLAM's cuckoo search flips near-ties of its greedy replacement on 10⁻¹⁰ differences, "
          "after which the runs part: there the ATE columns are the comparison).\n\n"
          "| particles | method | baseline CPU s | numpy CPU s | numba CPU s | CPU speed-up "
          "numpy/numba | CPU speed-up baseline/numba | numpy wall s | numba wall s | max numba "
          "wall s | wall speed-up numpy/numba | max \\|Δpose\\| | ATE RMSE numpy | ATE RMSE "
          "numba |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
          + "\n".join(rows) + "\n")  # fmt: skip
    _write("speed", md, data)


def _profile_run(method: str, n: int) -> tuple[float, dict[str, float]]:
    """CPU seconds of one sim-floor run (seed 0) and of the functions it calls, by wrapping the
    names the filter modules look up."""
    import collections

    import slamkit.filtering.hfslam as hf
    import slamkit.filtering.ufastslam as uf

    acc: collections.Counter[str] = collections.Counter()
    saved: list[tuple[object, str, object]] = []

    def wrap(mod: object, name: str, label: str) -> None:
        f = getattr(mod, name)
        saved.append((mod, name, f))

        def g(*a: object, **k: object) -> object:
            c0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                acc[label] += time.process_time() - c0

        setattr(mod, name, g)

    if method == "hfslam":
        for name in ("cuckoo_search", "proposal", "observe_landmarks", "predict", "sample_poses"):
            wrap(hf, name, name)
        wrap(hf.HfSLAMRunner, "_adapt", "noise adaptation (IFLS)")
    else:
        for name in ("proposal", "observe_landmarks", "predict", "sample_poses"):
            wrap(uf, name, name)
    log = load("sim-floor", seed=0)
    try:
        run_method(method, log, seed=0, options={"particles": n})
        acc.clear()
        c0 = time.process_time()
        run_method(method, log, seed=0, options={"particles": n})
        total = time.process_time() - c0
    finally:
        for mod, name, f in saved:
            setattr(mod, name, f)
    return total, dict(acc)


def _min_time(f: object, reps: int = 200, rounds: int = 7) -> float:
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(reps):
            f()  # type: ignore[operator]
        best = min(best, (time.perf_counter() - t0) / reps)
    return float(best)


def part_profile(particles: tuple[int, ...]) -> None:
    import slamkit.filtering.ufastslam as uf
    from slamkit.filtering import _ukf_kernels as kern

    _warmup()
    load0 = os.getloadavg()
    rows, data = [], {}
    for method in ("iufastslam", "hfslam"):
        for n in particles:
            total, parts = _profile_run(method, n)
            data[f"{method}/{n}"] = {"total_cpu_s": total, **parts}
            cells = ", ".join(f"{k} {v:.3f} ({v / total:.0%})"
                              for k, v in sorted(parts.items(), key=lambda kv: -kv[1]))  # fmt: skip
            rows.append(f"| {method} | {n} | {total:.3f} | {cells}, rest "
                        f"{total - sum(parts.values()):.3f} |")  # fmt: skip
            print(rows[-1], flush=True)
    # the proposal of one step with 17 observations of mapped landmarks, 50 particles
    cap: list[tuple] = []
    orig = uf.proposal

    def spy(st, cols, *a):  # type: ignore[no-untyped-def]
        if not cap and len(cols) >= 15 and bool(st.seen[:, cols].all()):
            cap.append((st, cols, *a))
        return orig(st, cols, *a)

    log = load("sim-floor", seed=0)
    micro = []
    for method in ("ufastslam", "iufastslam"):
        cap.clear()
        uf.proposal = spy  # type: ignore[assignment]
        try:
            run_method(method, log, seed=0, options={"particles": 50})
        finally:
            uf.proposal = orig  # type: ignore[assignment]
        st, cols, z, R, sensor, us, it, pn, mode = cap[0]
        t = {}
        for backend in ("numpy", "numba"):
            u2 = dataclasses.replace(us, backend=backend)
            args = (st, cols, z, R, sensor, u2, it, pn, mode)
            t[backend] = _min_time(lambda args=args: orig(*args))
        micro.append(f"| proposal, {method} | N = {len(st.x)}, J = {len(cols)} | "
                     f"{t['numpy'] * 1e3:.3f} ms | {t['numba'] * 1e3:.3f} ms | "
                     f"{t['numpy'] / t['numba']:.1f}× |")  # fmt: skip
        data[f"proposal/{method}"] = t
    rng = np.random.default_rng(0)
    N, J = 50, 17
    poses = np.column_stack([rng.normal(0, 2, (N, 2)), rng.uniform(-np.pi, np.pi, N)])
    mx, my = rng.uniform(-8, 8, (N, J)), rng.uniform(-8, 8, (N, J))
    w = np.ones((N, J))
    zr, zb = rng.uniform(1, 9, J), rng.uniform(-np.pi, np.pi, J)
    i00, i01, i11 = np.full(J, 25.0), np.zeros(J), np.full(J, 400.0)
    off = np.zeros(3)

    def fit_numpy() -> np.ndarray:  # the expression of hfslam's log_f
        dx, dy = mx - poses[:, None, 0], my - poses[:, None, 1]
        nr = zr - np.hypot(dx, dy)
        nb = uf._wrap_residual(zb - np.arctan2(dy, dx) + poses[:, None, 2])
        return -0.5 * ((nr * nr * i00 + nr * nb * i01 + nb * nb * i11) * w).sum(-1)

    def fit_numba() -> np.ndarray:
        return kern.br_log_fitness(poses, mx, my, w, i00, i01, i11, zr, zb, off, False)

    fit_numba()
    tf = {"numpy": _min_time(fit_numpy, 500), "numba": _min_time(fit_numba, 500)}
    data["fitness"] = tf
    micro.append(f"| cuckoo fitness (eq. 54) | N = {N}, J = {J} | {tf['numpy'] * 1e6:.1f} µs | "
                 f"{tf['numba'] * 1e6:.1f} µs | {tf['numpy'] / tf['numba']:.1f}× |")  # fmt: skip
    md = ("One sim-floor run (seed 0) per row, default backend (numba kernels), on the shared "
          f"2-core machine under load (load average (1 min) at the start {load0[0]:.1f}, at the "
          f"end {os.getloadavg()[0]:.1f}). CPU seconds (`time.process_time`) of the run and of the "
          "functions the filter calls (wrapped; `cuckoo_search` includes its fitness "
          "calls).\n\n| method | particles | total CPU s | CPU s per function |\n|---|---|---|---|\n"
          + "\n".join(rows) + "\n\nOne call on the same inputs, numpy against compiled (minimum "
          "over 7 rounds of repeats, wall):\n\n| what | size | numpy | numba | ratio |\n"
          "|---|---|---|---|---|\n" + "\n".join(micro) + "\n")  # fmt: skip
    _write("profile", md, data)


def _webmap_log(seed: int, scale: float, seconds: float = 20.0) -> Log:
    w = webmap_world(SHARED)
    sens = dataclasses.replace(
        w.sensor,
        sigma_range=w.sensor.sigma_range * scale,
        sigma_bearing=w.sensor.sigma_bearing * scale,
    )
    cs = w.control_sigmas
    w = dataclasses.replace(w, sensor=sens, control_sigmas=(cs[0] * scale, cs[1] * scale))
    log = simulate(w, np.random.default_rng(seed), SimConfig(), seed=seed)
    k = int(np.searchsorted(log.times, log.times[0] + seconds, side="right"))
    return log_head(log, k - 1)  # the k poses stamped up to times[0] + seconds


def part_webmap(runs: int, scales: tuple[float, ...], particles: int = 100) -> None:
    rows, data = [], {}
    ifls_file = RESULTS / "ifls-sim-webmap.npz"
    if not ifls_file.exists():  # train on webmap seeds that are not evaluation seeds
        tr = [_webmap_log(s, 1.0) for s in TRAIN_SEEDS]
        systems, _ = train_hfslam_ifls(tr, np.random.default_rng(7), HfSLAMConfig(particles=10))
        save_ifls(systems, ifls_file)
    for sc in scales:
        logs = [_webmap_log(s, sc) for s in range(runs)]
        for m in METHODS:
            opts: dict = {"particles": particles, "resample_threshold": 0.75}
            if m == "hfslam":
                opts["ifls_params"] = str(ifls_file)
            err, walls = [], []
            for s, log in enumerate(logs):
                r, w = _run(m, log, s, opts)
                err.append(r["ate_abs_mean"])
                walls.append(w)
            data[f"{m}/{sc}"] = {"ate_abs_mean": err, "wall_s": walls}
            rows.append(f"| {sc} | {m} | {_summary(err)} | {_summary(walls)} |")
            print(rows[-1], flush=True)
    md = (f"sim-webmap first 20 s, {particles} particles, {runs} runs, resample at N_eff < 0.75 N; "
          "mean unaligned position error (seed 001 measures Euclidean error to the true pose).\n"
          "Paper (seed 001 Table I, base noise): FastSLAM2.0 0.2705, UFastSLAM 0.2626, IUFastSLAM 0.2458 m.\n\n"
          "| noise × | method | mean error [m] mean ± sd | wall [s] |\n|---|---|---|---|\n"
          + "\n".join(rows) + "\n")  # fmt: skip
    _write("webmap", md, data)


def part_misspec(runs: int, particles: int = 30) -> None:
    rows, data = [], {}
    logs = [load("sim-floor", seed=s) for s in range(runs)]
    true_R = np.diag(logs[0].meas_cov if logs[0].meas_cov.ndim == 2 else logs[0].meas_cov[0])
    histories: dict[str, list] = {}
    for sc in (4.0, 0.25):
        for m, opts in (("ufastslam", {}), ("hfslam", {}), ("hfslam", {"cso": False})):
            label = m + ("" if opts.get("cso", True) else " (no cso)")
            err, finals, hist = [], [], []
            for s, log in enumerate(logs):
                r, _ = _run(m, log, s, {"particles": particles, "meas_cov_scale": sc, **opts})
                err.append(r["ate_rmse"])
                if "R_final" in r["params"]:
                    finals.append(r["params"]["R_final"])
                    hist.append(r["params"]["R_diag_history"])
            fin = np.asarray(finals) / true_R if finals else None
            data[f"{label}/{sc}"] = {"ate_rmse": err, "R_final_over_true": None if fin is None else fin.tolist(),
                                     "R_history": hist or None}  # fmt: skip
            if hist:
                histories[f"{label}, R₀ = {sc:g} R"] = hist
            rf = "—" if fin is None else f"{fin[:, 0].mean():.2f} / {fin[:, 1].mean():.2f}"
            rows.append(f"| {sc} | {label} | {_summary(err)} | {rf} |")
            print(rows[-1], flush=True)
    fig_name = "unscented-misspec-R.png"
    plot_noise_adaptation(
        histories, true_R, times=logs[0].times[1:], path=RESULTS / fig_name,
        title=f"Hf SLAM: adapted R diagonal on sim-floor ({runs} runs: median, 10-90 % band)",
    )  # fmt: skip
    md = (f"sim-floor, {runs} runs, {particles} particles, the filter's R = scale × true R.\n"
          f"True R diagonal: {true_R.tolist()}.\n\n"
          "| R scale | method | ATE RMSE [m] | final R / true R (range / bearing) |\n|---|---|---|---|\n"
          + "\n".join(rows) + "\n\n"
          f"R over time (Hf SLAM, both starts, with and without cuckoo search; the true value "
          f"dashed): [{fig_name}]({fig_name})\n\n![R over time]({fig_name})\n")  # fmt: skip
    _write("misspec", md, data)


def part_anees(runs: int, particles: tuple[int, ...] = (100, 500)) -> None:
    rows, data = [], {}
    logs = [_webmap_log(s, 1.0) for s in range(runs)]
    lo, hi = chi2_bounds(runs, 3)
    for n in particles:
        for m in ("fastslam2", "ufastslam", "iufastslam"):
            nees_runs = []
            for s, log in enumerate(logs):
                est = run_method(
                    m, log, seed=s, options={"particles": n, "resample_threshold": 0.75}
                )
                assert log.truth is not None and est.pose_covariances is not None
                e = est.poses - log.truth.poses
                e[:, 2] = (e[:, 2] + np.pi) % (2 * np.pi) - np.pi
                P = est.pose_covariances
                nees_runs.append(np.einsum("ki,kij,kj->k", e, np.linalg.pinv(P), e))
            a = anees(np.asarray(nees_runs))
            inside = float(np.mean((a >= lo) & (a <= hi)))
            data[f"{m}/{n}"] = {"anees": a.tolist()}
            rows.append(f"| {n} | {m} | {np.median(a):.2f} | {a[-1]:.2f} | {inside:.2f} |")
            print(rows[-1], flush=True)
    md = (f"sim-webmap first 20 s, {runs} runs; ANEES over time against the two-sided 95% bounds "
          f"[{lo:.3f}, {hi:.3f}] (n = 3).\n\n| particles | method | median ANEES | final ANEES | "
          "fraction of steps inside |\n|---|---|---|---|---|\n" + "\n".join(rows) + "\n")  # fmt: skip
    _write("anees", md, data)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "--part",
        choices=["floor", "speed", "profile", "webmap", "misspec", "anees", "all"],
        default="floor",
    )
    ap.add_argument("--extra", action="store_true", help="floor: also the ablation rows")
    ap.add_argument("--baseline", default="00bf825", help="speed: git revision of the baseline")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--particles", type=int, nargs="*", default=[10, 30, 50])
    ap.add_argument("--train-ifls", action="store_true")
    ap.add_argument("--tag", default="", help="suffix of the result file names")
    a = ap.parse_args()
    global TAG
    TAG = a.tag
    if a.train_ifls:
        train()
        return
    if a.part in ("floor", "all"):
        part_floor(a.runs, tuple(a.particles), a.extra)
    if a.part == "speed":
        part_speed(a.runs, tuple(a.particles), a.baseline)
    if a.part == "profile":
        part_profile(tuple(a.particles))
    if a.part in ("webmap", "all"):
        part_webmap(a.runs, (1.0, 1.5, 2.0, 3.0, 4.0))
    if a.part in ("misspec", "all"):
        part_misspec(a.runs)
    if a.part in ("anees", "all"):
        part_anees(a.runs)


if __name__ == "__main__":
    main()
