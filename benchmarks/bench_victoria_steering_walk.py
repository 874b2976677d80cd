"""Victoria Park: how fast does the steering offset drift? A random walk's intensity from the
laser, for FastSLAM's ``control_bias_sigmas`` (issue 7, session 11).

``bench_victoria_odometry`` (session 9) found dead reckoning's heading error growing about as
the window length T, not as √T, and its turn per metre different in the two halves of the run:
an offset on the steering that drifts. FastSLAM's ``control_bias_sigmas`` lets each particle
carry such an offset as a random walk ``b_k = b_{k−1} + σ_b √Δt ε``. This benchmark measures
``σ_b`` from the data, without the GPS:

1. **Per window** of ``T`` s (consecutive, not overlapping), the constant steering offset that
   makes dead reckoning turn as the reference does:
   ``b̂ = wrap(Δθ_ref − Δθ_dr) / ∫ ∂ω/∂α dt``, with ``ω`` the Ackermann yaw rate (seed 000 eqs.
   60-61) and ``∂ω/∂α`` its derivative in the steering angle (central difference) along the
   recorded controls. Windows with ``∫ ∂ω/∂α dt`` below ``--min-gain`` (slow driving, where
   the offset barely turns the car) are left out.
2. **Variogram**: for lags of ``k`` windows, ``2γ(kT)`` is the mean square of
   ``b̂_{w+k} − b̂_w`` over the pairs of kept windows, and its robust form the square of
   1.4826 × the median ``|b̂_{w+k} − b̂_w|``. A random walk of intensity ``σ_b²`` gives
   ``2γ(τ) = σ_b² τ + c``; ``c`` collects each window's own estimation noise (the white control
   noise, the reference's heading error). Both are fitted by least squares weighted by the
   number of pairs over lags ``1 … --lags``.
3. The **choice** for the filter, fixed before the fit was run: ``σ_b`` of the robust
   variogram's fit at ``T = 10`` s, since a few windows of wheel slip could dominate the mean
   square.
4. **Gauss-Markov** (added after step 3's run showed a variogram that levels off, before any
   filter ran with it): ``2γ(τ) = c + σ_b² τ_c (1 − e^{−τ/τ_c})``, the variogram of a
   first-order Gauss-Markov offset of intensity ``σ_b`` and correlation time ``τ_c`` (stationary
   SD ``σ_b √(τ_c/2)``; the window averaging is ignored), fitted by weighted nonlinear least
   squares to the same robust variogram at ``T = 10`` s. Its ``(σ_b, τ_c)`` is the choice for
   ``control_bias_tau``.

The reference is batch SAM on the loader-noise iSAM2-NN's ids (``bench_victoria_odometry
.smoothed_reference``: the trunks, no GPS), at the loader's joint laser calibration. As a check
of the procedure the same is run on the simulated Victoria (its steering noise white by
construction, truth exact), where the fit should give ``σ_b ≈ 0``.

Run: ``/work/venv/bin/python benchmarks/bench_victoria_steering_walk.py [--windows 10 20 40]
[--lags 20] [--min-gain 5] [--cache PATH] [--tag T]`` (``--cache``: the SAM reference's poses
saved to / read from an ``.npz``; the reference takes minutes). Writes
``benchmarks/results/victoria-steering-walk-<date>[-T].md/.json/.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.geometry import wrap
from slamkit.models import motion_model
from slamkit.models.motion import AckermannModel
from slamkit.types import Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import run_record, write_result
from bench_hfslam_victoria import MAP_FILE
from bench_realworld import victoria_log
from bench_victoria_sim_heading import sim_base, victoria_sim

CHOICE_T = 10.0  # the window the filter's σ_b is taken from (module docstring, step 3)
STEP = 1e-4  # central-difference step of ∂ω/∂α [rad]


def window_offsets(
    times: np.ndarray, controls: np.ndarray, dt: np.ndarray, model: AckermannModel,
    ref_heading: np.ndarray, T: float, min_gain: float,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Per consecutive window of ``T`` s: its start time, the steering offset ``b̂`` that makes
    dead reckoning turn as the reference does (module docstring, step 1) and the gain
    ``∫ ∂ω/∂α dt``; ``b̂`` is NaN where the gain is below ``min_gain``. ``ref_heading`` is the
    reference's heading at every pose time."""
    turn = np.concatenate([[0.0], np.cumsum(model.yaw_rate(controls) * dt)])
    h = np.array([0.0, STEP])
    dw = (model.yaw_rate(controls + h) - model.yaw_rate(controls - h)) / (2 * STEP)
    gain = np.concatenate([[0.0], np.cumsum(dw * dt)])
    k = np.searchsorted(times, np.arange(times[0], times[-1], T))
    k0, k1 = k[:-1], k[1:]
    g = gain[k1] - gain[k0]
    miss = wrap(ref_heading[k1] - ref_heading[k0] - (turn[k1] - turn[k0]))
    b = np.where(np.abs(g) >= min_gain, miss / np.where(g == 0, 1.0, g), np.nan)
    return {"start": times[k0], "offset": b, "gain": g}


def variogram(offsets: np.ndarray, T: float, lags: int) -> dict[str, Any]:
    """``2γ(kT)`` for ``k = 1 … lags`` (mean square and robust) over the pairs of finite
    ``offsets`` ``k`` windows apart, and the weighted least-squares fits ``2γ = σ_b² τ + c``."""
    rows = []
    for k in range(1, lags + 1):
        d = offsets[k:] - offsets[:-k]
        d = d[np.isfinite(d)]
        if len(d) < 3:
            continue
        rows.append({"lag_s": k * T, "pairs": len(d), "mean_square": float(np.mean(d**2)),
                     "robust": float((1.4826 * np.median(np.abs(d))) ** 2)})  # fmt: skip
    out: dict[str, Any] = {"T": T, "lags": rows}
    tau = np.array([r["lag_s"] for r in rows])
    w = np.sqrt([r["pairs"] for r in rows])
    out |= markov_fit(tau, np.array([r["robust"] for r in rows]), w)
    for name in ("mean_square", "robust"):
        y = np.array([r[name] for r in rows])
        (slope, c), *_ = np.linalg.lstsq(np.column_stack([tau, np.ones_like(tau)]) * w[:, None],
                                         y * w, rcond=None)  # fmt: skip
        out[f"{name}_sigma_b"] = float(np.sqrt(max(slope, 0.0)))
        out[f"{name}_slope"] = float(slope)
        out[f"{name}_nugget"] = float(c)
    return out


def markov_fit(tau: np.ndarray, y: np.ndarray, w: np.ndarray) -> dict[str, float]:
    """Weighted least squares of ``y = c + σ_b² τ_c (1 − e^{−τ/τ_c})`` (module docstring, step
    4), ``c, σ_b² τ_c ≥ 0``, ``τ_c`` between a tenth of the shortest lag and ten times the
    longest; the intensity ``σ_b`` and ``τ_c``."""
    from scipy.optimize import curve_fit

    def model(t: np.ndarray, c: float, sill: float, tc: float) -> np.ndarray:
        return c + sill * -np.expm1(-t / tc)

    lo, hi = tau.min() / 10, tau.max() * 10
    scale = float(y.max())  # fitted on y / scale (rad² are ~1e-6: the solver's tolerances)
    ys = y / scale
    p0 = (ys[0] / 2, max(1 - ys[0] / 2, 1e-6), float(np.clip(np.median(tau), lo, hi)))
    (c, sill, tc), _ = curve_fit(model, tau, ys, p0=p0, sigma=1 / w,
                                 bounds=([0, 0, lo], [np.inf, np.inf, hi]))  # fmt: skip
    c, sill = c * scale, sill * scale
    return {"markov_nugget": float(c), "markov_tau_s": float(tc),
            "markov_sigma_b": float(np.sqrt(sill / tc)),
            "markov_sd": float(np.sqrt(sill / 2))}  # fmt: skip


def analyse(log: Log, ref_heading: np.ndarray, windows: list[float], lags: int,
            min_gain: float) -> dict[str, Any]:  # fmt: skip
    model = motion_model(log.motion)
    assert isinstance(model, AckermannModel)
    out: dict[str, Any] = {"windows": []}
    for T in windows:
        w = window_offsets(log.times, log.controls, log.dt, model, ref_heading, T, min_gain)
        v = variogram(w["offset"], T, lags)
        kept = np.isfinite(w["offset"])
        v |= {"kept": int(kept.sum()), "total": len(kept),
              "offset_median": float(np.nanmedian(w["offset"])),
              "offset_robust_sd": float(1.4826 * np.nanmedian(np.abs(
                  w["offset"] - np.nanmedian(w["offset"]))))}  # fmt: skip
        if T == CHOICE_T:
            out["series"] = {"start": w["start"].tolist(), "offset": w["offset"].tolist()}
        out["windows"].append(v)
    return out


def chosen_walk(spec: str) -> dict[str, Any]:
    """The filters' options for ``--steering-walk``: ``SIGMA`` [rad/√s] or ``SIGMA,TAU`` [s], or
    the choice in a result file of this benchmark, its real run at ``CHOICE_T``: ``FILE.json``
    the random walk's robust fit (module docstring, step 3), ``FILE.json:markov`` the
    Gauss-Markov fit (step 4)."""
    path, _, kind = spec.partition(":")
    if not path.endswith(".json"):
        sigma, _, tau = spec.partition(",")
        return {"control_bias_sigmas": (0.0, float(sigma)),
                **({"control_bias_tau": float(tau)} if tau else {})}  # fmt: skip
    run = json.loads(Path(path).read_text())["runs"][0]
    if not run["label"].startswith("real"):
        raise ValueError(f"{path}: its first run is {run['label']!r}, not the real one")
    v = next(v for v in run["result"]["windows"] if v["T"] == CHOICE_T)
    if kind == "markov":
        return {"control_bias_sigmas": (0.0, float(v["markov_sigma_b"])),
                "control_bias_tau": float(v["markov_tau_s"])}  # fmt: skip
    if kind:
        raise ValueError(f"--steering-walk {spec}: ':{kind}' is not ':markov'")
    return {"control_bias_sigmas": (0.0, float(v["robust_sigma_b"]))}


def sam_reference_heading(log: Log, cache: Path | None) -> np.ndarray:
    """The heading of batch SAM on the loader-noise iSAM2-NN's ids at every pose (cached)."""
    if cache is not None and cache.exists():
        with np.load(cache) as d:
            return np.asarray(d["heading"])
    from bench_victoria_odometry import smoothed_reference

    ref = smoothed_reference(log)
    assert ref.truth is not None
    heading = np.asarray(ref.truth.poses[:, 2])
    if cache is not None:
        np.savez(cache, heading=heading)
    return heading


def markdown(header: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ",
             f"Date: {header['date']}; code revision {header['revision']}.", "", header["note"],
             ""]  # fmt: skip
    for run in runs:
        lines += [f"## {run['label']}", "", run["about"], "",
                  "| T [s] | windows kept | offset median [mrad] | offset robust SD [mrad] | "
                  "σ_b robust [rad/√s] | nugget robust [rad²] | σ_b mean-square | "
                  "nugget mean-square | Gauss-Markov σ_b [rad/√s] | τ_c [s] | stationary SD "
                  "[mrad] |", "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for v in run["result"]["windows"]:
            lines.append(
                f"| {v['T']:g} | {v['kept']}/{v['total']} | {1e3 * v['offset_median']:+.2f} "
                f"| {1e3 * v['offset_robust_sd']:.2f} | {v['robust_sigma_b']:.2e} "
                f"| {v['robust_nugget']:.2e} | {v['mean_square_sigma_b']:.2e} "
                f"| {v['mean_square_nugget']:.2e} | {v['markov_sigma_b']:.2e} "
                f"| {v['markov_tau_s']:.1f} | {1e3 * v['markov_sd']:.2f} |"
            )
        v = next(v for v in run["result"]["windows"] if v["T"] == CHOICE_T)
        lines += ["", f"Variogram at T = {CHOICE_T:g} s (2γ in mrad²):", "",
                  "| lag [s] | pairs | mean square | robust |", "|---|---|---|---|"]  # fmt: skip
        lines += [f"| {r['lag_s']:g} | {r['pairs']} | {1e6 * r['mean_square']:.3f} "
                  f"| {1e6 * r['robust']:.3f} |" for r in v["lags"]]  # fmt: skip
        lines.append("")
    return "\n".join(lines)


def plot(runs: list[dict[str, Any]], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4 * len(runs)))
    axes = fig.subplots(len(runs), 2, squeeze=False)
    for (a, b), run in zip(axes, runs, strict=True):
        s = run["result"]["series"]
        a.plot(s["start"], 1e3 * np.asarray(s["offset"], dtype=float), ".", ms=3)
        a.set(xlabel="window start [s]", ylabel="steering offset b̂ [mrad]",
              title=f"{run['label']}: per {CHOICE_T:g} s window")  # fmt: skip
        v = next(v for v in run["result"]["windows"] if v["T"] == CHOICE_T)
        tau = np.array([r["lag_s"] for r in v["lags"]])
        for name, mark in (("mean_square", "o"), ("robust", "s")):
            b.plot(tau, [1e6 * r[name] for r in v["lags"]], mark, label=name.replace("_", " "))
            b.plot(tau, 1e6 * (v[f"{name}_slope"] * tau + v[f"{name}_nugget"]), "-",
                   label=f"fit, σ_b = {v[f'{name}_sigma_b']:.1e} rad/√s")  # fmt: skip
        b.set(xlabel="lag [s]", ylabel="2γ [mrad²]", title="variogram")
        b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--windows", type=float, nargs="+", default=[5.0, CHOICE_T, 20.0, 40.0])
    ap.add_argument("--lags", type=int, default=20)
    ap.add_argument("--min-gain", type=float, default=5.0,
                    help="least ∫ ∂ω/∂α dt of a kept window [rad of turn per rad of steering]")  # fmt: skip
    ap.add_argument("--sim-seed", type=int, default=1, help="the simulated Victoria's seed")
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    if CHOICE_T not in args.windows:
        ap.error(f"--windows must include {CHOICE_T:g} (the window the choice is made on)")
    path, header = run_record("victoria-steering-walk", args.tag)
    header |= {
        "title": "Victoria Park: the steering offset's drift as a random walk, from the laser",
        "note": (f"Method: module docstring. Windows with ∫ ∂ω/∂α dt < {args.min_gain:g} left "
                 f"out; lags 1-{args.lags} windows. The filter's σ_b is the robust fit's at "
                 f"T = {CHOICE_T:g} s (chosen before the run). b̂ is the offset to add to the "
                 "recorded steering."),
    }  # fmt: skip
    real = victoria_log("laser", "laser")
    with np.load(MAP_FILE) as d:
        mp = {k: d[k] for k in d.files}
    sim = victoria_sim(sim_base(victoria_log("0")), mp, args.sim_seed)
    assert sim.truth is not None
    plan = [
        ("real, against SAM", real, sam_reference_heading(real, args.cache),
         "The real run at the loader's joint laser calibration; reference batch SAM on the "
         "loader-noise iSAM2-NN's ids (no GPS)."),
        (f"sim seed {args.sim_seed}, against its truth", sim,
         np.interp(sim.times, sim.truth.times, np.unwrap(sim.truth.poses[:, 2])),
         "The simulated Victoria (white steering noise, no offset): the procedure's check."),
    ]  # fmt: skip
    runs: list[dict[str, Any]] = []
    for label, log, heading, about in plan:
        res = analyse(log, heading, args.windows, args.lags, args.min_gain)
        runs.append({"label": label, "about": about, "result": res})
        print(label, [(v["T"], f"{v['robust_sigma_b']:.2e}") for v in res["windows"]], flush=True)
        write_result(path, markdown(header, runs), {**header, "runs": runs})
    plot(runs, path.with_suffix(".png"))


if __name__ == "__main__":
    main()
