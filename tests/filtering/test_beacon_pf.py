"""The range-only beacon start-up every filter shares (slamkit.filtering.beacon_pf).

Tiers: closed forms of the rule (an entry from the cloud's moments or the bias prior, the drift
added to the range variance, the confirmation count, the installation into particles); a beacon
seen from a circle of sensor positions enters at its true position, and from a straight line
never (the mirror image cannot be excluded); the particle filters start beacons through the
shared start-up from their poses at the ranges; seeded Monte Carlo on sim-beacons and the
range-only circle comparing the default start-up with Herranz et al. 2016's as written.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import slamkit.datasets as ds
from slamkit.evaluation import evaluate
from slamkit.filtering import fastslam as fs
from slamkit.filtering import particle_filter
from slamkit.filtering import ufastslam as ufs
from slamkit.filtering.beacon_pf import (
    FIRST_CONVERGENCE,
    BeaconInitOptions,
    beacon_converged,
    update_ranges,
)
from slamkit.filtering.beacon_start import (
    BeaconStart,
    SharedStart,
    beacon_start_step,
    shared_beacon_start,
)
from slamkit.filtering.common import symmetrize, weighted_mean_cov, weighted_pose_mean_cov
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.filtering.particle_filter import ParticleFilter
from slamkit.filtering.ro_fastslam import ROFastSLAMConfig, run_ro_fastslam
from slamkit.geometry import FloatArray
from slamkit.models import RangeSensor, UnicycleModel
from tests.helpers.worlds import small_world


def _run(
    sensors: FloatArray,
    beacon: FloatArray,
    sigma: float,
    options: BeaconInitOptions,
    rng: np.random.Generator,
) -> tuple[list[str], BeaconStart | None, FloatArray | None, FloatArray | None]:
    """Feed the ranges from ``sensors`` (exact positions) to one start-up until it enters."""
    state, decisions = None, []
    for s in sensors:
        r = float(np.linalg.norm(beacon - s) + sigma * rng.standard_normal())
        step = beacon_start_step(state, s, r, sigma**2, options, rng)
        decisions.append(step.decision)
        if step.decision == "entered":
            return decisions, step.state, step.mean, step.cov
        state = step.state
    return decisions, state, None, None


def _blob(rng: np.random.Generator, centre: FloatArray, n: int = 500) -> BeaconStart:
    """A start-up filter whose cloud is a Gaussian blob (converged), with 12 ranges from a line."""
    pts = centre + rng.standard_normal((n, 2)) * [0.3, 0.2]
    lw = np.full(n, -np.log(n))
    assert beacon_converged(pts, lw, 0.05)  # the precondition of the tests that use it
    sensors = np.column_stack([np.linspace(-6.0, 6.0, 12), np.zeros(12)])
    ranges = np.linalg.norm(sensors - centre, axis=1)
    return BeaconStart(pts, lw, sensors, ranges, np.zeros((2, 2)))


# ------------------------------------------------------------------ closed forms of the rule


def test_first_convergence_enters_at_the_first_pass_with_the_clouds_moments() -> None:
    """Herranz et al. 2016 Alg. 1 as written: a converged cloud enters at once, with its own
    weighted mean and covariance; the default waits for ``beacon_confirm`` passes (the ranges
    taken meanwhile are the cloud's) and then enters the Gauss-Newton fit."""
    rng = np.random.default_rng(5)
    start = _blob(rng, np.array([2.0, 4.0]))
    step = beacon_start_step(
        start, [0.0, 0.0], 4.47, 0.01, BeaconInitOptions(**FIRST_CONVERGENCE), rng
    )
    mean, cov = weighted_mean_cov(start.points, start.log_w, axis=0)
    assert step.decision == "entered" and step.state is start
    np.testing.assert_array_equal(step.mean, mean)
    np.testing.assert_array_equal(step.cov, cov)

    opts = BeaconInitOptions(beacon_resample_threshold=0.0)  # reweighted, not resampled
    state, decisions = start, []
    for s in ([6.0, 5.0], [-3.0, 6.0], [0.0, 9.0]):  # off the line: the mirror is excluded
        step = beacon_start_step(state, s, float(np.hypot(s[0] - 2.0, s[1] - 4.0)), 1.0, opts, rng)
        decisions.append(step.decision)
        state = step.state
    assert decisions == ["starting", "starting", "entered"]
    assert state.updates == start.updates + 2 and step.mean is not None
    np.testing.assert_allclose(step.mean, [2.0, 4.0], atol=0.05)


def test_the_entry_of_a_beacon_with_its_own_bias_carries_the_prior_without_a_fit() -> None:
    """With ``bias_sigma`` and no Gauss-Newton fit the cloud says nothing of the bias: the entry
    is ``(x, y, b)`` with ``b`` the prior mean and variance ``bias_sigma²``, uncorrelated."""
    rng = np.random.default_rng(6)
    start = _blob(rng, np.array([2.0, 4.0]))
    opts = BeaconInitOptions(**FIRST_CONVERGENCE)
    step = beacon_start_step(
        start, [0, 0], 5.0, 0.01, opts, rng, bias=0.7, bias_sigma=2.0, scale=1.07
    )
    mean, cov = weighted_mean_cov(start.points, start.log_w, axis=0)
    assert step.mean is not None and step.cov is not None
    np.testing.assert_allclose(step.mean, [*mean, 0.7])
    np.testing.assert_allclose(step.cov[:2, :2], cov)
    np.testing.assert_allclose(step.cov[2], [0.0, 0.0, 4.0], atol=1e-15)


def test_the_drift_of_the_position_is_added_to_the_range_variance() -> None:
    """A range taken while the position covariance has grown by ``ΔP`` since the filter started
    weighs the cloud as :func:`update_ranges` with variance ``σ² + λ_max(ΔP)`` (no resampling),
    and the range model's scale turns that position variance into ``a² λ_max`` of range."""
    rng = np.random.default_rng(7)
    start = _blob(rng, np.array([2.0, 4.0]))
    start = dataclasses.replace(start, P_start=np.diag([0.1, 0.2]))
    P_now = np.array([[0.5, 0.1], [0.1, 0.3]])
    lam = float(np.linalg.eigvalsh(P_now - start.P_start)[-1])
    opts = BeaconInitOptions(beacon_resample_threshold=0.0, beacon_min_updates=100)
    for a, b in ((1.0, 0.0), (1.07, 0.4)):
        step = beacon_start_step(
            start, [0.0, 1.0], 5.0, 0.3, opts, rng, P_pos=P_now, bias=b, bias_var=0.05, scale=a
        )
        want, _ = update_ranges(
            start.points, start.log_w, [0.0, 1.0], 5.0, 0.3 + 0.05 + a * a * lam, b, scale=a
        )
        assert step.decision == "starting"
        np.testing.assert_allclose(step.state.log_w, want, rtol=1e-12)
        np.testing.assert_allclose(step.state.ranges[-1], (5.0 - b) / a)


def test_a_converged_cloud_whose_mirror_fits_as_well_is_rejected_and_counts_again() -> None:
    """All ranges from one straight line: the cloud is converged on the beacon's side, but the
    fit from its mirror image is as good, so at ``beacon_confirm`` passes the entry is refused,
    the filter takes the range and its passes restart from 0."""
    rng = np.random.default_rng(8)
    start = dataclasses.replace(_blob(rng, np.array([2.0, 4.0])), passes=2)
    step = beacon_start_step(
        start, [7.0, 0.0], float(np.hypot(5.0, 4.0)), 0.01, BeaconInitOptions(), rng
    )
    assert step.decision == "rejected"
    assert step.state.passes == 0 and step.state.updates == start.updates + 1


# ------------------------------------------------------------------ geometry: circle and line


def test_a_beacon_seen_from_a_circle_of_sensors_enters_at_its_true_position() -> None:
    """Ranges (σ 0.1 m) from sensor positions on a circle of radius 8 m round the origin, 5
    seeds: the beacon enters within 60 ranges, within 0.2 m of the truth and inside the χ²₂
    0.999 ellipse of its own covariance (false alarm ≤ 0.5 % over the 5 seeds)."""
    beacon = np.array([3.0, -2.0])
    a = np.linspace(0.0, 2.0 * np.pi, 60, endpoint=False)
    sensors = np.column_stack([8.0 * np.cos(a), 8.0 * np.sin(a)])
    for seed in range(5):
        decisions, _, mean, cov = _run(
            sensors, beacon, 0.1, BeaconInitOptions(), np.random.default_rng(seed)
        )
        assert mean is not None and cov is not None, f"seed {seed}: {decisions[-5:]}"
        err = mean - beacon
        assert np.linalg.norm(err) < 0.2
        assert float(err @ np.linalg.solve(cov, err)) < 13.8


def test_a_beacon_seen_from_a_straight_line_never_enters_until_the_path_turns() -> None:
    """Ranges from 80 sensor positions on a straight line cannot tell the beacon from its mirror
    image across the line: over 5 seeds the default start-up enters nothing (the Gauss-Newton
    fit's mirror gap stays below ``beacon_mirror_gap``); once the path turns off the line the
    beacon enters, on the right side, within 0.3 m. Entry at the first convergence, without the
    fit, does enter on the line."""
    beacon = np.array([4.0, 6.0])
    line = np.column_stack([np.linspace(-20.0, 20.0, 80), np.zeros(80)])
    turn = np.column_stack([np.full(30, 20.0), np.linspace(0.5, 15.0, 30)])
    for seed in range(5):
        rng = np.random.default_rng(seed)
        decisions, state, _, _ = _run(line, beacon, 0.1, BeaconInitOptions(), rng)
        assert "entered" not in decisions and state is not None
        for s in turn:  # then off the line
            r = float(np.linalg.norm(beacon - s) + 0.1 * rng.standard_normal())
            step = beacon_start_step(state, s, r, 0.01, BeaconInitOptions(), rng)
            if step.decision == "entered":
                break
            state = step.state
        assert step.decision == "entered" and step.mean is not None
        assert np.linalg.norm(step.mean - beacon) < 0.3
    # for contrast, entry at the first convergence does enter on the line (measured: in 13 of
    # 20 seeds, 5 of them on the mirror image)
    first = BeaconInitOptions(**FIRST_CONVERGENCE)
    entered = [
        _run(line, beacon, 0.1, first, np.random.default_rng(s))[2] is not None for s in range(5)
    ]
    assert any(entered)


# ------------------------------------------------------------------ the particle filters' start-up


def test_shared_start_installs_the_beacon_in_every_particle_relative_to_its_pose() -> None:
    """Rows of beacons every particle has are kept; a new beacon's row starts its filter (not
    kept); a converging beacon enters every particle as ``μⁱ = x̂ⁱ + (m̂ − x̄)``,
    ``Σⁱ = Σ_fit`` with its row kept; the caller's arrays are not changed."""
    rng = np.random.default_rng(9)
    N, L = 40, 3
    poses = np.column_stack(
        [rng.normal(1.0, 0.2, N), rng.normal(-1.0, 0.2, N), rng.normal(0.3, 0.05, N)]
    )
    log_w = rng.normal(size=N)
    mu, Sigma = rng.normal(size=(N, L, 2)), np.tile(np.eye(2), (N, L, 1, 1))
    seen = np.zeros((N, L), bool)
    seen[:, 0] = True
    start = _blob(rng, np.array([3.0, 2.0]))
    opts = BeaconInitOptions(**FIRST_CONVERGENCE)
    res = shared_beacon_start(
        {1: start},
        [0, 1, 2],
        [2.0, 3.0, 4.0],
        [0.01, 0.01, 0.01],
        poses,
        log_w,
        mu,
        Sigma,
        seen,
        RangeSensor(),
        opts,
        rng,
    )
    np.testing.assert_array_equal(res.keep, [True, True, False])
    assert res.entered == (1,) and sorted(res.starts) == [2]
    mean_pose, _ = weighted_pose_mean_cov(poses, log_w)
    m, C = weighted_mean_cov(start.points, start.log_w, axis=0)
    np.testing.assert_allclose(res.mu[:, 1], poses[:, :2] + (m - mean_pose[:2]), rtol=1e-15)
    np.testing.assert_array_equal(res.Sigma[:, 1], np.broadcast_to(symmetrize(C), (N, 2, 2)))
    np.testing.assert_array_equal(res.mu[:, [0, 2]], mu[:, [0, 2]])
    assert res.seen[:, :2].all() and not res.seen[:, 2].any()
    assert not seen[:, 1].any() and (Sigma == np.eye(2)).all()  # the inputs are untouched


@pytest.mark.parametrize("method", ["fastslam", "ufastslam"])
def test_the_particle_filters_start_beacons_from_their_poses_at_the_ranges(
    monkeypatch: pytest.MonkeyPatch, method: str
) -> None:
    """FastSLAM and UFastSLAM start range-only beacons through :func:`shared_beacon_start`
    (range-only circle, 5 beacons, 100 steps, 30 particles): at every step from the particles'
    poses predicted with the step's control (the poses the ranges were taken from, not the
    previous step's), UFastSLAM adding its particles' pose covariances; the start-up filters it
    returns become the filter's, a beacon still starting is in no particle's map, and a beacon
    it enters is in every particle's from that step on."""
    calls: list[tuple[FloatArray, FloatArray | None, SharedStart]] = []

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        res = shared_beacon_start(*args, **kwargs)
        calls.append((args[4], kwargs.get("pose_covs"), res))
        return res

    monkeypatch.setattr(particle_filter, "shared_beacon_start", spy)
    log = small_world(np.random.default_rng(300), steps=100, range_only=True)
    model, sensor, ids = UnicycleModel(), RangeSensor(), log.measurements.landmark_ids
    rng = np.random.default_rng(4)
    if method == "fastslam":
        filt: ParticleFilter = fs.FastSLAM.create(  # type: ignore[type-arg]
            model, sensor, log.initial_pose, fs.FastSLAMConfig(particles=30), rng, ids
        )
        Q = log.control_cov
    else:
        filt = ufs.UFastSLAMRunner.create(
            model, sensor, log.initial_pose, ufs.UFastSLAMConfig(particles=30), rng, ids
        )
        Q = np.linalg.cholesky(log.control_cov)
    meas, entered = log.measurements, set()
    for k in range(len(log.controls)):
        st = filt.particles
        x, P = (st.poses, None) if method == "fastslam" else (st.x, st.P)
        sl = meas.at_pose(k + 1)
        z = meas.range[sl, None]
        R = np.broadcast_to(log.meas_cov[:1, :1], (len(z), 1, 1))
        filt.step(log.controls[k], Q, log.dt[k], meas.landmark_id[sl], z, R)
        poses, covs, res = calls[-1]
        np.testing.assert_array_equal(poses, model.predict(x, log.controls[k], log.dt[k]))
        if P is None:
            assert covs is None
        else:
            np.testing.assert_array_equal(covs, P)
        assert filt.beacons is res.starts
        entered |= set(res.entered)
        seen = filt.particles.seen
        assert seen[:, sorted(entered)].all() and not seen[:, sorted(res.starts)].any()
    assert len(calls) == len(log.controls) and entered  # the start-up did enter beacons


# ------------------------------------------------------------------ the variants on whole runs


def _beacon_errors(est, log) -> FloatArray:  # type: ignore[no-untyped-def]
    return np.array([np.linalg.norm(m - log.truth.landmarks[i]) for i, m in est.landmarks.items()])


@pytest.mark.slow
def test_the_ekfs_start_up_maps_sim_beacons_better_than_entry_at_first_convergence() -> None:
    """EKF on sim-beacons (16 beacons, σ_r 0.5 m), sim seeds 0-3, method seed 1: the default
    start-up's map error (aligned, mean over the entered beacons) averages below 1.5 m and below
    half that of Herranz et al. 2016 Alg. 1 as written (:data:`FIRST_CONVERGENCE`), and is lower
    in at least 3 of the 4 runs.

    Measured over sim seeds 0-5 × method seeds 1-3: default 0.44-1.67 m (mean 0.92), 7-12
    beacons entered; first convergence 0.48-41.9 m (mean 18.3), 8-16 entered, worse in 18 of 18
    pairs and above 5 m in 15 (a beacon entered on its mirror image or from a cloud still on its
    arc drags the path with it). The mean bound fails only if the variant's 4 runs are all
    among its good ones, ≈ (3/18)⁴ < 0.1 % at the measured rate."""
    default, first = [], []
    for s in range(4):
        log = ds.load("sim-beacons", seed=s)
        for cfg, out in ((EKFConfig(), default), (EKFConfig(**FIRST_CONVERGENCE), first)):
            est = run_ekf(log, np.random.default_rng(1), cfg)
            out.append(float(evaluate(est, log).to_dict()["map_mean"]))
    d, f = np.array(default), np.array(first)
    assert d.mean() < 1.5 and d.mean() < 0.5 * f.mean(), (d, f)
    assert (d < f).sum() >= 3, (d, f)


@pytest.mark.slow
def test_ro_fastslams_shared_start_up_beats_rings_on_first_sight_and_first_convergence() -> None:
    """Range-only circle (300 steps, σ_r 0.1 m, 5 beacons), 50 path particles, seeds 0-1: every
    variant maps the 5 beacons; with the shared start-up each beacon is within 0.3 m, while
    Herranz et al. 2016 Alg. 2 as written (``beacon_init="ring"``) and the shared filter entered
    at its first convergence (:data:`FIRST_CONVERGENCE`) leave the map's mean error above the
    shared start-up's in every run.

    Measured (seeds 0-3): shared 0.03-0.09 m mean beacon error (0.03-0.10 m mean pose error);
    rings 1.9-3.8 m (pose 0.50-0.98 m), beacons up to 10.8 m off; first convergence 1.0-4.9 m
    (pose 0.35-0.59 m): a margin of ~10 times the shared start-up's error in every run."""
    for seed in range(2):
        log = small_world(np.random.default_rng(300 + seed), steps=300, range_only=True)
        errs = {}
        for name, opts in (
            ("shared", {}),
            ("ring", {"beacon_init": "ring"}),
            ("first", FIRST_CONVERGENCE),
        ):
            cfg = ROFastSLAMConfig(particles=50, **opts)  # type: ignore[arg-type]
            est = run_ro_fastslam(log, np.random.default_rng(seed), cfg)
            assert sorted(est.landmarks) == [0, 1, 2, 3, 4], name
            errs[name] = _beacon_errors(est, log)
        assert errs["shared"].max() < 0.3, errs
        assert errs["ring"].mean() > errs["shared"].mean(), errs
        assert errs["first"].mean() > errs["shared"].mean(), errs
