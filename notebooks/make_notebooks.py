"""Write the notebooks of ``notebooks/`` (outputs stripped) from the cell sources below.

Run: ``/work/venv/bin/python notebooks/make_notebooks.py``. Every notebook starts with a
``parameters`` cell: ``FULL = False`` runs a small size in a minute or so (what the test suite
executes, ``tests/test_notebooks.py``); ``SLAMKIT_NOTEBOOK_FULL=1`` in the environment (or editing
the cell) runs the full size. ``SLAMKIT_NOTEBOOK_OUT`` sets where the sweeps write (default: a
temporary folder).
"""

from __future__ import annotations

from pathlib import Path

import nbformat

HERE = Path(__file__).parent

PARAMS = """\
import os
import tempfile
from pathlib import Path

# parameters: FULL = True runs the full size (minutes to hours); False is the quick check
FULL = os.environ.get("SLAMKIT_NOTEBOOK_FULL", "0") == "1"
OUT = Path(os.environ.get("SLAMKIT_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="slamkit-nb-"))
DATA_DIR = os.environ.get("SLAMKIT_DATA")  # shared/data, for the ACFR and webmap datasets
"""


def common(*, numpy: bool = False, markdown: bool = False, compare: bool = True) -> str:
    """The set-up cell every notebook shares, importing only what that notebook uses."""
    display = "Image, Markdown, display" if markdown else "Image, display"
    names = (
        "CompareConfig, default_workers, run_compare, summary_table"
        if compare
        else ("default_workers")
    )
    head = "import numpy as np\n" if numpy else ""
    return f"""\
{head}import pandas as pd
from IPython.display import {display}

from slamkit.experiments.compare import {names}

WORKERS = default_workers() if FULL else 1


def show(path, width=700):
    display(Image(filename=str(path), width=width))


def metric(res, method, key):
    s = res.summary["methods"][method]["metrics"].get(key)
    return None if s is None else s["mean"]
"""


NOTEBOOKS: dict[str, list[tuple[str, str]]] = {}

NOTEBOOKS["01_filter_vs_smoother_plaza.ipynb"] = [
    (
        "md",
        """\
# Filter against smoother on CMU Plaza1 and Plaza2, beside Table V of Herranz et al. 2016

Range-only SLAM with four UWB beacons (Djugash et al.; `plaza1`, `plaza2` ship in the gtsam
wheel). Herranz et al. 2016 (*WiFi SLAM algorithms: an experimental comparison*, Table V)
report the **global error** (eq. 23, mean position error) and the **map error** of EKF,
range-only FastSLAM and SAM. Here the same three families run through `slamkit compare`: `ekf`
(their Alg. 1), `ro-fastslam` (Alg. 2), `sam` (Alg. 3) and `isam2`, with their default
options (the CMU loader's noise values are hand-chosen, not fitted, and no option is tuned on the
truth of these runs).

Small size (the default, what the tests run): Plaza2's first 1200 steps, one run, fewer particles;
its numbers are **not** comparable to the paper's full-run table. `FULL = True`: both full runs,
5 runs of the stochastic filters, default particles.""",
    ),
    ("code", PARAMS),
    ("code", common()),
    (
        "code",
        """\
DATASETS = ["plaza1", "plaza2"] if FULL else ["plaza2"]
STEPS = None if FULL else 1200
RUNS = 5 if FULL else 1
METHODS = ("ekf", "ro-fastslam", "sam", "isam2") if FULL else ("ekf", "ro-fastslam", "sam")
OPTIONS = {} if FULL else {"ro-fastslam": {"particles": "20", "beacon_points": "100"}}

results = {}
for name in DATASETS:
    cfg = CompareConfig(dataset=name, methods=METHODS, runs=RUNS, steps=STEPS, options=OPTIONS,
                        workers=WORKERS, seed=0)
    results[name] = run_compare(cfg, OUT / f"nb1-{name}")
    print(f"== {name}" + ("" if STEPS is None else f" (first {STEPS} steps)"))
    print(summary_table(results[name].summary))
""",
    ),
    (
        "md",
        """\
## Beside Table V

Paper values are copied from Table V of Herranz et al. 2016 (global error, map error, metres).
*ours, aligned* is `ate_mean` after the least-squares SE(2) alignment; *ours, unaligned* is
`ate_abs_mean`, in the estimator's frame anchored at the true initial pose (closer to how the
paper scores).""",
    ),
    (
        "code",
        """\
TABLE_V = {  # Herranz et al. 2016, Table V: (global error, map error) [m]
    "plaza1": {"EKF": (1.53, 1.56), "FastSLAM": (1.09, 1.44), "SAM": (0.51, 0.78)},
    "plaza2": {"EKF": (1.52, 2.02), "FastSLAM": (1.36, 1.62), "SAM": (0.56, 0.45)},
}
PAPER_NAME = {"ekf": "EKF", "ro-fastslam": "FastSLAM", "sam": "SAM", "isam2": "SAM"}
rows = []
for name, res in results.items():
    for m in res.methods:
        paper = TABLE_V[name][PAPER_NAME[m]]
        rows.append({
            "dataset": name + ("" if STEPS is None else f" [:{STEPS}]"), "method": m,
            "paper global": paper[0], "ours unaligned": metric(res, m, "ate_abs_mean"),
            "ours aligned": metric(res, m, "ate_mean"), "paper map": paper[1],
            "ours map": metric(res, m, "map_mean"),
            "online ate": metric(res, m, "online_ate_mean"),
            "runtime [s]": metric(res, m, "runtime_s"),
        })
table = pd.DataFrame(rows)
table.round(3)
""",
    ),
    (
        "code",
        """\
# what the table says, measured rather than assumed: does the smoother beat both filters here?
for name, res in results.items():
    ate = {m: metric(res, m, "ate_mean") for m in res.methods}
    best = min((v, m) for m, v in ate.items() if v is not None)[1]
    print(f"{name}: lowest aligned ATE {best} ({ate[best]:.2f} m); "
          + ", ".join(f"{m} {v:.2f}" for m, v in ate.items() if v is not None))
""",
    ),
    (
        "code",
        """\
for name, res in results.items():
    print(f"== {name}")
    show(res.out / "figures" / "trajectories.png", 600)
    show(res.out / "figures" / "error-cdf.png", 500)
""",
    ),
]

NOTEBOOKS["02_consistency_nees.ipynb"] = [
    (
        "md",
        """\
# Consistency: NEES and the consistency index over time (Herranz et al. 2016, Fig. 8)

NEES ε_k = e_kᵀ P_k⁻¹ e_k (Herranz et al. 2016, eq. 25) and the consistency index
CI = ε / χ²_{n,1−α} (eq. 27; CI > 1 optimistic) for EKF, FastSLAM and SAM, one run on Plaza2 (as in the paper's
figure), and the ANEES over M Monte Carlo runs on the simulated floor with its two-sided χ²
bounds (see docs/evaluation.md), where the truth is exact and the noise is what the filters
assume.

Small size: Plaza2's first 1500 steps; 5 runs of the first 200 steps of `sim-floor`. Full: the
whole of Plaza2 and 50 runs of the whole floor.""",
    ),
    ("code", PARAMS),
    ("code", common()),
    (
        "code",
        """\
from slamkit import plotting
from slamkit.datasets import load
from slamkit.evaluation import evaluate
from slamkit.experiments.runner import head
from slamkit.experiments.store import ResultsStore

STEPS = None if FULL else 1500
OPTIONS = {} if FULL else {"ro-fastslam": {"particles": "20", "beacon_points": "100"}}
cfg = CompareConfig(dataset="plaza2", methods=("ekf", "ro-fastslam", "sam"), runs=1, steps=STEPS,
                    options=OPTIONS, workers=WORKERS)
plaza = run_compare(cfg, OUT / "nb2-plaza2")
print(summary_table(plaza.summary, ("ate_mean", "nees_mean", "ci_mean", "runtime_s")))
""",
    ),
    (
        "code",
        """\
log = load("plaza2")
log = log if STEPS is None else head(log, STEPS)
store = ResultsStore(plaza.out)
records = {m: evaluate(store.load_estimate(m, 0), log) for m in plaza.methods}
fig = plotting.plot_nees(list(records.values()), labels=list(records))
fig
""",
    ),
    (
        "code",
        """\
ci = pd.DataFrame({m: {"ci_mean": r.ci_mean, "ci_median": r.ci_median,
                       "fraction CI > 1": r.ci_frac_above_1, "nees_mean": r.nees_mean}
                   for m, r in records.items()}).T
ci.round(3)
""",
    ),
    (
        "md",
        """\
## ANEES over Monte Carlo runs on the simulated floor

Every run has its own world noise (data seed from (base seed, run)), shared by the methods.""",
    ),
    (
        "code",
        """\
RUNS = 50 if FULL else 5
cfg = CompareConfig(dataset="sim-floor", methods=("ekf", "fastslam1", "sam"), runs=RUNS,
                    steps=None if FULL else 200, workers=WORKERS)
floor = run_compare(cfg, OUT / "nb2-floor")
print(summary_table(floor.summary, ("ate_mean", "nees_mean", "anees", "ci_mean")))
show(floor.out / "figures" / "anees.png", 650)
""",
    ),
    (
        "code",
        """\
# inside the bounds or not, as measured
for m, e in floor.summary["methods"].items():
    a = e.get("anees_over_runs", {})
    if "value" in a:
        verdict = "inside" if a["lo"] <= a["value"] <= a["hi"] else "OUTSIDE"
        print(f"{m}: ANEES {a['value']:.2f} over {a['runs']} runs, bounds [{a['lo']:.2f}, "
              f"{a['hi']:.2f}] -> {verdict}; per-step inside {100 * a['frac_inside']:.0f} %")
""",
    ),
]

NOTEBOOKS["03_cost_against_size.ipynb"] = [
    (
        "md",
        """\
# Cost against size: step time against beacons and particles (Herranz et al. 2016, Fig. 7)

Herranz et al. 2016 find the EKF's cost growing fastest with the number of beacons (beyond ~40
beacons the most expensive), range-only FastSLAM growing with N·B (particles × beacons) and SAM roughly linear.
Here: range-only beacon fields (`slamkit.datasets.beacon_field(n)`, constant beacon density),
the mean wall time per step (`runtime_step_mean`) of `ekf`, `ro-fastslam` and `sam` over the
whole lawn-mower tour of each field (the tour, hence the run, grows with the field: every beacon is
seen), and `ro-fastslam`'s step time against its particle count on the first `STEPS` steps of the
16-beacon field. SAM's "step time" is its total solve time divided by the steps (a batch method).

Timings are of this machine, one process, and include nothing but the method's own steps. Small
size: 3 field sizes, 300 steps. Full: 6 sizes, 2000 steps.""",
    ),
    ("code", PARAMS),
    ("code", common(compare=False, numpy=True)),
    (
        "code",
        """\
from slamkit.datasets import beacon_field, simulate
from slamkit.errors import SlamkitError
from slamkit.evaluation import evaluate
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head

BEACONS = [4, 8, 16, 32, 64, 128] if FULL else [4, 8, 16]
PARTICLES = [10, 25, 50, 100, 200, 400] if FULL else [10, 40]
STEPS = 2000 if FULL else 600
# the beacon particle filters' sizes are fixed across the sweep (and small at the small size)
BPF = "500" if FULL else "100"
OPTS = {"ro-fastslam": {"particles": "50", "beacon_points": BPF},
        "ekf": {"beacon_particles": BPF}}

rows = []
for n in BEACONS:
    log = simulate(beacon_field(n), np.random.default_rng(n))  # the whole tour: every beacon seen
    for m in ("ekf", "ro-fastslam", "sam"):
        try:
            est = run_method(m, log, seed=1, options=OPTS.get(m))
        except SlamkitError as exc:  # recorded, not hidden: a failed size has no time
            print(f"{m} on {n} beacons failed: {exc}")
            rows.append({"beacons": n, "method": m, "step_ms": np.nan, "ate_mean": np.nan,
                         "landmarks": 0})
            continue
        r = evaluate(est, log)
        rows.append({"beacons": n, "method": m, "step_ms": 1e3 * r.runtime_step_mean,
                     "ate_mean": r.ate_mean, "landmarks": len(est.landmarks),
                     "steps": log.num_steps})
by_beacons = pd.DataFrame(rows)
by_beacons.pivot(index="beacons", columns="method", values=["step_ms", "landmarks"]).round(3)
""",
    ),
    (
        "code",
        """\
log = head(simulate(beacon_field(16), np.random.default_rng(16)), STEPS)  # cost per step only
rows = []
for p in PARTICLES:
    est = run_method("ro-fastslam", log, seed=1,
                     options={"particles": str(p), "beacon_points": BPF})
    r = evaluate(est, log)
    rows.append({"particles": p, "step_ms": 1e3 * r.runtime_step_mean, "ate_mean": r.ate_mean})
by_particles = pd.DataFrame(rows)
by_particles.round(4)
""",
    ),
    (
        "code",
        """\
from matplotlib.figure import Figure

fig = Figure(figsize=(10, 4))
ax1, ax2 = fig.subplots(1, 2)
for m, g in by_beacons.groupby("method"):
    ax1.plot(g["beacons"], g["step_ms"], "o-", label=m)
ax1.set(xscale="log", yscale="log", xlabel="beacons", ylabel="mean step time [ms]",
        title=f"step time against beacons ({STEPS} steps)")
ax1.legend()
ax2.plot(by_particles["particles"], by_particles["step_ms"], "o-", label="ro-fastslam, 16 beacons")
ax2.set(xscale="log", yscale="log", xlabel="particles", ylabel="mean step time [ms]",
        title="step time against particles")
ax2.legend()
for ax in (ax1, ax2):
    ax.grid(True, which="both", alpha=0.3)
fig.tight_layout()
fig
""",
    ),
    (
        "code",
        """\
# the growth exponents, measured: slope of log(step time) against log(size)
for m, g in by_beacons.dropna().groupby("method"):
    k = np.polyfit(np.log(g["beacons"]), np.log(g["step_ms"]), 1)[0]
    print(f"{m}: step time ~ beacons^{k:.2f}")
k = np.polyfit(np.log(by_particles["particles"]), np.log(by_particles["step_ms"]), 1)[0]
print(f"ro-fastslam: step time ~ particles^{k:.2f}")
""",
    ),
]

NOTEBOOKS["04_hfslam_vs_ufastslam.ipynb"] = [
    (
        "md",
        """\
# Hf SLAM against UFastSLAM and FastSLAM on the simulated floor and large worlds (the Hf SLAM paper)

The Hf SLAM paper claims Hf SLAM (UFastSLAM + interval type-2 intuitionistic fuzzy adaptation of R +
cuckoo search) has lower error than UFastSLAM and FastSLAM, with fewer particles and less time.
This notebook measures that with the registered implementations at their default options
(`slamkit methods` lists them; Hf SLAM's fuzzy parameters were trained on other seeds of the floor
world, not on these runs). The claim is tested, not assumed: the cells print what was measured.

Small size: 3 runs of the first 150 steps of `sim-floor`, 20 particles. Full: 20 runs of the whole
floor and 5 of `sim-large`, default particles.""",
    ),
    ("code", PARAMS),
    ("code", common()),
    (
        "code",
        """\
METHODS = ("fastslam1", "fastslam2", "ufastslam", "hfslam")
PLAN = [("sim-floor", 20, None), ("sim-large", 5, None)] if FULL else [("sim-floor", 3, 150)]
OPTIONS = {} if FULL else {m: {"particles": "20"} for m in METHODS}
results = {}
for name, runs, steps in PLAN:
    cfg = CompareConfig(dataset=name, methods=METHODS, runs=runs, steps=steps, options=OPTIONS,
                        workers=WORKERS)
    results[name] = run_compare(cfg, OUT / f"nb4-{name}")
    print(f"== {name}")
    print(summary_table(results[name].summary,
                        ("ate_mean", "ate_rmse", "map_mean", "nees_mean", "runtime_s")))
""",
    ),
    (
        "code",
        """\
# the paper's claim against the measurement, per world (paired: same data in each run)
for name, res in results.items():
    rows = pd.DataFrame(res.rows)
    ok = rows[rows.status == "ok"].pivot(index="run", columns="method", values="ate_mean")
    for other in ("ufastslam", "fastslam1", "fastslam2"):
        d = ok["hfslam"] - ok[other]
        print(f"{name}: hfslam - {other} ATE: mean {d.mean():+.4f} m over {len(d)} runs, "
              f"hfslam lower in {(d < 0).sum()}/{len(d)}")
    t = {m: metric(res, m, "runtime_s") for m in METHODS}
    print(f"{name}: runtime per run [s]: " + ", ".join(f"{m} {v:.2f}" for m, v in t.items()))
""",
    ),
    (
        "code",
        """\
for res in results.values():
    show(res.out / "figures" / "error-time.png", 650)
""",
    ),
]

NOTEBOOKS["05_victoria_park.ipynb"] = [
    (
        "md",
        """\
# Victoria Park: every family, and what can be scored against GPS

Two forms of the same ACFR run:

- `victoria-park-gtsam` — GTSAM's text file (odometry and bearing-range measurements **with**
  landmark associations, 6969 poses, 151 landmarks) and **no truth at all**: every method that
  needs known associations applies, but no error can be computed. What can be shown: runtimes, the
  trajectories side by side, and how far each method's trajectory lies from SAM's (an
  *agreement*, not an error).
- `victoria-park` — the ACFR originals (Ackermann inputs, preprocessed tree detections, GPS), in
  `shared/data`: GPS is the truth (positions only, with gaps), but the detections carry **no
  association**, so every method associates by itself (nearest neighbour for the EKF and the
  smoothers, per-particle maximum likelihood for the FastSLAM family; `compare` says which, and
  gives them the dataset's own settings: 30 m range, no pruning counter, the smoothers' graph).

Small size: the first 800 steps of the GTSAM form, and the first 3000 steps of the ACFR form with
dead reckoning, the EKF and iSAM2. Full: the whole runs and every applicable method (hours).""",
    ),
    ("code", PARAMS),
    ("code", common(numpy=True, markdown=True)),
    (
        "code",
        """\
from slamkit.experiments.store import ResultsStore

STEPS = None if FULL else 800
METHODS = None if FULL else ("dead-reckoning", "ekf", "fastslam1", "sam")
OPTIONS = {} if FULL else {"fastslam1": {"particles": "20"}}
cfg = CompareConfig(dataset="victoria-park-gtsam", methods=METHODS, steps=STEPS, options=OPTIONS,
                    workers=WORKERS)
gt = run_compare(cfg, OUT / "nb5-gtsam")
print(summary_table(gt.summary, ("runtime_s",)))
show(gt.out / "figures" / "trajectories.png", 600)
""",
    ),
    (
        "code",
        """\
store = ResultsStore(gt.out)
ests = {m: store.load_estimate(m, 0) for m in gt.methods}
ref = ests["sam"].poses[:, :2]
agree = {m: float(np.linalg.norm(e.poses[:, :2] - ref, axis=1).mean())
         for m, e in ests.items() if m != "sam"}
pd.Series(agree, name="mean distance to SAM's trajectory [m] (agreement, not error)").round(3)
""",
    ),
    (
        "code",
        """\
from slamkit.datasets import get

acfr = get("victoria-park")
if not acfr.available(DATA_DIR):
    display(Markdown("`victoria-park` is not available here (set `SLAMKIT_DATA` to shared/data): "
                     "nothing scored against GPS."))
else:
    cfg = CompareConfig(dataset="victoria-park", data_dir=DATA_DIR,
                        methods=None if FULL else ("dead-reckoning", "ekf", "isam2"),
                        steps=None if FULL else 3000, workers=WORKERS)
    gps = run_compare(cfg, OUT / "nb5-acfr")
    print(summary_table(gps.summary, ("ate_mean", "ate_abs_mean", "ate_p90", "runtime_s")))
    show(gps.out / "figures" / "trajectories.png", 600)
""",
    ),
]


NOTEBOOKS["06_carpark_filter_vs_smoother.ipynb"] = [
    (
        "md",
        """\
# The Sydney Car Park: what the smoother buys over the filters, on real data

The ACFR utility car drives loops in a car park with 15 reflective beacons whose positions were
surveyed (`carpark`, in `shared/data`). The beacons are found in the laser's intensity returns
and carry **no landmark id**, so every method associates by itself (nearest neighbour for the
EKF and the smoothers, per-particle maximum likelihood for the FastSLAM family). Scored:

- the trajectory against GPS (positions only) after the SE(2) alignment, `ate_*`;
- the map against the surveyed beacons after the same alignment, `map_mean`: the estimators
  number their own landmarks and no row says which beacon it saw, so the evaluator pairs the maps
  by distance (Hungarian, `map_matching = "distance"`), the kindest reading of a map with
  duplicates; `map_n_extra` counts what was left over;
- the NEES against the GPS positions (2 dof; the GPS has its own error of a few cm).

The loader's noise is hand-chosen. The second half fits it without the GPS (variance components
on the smoother's own associations, `slamkit noise-fit`) and runs everything again at it.

Small size: dead reckoning, the EKF, FastSLAM 2.0 (2 runs, 20 particles) and iSAM2. Full: every
method, 10 runs of each stochastic one, default particles (a few minutes).""",
    ),
    ("code", PARAMS),
    ("code", common(numpy=True, markdown=True)),
    (
        "code",
        """\
from slamkit.datasets import get

AVAILABLE = get("carpark").available(DATA_DIR)
METHODS = None if FULL else ("dead-reckoning", "ekf", "fastslam2", "isam2")
RUNS = 10 if FULL else 2
OPTIONS = {} if FULL else {"fastslam2": {"particles": "20"}}
KEYS = ("ate_rmse", "ate_abs_mean", "map_mean", "nees_mean", "anees", "runtime_s")
if not AVAILABLE:
    display(Markdown("`carpark` is not available here (set `SLAMKIT_DATA` to shared/data)."))
else:
    cfg = CompareConfig(dataset="carpark", data_dir=DATA_DIR, methods=METHODS, runs=RUNS,
                        options=OPTIONS, workers=WORKERS, seed=0)
    loader = run_compare(cfg, OUT / "nb6-loader-noise")
    print(summary_table(loader.summary, KEYS))
    show(loader.out / "figures" / "trajectories.png", 600)
""",
    ),
    (
        "code",
        """\
# measured, not assumed: the smoother's trajectory and map error against each filter's
def against_smoother(res, smoother="isam2"):
    rows = []
    for m in res.methods:
        if m in (smoother, "dead-reckoning"):
            continue
        rows.append({
            "filter": m,
            "ATE RMSE filter / smoother": metric(res, m, "ate_rmse") / metric(res, smoother, "ate_rmse"),
            "map filter / smoother": metric(res, m, "map_mean") / metric(res, smoother, "map_mean"),
        })
    return pd.DataFrame(rows).set_index("filter").round(2)


if AVAILABLE:
    display(against_smoother(loader))
""",
    ),
    (
        "md",
        """\
## The noise the data choose

The smoother's associations give a graph whose residuals say how large the noise is; Förstner's
variance-component iteration rescales Q and R until each group's whitened residuals match their
redundancy (`slamkit.smoothing.noise_fit`), on the graph the smoothers run on. No GPS enters.
The fit reports two warnings when they apply: correlated measurement residuals (lag-one) and
heavier tails than a Gaussian; both mean the fitted scale is not necessarily the one that
scores best.""",
    ),
    (
        "code",
        """\
from slamkit.datasets import load
from slamkit.experiments.methods import (
    run_method,
    smoother_graph_options,
    unknown_association_options,
)
from slamkit.smoothing import SamConfig
from slamkit.smoothing.frontend import associations, with_associations
from slamkit.smoothing.noise_fit import fit_noise_scales

if AVAILABLE:
    log = load("carpark", data_dir=DATA_DIR)
    opts, _ = unknown_association_options(log, ["isam2"], {})
    front = run_method("isam2", log, seed=0, options=opts["isam2"])
    # on the smoothers' graph here, from the front end's estimate (as `slamkit noise-fit --ids`)
    config = SamConfig(covariances="none", **smoother_graph_options(log))
    fit = fit_noise_scales(with_associations(log, associations(front)), config, start=front,
                           rng=np.random.default_rng(0))
    print(f"control σ × {fit.control_scale:.3f}, measurement σ × {fit.meas_scale:.4f}")
    q = [fit.control_scale * s for s in log.meta["control_sigmas"]]
    r = [fit.meas_scale * s for s in log.meta["meas_sigmas"]]
    print(f"speed, steering σ {q[0]:.3f} m/s, {q[1]:.4f} rad; range, bearing σ {r[0]:.4f} m, "
          f"{np.degrees(r[1]):.3f}°")
""",
    ),
    (
        "code",
        """\
if AVAILABLE:
    noise = {"control_sigmas": f"{q[0]},{q[1]}", "meas_sigmas": f"{r[0]},{r[1]}"}
    cfg = CompareConfig(dataset="carpark", data_dir=DATA_DIR, methods=METHODS, runs=RUNS,
                        options=OPTIONS, workers=WORKERS, seed=0, dataset_options=noise)
    fitted = run_compare(cfg, OUT / "nb6-fitted-noise")
    print(summary_table(fitted.summary, KEYS))
    side = pd.DataFrame({
        (which, key): {m: metric(res, m, key) for m in res.methods}
        for which, res in (("loader", loader), ("fitted", fitted))
        for key in ("ate_rmse", "map_mean", "nees_mean")
    })
    display(side.round(3))
    display(against_smoother(fitted))
""",
    ),
]


def build(name: str, cells: list[tuple[str, str]]) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    for kind, src in cells:
        cell = (
            nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src)
        )
        if kind == "code" and src.startswith("import os\nimport tempfile"):
            cell.metadata["tags"] = ["parameters"]
        nb.cells.append(cell)
    for i, cell in enumerate(nb.cells):  # stable ids: regenerating gives the same files
        cell["id"] = f"{Path(name).stem[:2]}-{i:02d}"
    return nb


def main() -> None:
    for name, cells in NOTEBOOKS.items():
        nbformat.write(build(name, cells), HERE / name)
        print(f"wrote {HERE / name}")


if __name__ == "__main__":
    main()
