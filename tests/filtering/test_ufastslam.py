"""UFastSLAM / IUFastSLAM: vectorised step = per-particle loop reference on the same random
numbers; the UKF pose update on a linear sensor = the Kalman filter, and iterating it changes
nothing there; seeded runs on sim-floor beat dead reckoning, and on range-only data map every
beacon; clear failures."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.filtering.ufastslam import (
    UFastSLAMConfig,
    UnscentedSet,
    UParticles,
    matrix_sqrt,
    pose_update,
    run_ufastslam,
    ufastslam_step,
)
from slamkit.geometry import wrap
from slamkit.models import AckermannModel, BearingRangeSensor
from slamkit.models.sensors import SensorModel
from slamkit.types import Estimate, Log, Measurements, MotionSpec, Truth
from tests.helpers.worlds import small_world

# ------------------------------------------------------------------ a per-particle reference


def _ut_points(x, A, gamma):
    n = len(x)
    return [x] + [x + gamma * A[:, i] for i in range(n)] + [x - gamma * A[:, i] for i in range(n)]


def _zmean(Z, wm):
    z = sum(w * zi for w, zi in zip(wm, Z, strict=True))
    z[1] = np.arctan2(
        sum(w * np.sin(zi[1]) for w, zi in zip(wm, Z, strict=True)),
        sum(w * np.cos(zi[1]) for w, zi in zip(wm, Z, strict=True)),
    )
    return z


def _res(a, b):
    d = a - b
    d[1] = wrap(d[1])
    return d


def reference_step(x, P, mu, Sig, seen, logw, model, sensor, u, Qr, dt, cols, z, R, us, normal):
    """One UFastSLAM step, one particle and one sigma point at a time (the Hf SLAM paper,
    eqs. 21-36); ``u`` one control, or one per particle (a control offset)."""
    N = len(x)
    U = np.broadcast_to(np.asarray(u, dtype=float), (N, np.shape(u)[-1]))
    x, P, mu, Sig, seen, logw = x.copy(), P.copy(), mu.copy(), Sig.copy(), seen.copy(), logw.copy()
    for p in range(N):
        wa = us.aug
        c = Qr.shape[0]
        A = np.zeros((3 + c, 3 + c))
        if P[p].any():
            A[:3, :3] = matrix_sqrt(P[p], us.method)
        A[3:, 3:] = Qr
        pts = _ut_points(np.concatenate([x[p], np.zeros(c)]), A, wa.gamma)
        Xp = [model.predict(s[:3], U[p] + s[3:], dt) for s in pts]
        xm = sum(w * s for w, s in zip(wa.wm, Xp, strict=True))
        xm[2] = np.arctan2(
            sum(w * np.sin(s[2]) for w, s in zip(wa.wm, Xp, strict=True)),
            sum(w * np.cos(s[2]) for w, s in zip(wa.wm, Xp, strict=True)),
        )
        Pm = np.zeros((3, 3))
        for w, s in zip(wa.wc, Xp, strict=True):
            d = s - xm
            d[2] = wrap(d[2])
            Pm += w * np.outer(d, d)
        x[p], P[p] = xm, Pm
        if len(cols) == 0:
            continue
        # proposal, one observation after the other (joint pose+landmark sigma points)
        wj = us.joint
        for j, col in enumerate(cols):
            if not seen[p, col]:
                continue
            A5 = np.zeros((5, 5))
            A5[:3, :3] = matrix_sqrt(P[p], us.method)
            A5[3:, 3:] = matrix_sqrt(Sig[p, col], us.method)
            pts = _ut_points(np.concatenate([x[p], mu[p, col]]), A5, wj.gamma)
            Z = [sensor.h(s[:3], s[3:]) for s in pts]
            zh = _zmean(Z, wj.wm)
            Pzz = sum(
                w * np.outer(_res(zi, zh), _res(zi, zh)) for w, zi in zip(wj.wc, Z, strict=True)
            )
            Pxz = sum(
                w * np.outer(s[:3] - x[p], _res(zi, zh))
                for w, s, zi in zip(wj.wc, pts, Z, strict=True)
            )
            Pvv = Pzz + R[j]
            K = Pxz @ np.linalg.inv(Pvv)
            nu = _res(z[j], zh)
            logw[p] += -0.5 * (
                nu @ np.linalg.solve(Pvv, nu) + np.log(np.linalg.det(2 * np.pi * Pvv))
            )
            x[p] = x[p] + K @ nu
            x[p, 2] = wrap(x[p, 2])
            P[p] = P[p] - K @ Pvv @ K.T
            P[p] = 0.5 * (P[p] + P[p].T)
        x[p] = x[p] + matrix_sqrt(P[p], us.method) @ normal[p]
        x[p, 2] = wrap(x[p, 2])
        P[p] = 0.0
        # landmarks
        wl = us.lm
        for j, col in enumerate(cols):
            if seen[p, col]:
                pts = _ut_points(mu[p, col], matrix_sqrt(Sig[p, col], us.method), wl.gamma)
                Z = [sensor.h(x[p], s) for s in pts]
                zh = _zmean(Z, wl.wm)
                S = (
                    sum(
                        w * np.outer(_res(zi, zh), _res(zi, zh))
                        for w, zi in zip(wl.wc, Z, strict=True)
                    )
                    + R[j]
                )
                Pmz = sum(
                    w * np.outer(s - mu[p, col], _res(zi, zh))
                    for w, s, zi in zip(wl.wc, pts, Z, strict=True)
                )
                K = Pmz @ np.linalg.inv(S)
                mu[p, col] = mu[p, col] + K @ _res(z[j], zh)
                Sig[p, col] = Sig[p, col] - K @ S @ K.T
            else:
                pts = _ut_points(z[j], matrix_sqrt(R[j], us.method), wl.gamma)
                M = [sensor.inverse(x[p], s) for s in pts]
                m = sum(w * s for w, s in zip(wl.wm, M, strict=True))
                mu[p, col] = m
                Sig[p, col] = sum(w * np.outer(s - m, s - m) for w, s in zip(wl.wc, M, strict=True))
                seen[p, col] = True
    return x, P, mu, Sig, seen, logw


@pytest.mark.parametrize("per_particle", [False, True])
@pytest.mark.parametrize(
    ("method", "backend"), [("clip", "numpy"), ("cholesky-psd", "numpy"), ("cholesky-psd", "numba")]
)
def test_vectorised_step_equals_loop_reference(
    rng: np.random.Generator, method: str, backend: str, per_particle: bool
) -> None:
    """One step of 6 particles = the per-particle, per-sigma-point reference, for the numpy
    updates (two square roots) and the compiled ones; with one control for all, or
    (``per_particle``) each particle's own, as a control offset gives them."""
    N, L = 6, 4
    model = AckermannModel(1.0)
    sensor = BearingRangeSensor((0.2, 0.1, 0.05))
    us = UnscentedSet.create(2, 1.0, 2.0, 0.0, method, backend)  # type: ignore[arg-type]
    assert us.compiled == (backend == "numba")
    x = np.column_stack([rng.normal(0, 0.1, (N, 2)), rng.normal(0.3, 0.05, N)])
    B = rng.normal(0, 0.05, (N, 3, 3))
    P = B @ np.swapaxes(B, -1, -2)
    mu = rng.uniform(2, 8, (N, L, 2))
    C = rng.normal(0, 0.2, (N, L, 2, 2))
    Sig = C @ np.swapaxes(C, -1, -2) + 0.01 * np.eye(2)
    seen = np.ones((N, L), bool)
    seen[:, 3] = False
    seen[2, 1] = False
    logw = np.log(rng.dirichlet(np.ones(N)))
    st = UParticles(x, P, mu=mu, Sigma=Sig, seen=seen, log_w=logw)
    u, dt = np.array([1.0, 0.1]), 0.1
    if per_particle:
        u = u + rng.normal(0.0, [0.1, 0.02], (N, 2))
    Qr = np.linalg.cholesky(np.diag([0.2**2, (3 * np.pi / 180) ** 2]))
    cols = np.array([0, 1, 3, 2])
    true_pose = np.array([0.1, 0.0, 0.3])
    z = np.array([sensor.h(true_pose, mu[0, c]) for c in cols]) + rng.normal(0, 0.05, (4, 2))
    R = np.tile(np.diag([0.1**2, (np.pi / 180) ** 2]), (4, 1, 1))
    normal = rng.standard_normal((N, 3))
    out = ufastslam_step(st, model, sensor, u, Qr, dt, cols, z, R, us, normal)
    ref = reference_step(
        x, P, mu, Sig, seen, logw, model, sensor, u, Qr, dt, cols, z, R, us, normal
    )
    for a, b in zip([out.x, out.P, out.mu, out.Sigma, out.seen, out.log_w], ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.2, 0.1, 0.05)])
def test_compiled_bearing_range_pose_update_equals_the_numpy_one(
    rng: np.random.Generator, offset: tuple[float, float, float]
) -> None:
    """The compiled bearing-range pose update (explicit algebra, reordered sigma points, the IUKF
    iterate carried as ``x_i = x + A y_i``) = the numpy stacked-sigma-point update with its
    pseudo-inverse, UKF and 3 IUKF iterations, pose-only and joint sigma points, on a singular
    (rank-2) pose covariance and headings near ±π."""
    import dataclasses

    from slamkit.filtering.ufastslam_updates import proposal

    N = 7
    sensor = BearingRangeSensor(offset)
    us_np = UnscentedSet.create(2, 1.0, 2.0, 0.0, "cholesky-psd", "numpy")
    us_nb = dataclasses.replace(us_np, backend="numba")
    x = np.column_stack([rng.normal(0, 0.1, (N, 2)), rng.normal(3.1, 0.05, N)])
    B = rng.normal(0, 0.05, (N, 3, 2))
    C = rng.normal(0, 0.2, (N, 1, 2, 2))
    st = UParticles(
        x,
        B @ np.swapaxes(B, -1, -2),
        mu=rng.uniform(2, 8, (N, 1, 2)),
        Sigma=C @ np.swapaxes(C, -1, -2) + 0.01 * np.eye(2),
        seen=np.ones((N, 1), bool),
        log_w=np.zeros(N),
    )
    z, R = np.array([[5.0, 2.0]]), np.diag([0.01, 0.0003])[None]
    cols = np.zeros(1, np.int64)
    for it in (1, 3):
        for noise in ("R", "landmark"):
            fast = proposal(st, cols, z, R, sensor, us_nb, it, noise)  # type: ignore[arg-type]
            ref = proposal(st, cols, z, R, sensor, us_np, it, noise)  # type: ignore[arg-type]
            np.testing.assert_allclose(fast[0], ref[0], rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(fast[1], ref[1], rtol=1e-9, atol=1e-14)
            np.testing.assert_allclose(fast[2], ref[2], rtol=1e-10)
            assert not np.allclose(fast[0], x)  # the update moved the poses


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.2, 0.1, 0.05)])
def test_compiled_bearing_range_landmark_update_equals_the_numpy_one(
    rng: np.random.Generator, offset: tuple[float, float, float]
) -> None:
    """The compiled landmark update (eqs. 31-35; iterated, Yan et al. 2011 eq. 30, with the
    iterate carried as ``μ_i = μ + B y_i``) = the numpy one with ``Σ⁻¹``, at headings near
    ±π."""
    import dataclasses

    from slamkit.filtering.ufastslam_updates import landmark_update

    N, J = 6, 4
    sensor = BearingRangeSensor(offset)
    us_np = UnscentedSet.create(2, 1.0, 2.0, 0.0, "cholesky-psd", "numpy")
    us_nb = dataclasses.replace(us_np, backend="numba")
    x = np.column_stack([rng.normal(0, 0.1, (N, 2)), rng.normal(3.1, 0.05, N)])
    mu = rng.uniform(2, 8, (N, J, 2))
    C = rng.normal(0, 0.2, (N, J, 2, 2))
    Sig = C @ np.swapaxes(C, -1, -2) + 0.01 * np.eye(2)
    z = np.column_stack([rng.uniform(3, 8, J), rng.uniform(-3, 3, J)])
    R = np.tile(np.diag([0.01, 0.0003]), (J, 1, 1))
    for it in (1, 3):
        fast = landmark_update(x, mu, Sig, z, R, sensor, us_nb, it)
        ref = landmark_update(x, mu, Sig, z, R, sensor, us_np, it)
        for u, v in zip(fast, ref, strict=True):
            np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12)
        assert not np.allclose(fast[0], mu)  # the update moved the landmarks


class LinearSensor(SensorModel):
    """``h = m − p`` (position difference): a linear model, where the UKF is the Kalman filter."""

    dim = 2

    def h(self, pose, landmark):
        return np.asarray(landmark, float) - np.asarray(pose, float)[..., :2]

    def jacobians(self, pose, landmark):  # pragma: no cover - not used
        raise NotImplementedError


def test_ukf_pose_update_is_kalman_on_linear_model_and_iterations_change_nothing(
    rng: np.random.Generator,
) -> None:
    N = 5
    us = UnscentedSet.create(2, 1.0, 2.0, 0.0, "clip")
    x = rng.normal(size=(N, 3))
    B = rng.normal(0, 0.3, (N, 3, 3))
    P = B @ np.swapaxes(B, -1, -2) + 0.01 * np.eye(3)
    mu = rng.normal(size=(N, 2))
    R = np.diag([0.04, 0.09])
    z = rng.normal(size=2)
    sensor = LinearSensor()
    H = np.array([[-1.0, 0, 0], [0, -1.0, 0]])
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    nu = z - (mu - x[:, :2])
    x_kf = x + (K @ nu[..., None])[..., 0]
    P_kf = P - K @ S @ np.swapaxes(K, -1, -2)
    for it in (1, 3):
        xu, Pu, lw = pose_update(x, P, mu, R, z, sensor, us, iterations=it)
        np.testing.assert_allclose(xu[:, :2], x_kf[:, :2], atol=1e-10)
        np.testing.assert_allclose(wrap(xu[:, 2] - x_kf[:, 2]), 0, atol=1e-10)
        np.testing.assert_allclose(Pu, P_kf, atol=1e-10)
    ll = [
        -0.5 * (n @ np.linalg.solve(s, n) + np.log(np.linalg.det(2 * np.pi * s)))
        for n, s in zip(nu, S, strict=True)
    ]
    np.testing.assert_allclose(lw, ll, atol=1e-10)


def test_iterated_pose_update_beats_the_single_one_on_a_nonlinear_model(
    rng: np.random.Generator,
) -> None:
    """A bearing-range observation (σ 5 cm, 0.01 rad) of a landmark 3 m off a pose prior with
    σ = 1 m, 1 m, 0.5 rad: the single UKF update linearises over a spread where atan2 and the
    range are far from linear, the iterated one (3 iterations, Yan et al. 2011) relinearises at
    its iterate. 2000 independent problems (true pose drawn from the prior, the landmark where a
    noisy measurement z puts it): the iterated update's mean squared position error to the true
    pose is lower. Measured over three seeds: the paired difference 6.5-6.7 standard errors
    above 0; the bound is 3 (a chance failure ≈ 10⁻⁴ under a normal approximation). With a
    small prior (σ 0.3 m, 0.1 rad) the two agree (difference 1-2 standard errors, 0.4 %)."""
    from slamkit.models import BearingRangeSensor

    N = 2000
    us = UnscentedSet.create(2, 1.0, 2.0, 0.0, "clip")
    sensor = BearingRangeSensor()
    P0 = np.diag([1.0, 1.0, 0.25])
    R = np.diag([0.05**2, 0.01**2])
    z = np.array([3.0, 0.3])
    p = rng.multivariate_normal(np.zeros(3), P0, N)
    mu = np.asarray(sensor.inverse(p, z[None] - rng.multivariate_normal(np.zeros(2), R, N)))
    err = {}
    for it in (1, 3):
        xu, _, _ = pose_update(np.zeros((N, 3)), np.tile(P0, (N, 1, 1)), mu, R, z, sensor, us, it)
        err[it] = ((xu[:, :2] - p[:, :2]) ** 2).sum(1)
    d = err[1] - err[3]
    assert d.mean() > 3 * d.std(ddof=1) / np.sqrt(N), (err[1].mean(), err[3].mean())


@pytest.fixture(scope="module")
def floor_logs():
    from slamkit.datasets import load

    return [load("sim-floor", seed=s) for s in (11, 12, 13)]


@pytest.mark.slow
def test_beats_dead_reckoning_on_sim_floor(floor_logs) -> None:
    """3 seeded runs, 10 particles: UFastSLAM's ATE RMSE is below 0.1 m (measured ≈ 0.02 m,
    FastSLAM 2.0 ≈ 0.02 m) and below dead reckoning's on every run."""
    from slamkit.evaluation import evaluate
    from slamkit.filtering.dead_reckoning import dead_reckoning

    for i, log in enumerate(floor_logs):
        est = run_ufastslam(log, np.random.default_rng(i), UFastSLAMConfig(particles=10))
        e = evaluate(est, log).values
        dr = evaluate(dead_reckoning(log), log).values
        assert e["ate_rmse"] < 0.1
        assert e["ate_rmse"] < dr["ate_rmse"]
        assert e["map_mean"] < 0.1


def test_strict_cholesky_names_the_step(floor_logs) -> None:
    """A two-input motion model makes the predicted pose covariance from a sampled pose
    (rank 2 + curvature) lose definiteness: sqrt_method='cholesky' says where."""
    with pytest.raises(EstimatorError, match=r"step \d+: .*not positive definite"):
        run_ufastslam(
            floor_logs[0],
            np.random.default_rng(0),
            UFastSLAMConfig(particles=5, sqrt_method="cholesky"),
        )


def test_registered_methods(floor_logs) -> None:
    from slamkit.experiments.methods import get_method, run_method

    log = floor_logs[0].replace(
        times=floor_logs[0].times[:41],
        controls=floor_logs[0].controls[:40],
        measurements=floor_logs[0].measurements.select(floor_logs[0].measurements.pose_index <= 40),
        truth=None,
    )
    est = run_method("iufastslam", log, seed=1, options={"particles": "7"})
    assert (
        est.method == "iufastslam"
        and est.params["iterations"] == 3
        and est.params["particles"] == 7
    )
    assert get_method("ufastslam").config_type().iterations == 1
    assert get_method("hfslam").config_type().ifls and get_method("hfslam").config_type().cso


def test_unknown_association_is_refused(floor_logs) -> None:
    log = floor_logs[0]
    meas = log.measurements
    hidden = type(meas)(
        meas.pose_index, np.full(len(meas), -1), meas.range, meas.bearing, meas.time
    )
    with pytest.raises(EstimatorError, match="known data association"):
        run_ufastslam(
            log.replace(measurements=hidden, truth=None),
            np.random.default_rng(0),
            UFastSLAMConfig(particles=3),
        )


def test_range_only_ufastslam_maps_every_beacon_of_a_small_world() -> None:
    """Range-only circle (300 steps, σ_r 0.1 m, 5 beacons seen at every step), 30 particles,
    3 seeds: the beacons start in the shared start-up (:mod:`slamkit.filtering.beacon_pf`),
    every one enters and ends within 0.3 m of the truth, mean pose error below 0.2 m.

    Measured: beacons within 0.03-0.08 m, mean pose error 0.05-0.07 m. A start-up that enters
    a beacon after 3 ranges without the mirror test, placed from the particles' poses of the
    step before the range, fails: 2-4 of the 5 beacons entered, up to 3.8 m off, mean pose
    error up to 0.79 m."""
    for seed in range(3):
        log = small_world(np.random.default_rng(300 + seed), steps=300, range_only=True)
        est = run_ufastslam(log, np.random.default_rng(seed), UFastSLAMConfig(particles=30))
        assert log.truth is not None
        assert sorted(est.landmarks) == sorted(log.truth.landmarks)
        for i, m in est.landmarks.items():
            assert np.linalg.norm(m - log.truth.landmarks[i]) < 0.3
        err = np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1)
        assert err.mean() < 0.2


def test_joint_proposal_equals_sequential_on_linear_model(rng: np.random.Generator) -> None:
    """Stacking J observations into one update equals J sequential updates when h is linear
    (proposal_mode='joint' vs the paper's 'sequential'), mean, covariance and weight."""
    from slamkit.filtering.ufastslam import proposal

    N, L = 4, 3
    us = UnscentedSet.create(2, 1.0, 2.0, 0.0, "clip")
    B = rng.normal(0, 0.3, (N, 3, 3))
    C = rng.normal(0, 0.3, (N, L, 2, 2))
    seen = np.ones((N, L), bool)
    seen[1, 2] = False
    st = UParticles(
        rng.normal(size=(N, 3)),
        B @ np.swapaxes(B, -1, -2) + 0.01 * np.eye(3),
        mu=rng.normal(size=(N, L, 2)),
        Sigma=C @ np.swapaxes(C, -1, -2) + 0.01 * np.eye(2),
        seen=seen,
        log_w=np.zeros(N),
    )
    cols = np.array([0, 2, 1])
    z = rng.normal(size=(3, 2))
    R = np.tile(np.diag([0.04, 0.09]), (3, 1, 1))
    for noise in ("landmark", "R"):
        a = proposal(st, cols, z, R, LinearSensor(), us, 1, noise, "sequential")
        b = proposal(st, cols, z, R, LinearSensor(), us, 1, noise, "joint")
        for u, v in zip(a, b, strict=True):
            np.testing.assert_allclose(u, v, atol=1e-10)


# ------------------------------------------------------------------ fast path = general code, ML


def _lever_arm_world(rng: np.random.Generator, steps: int = 60) -> Log:
    """A unicycle on a circle seeing 7 landmarks (two of them 0.8 m apart) through a sensor
    mounted 0.4 m ahead and 0.2 m left, ids hidden: the per-particle ML association then makes
    particles disagree about which landmarks they have, so the masked update paths run; the
    filter is told half the true measurement sigmas, so the gate splits the particles more
    often."""
    from slamkit.models import UnicycleModel

    lm = np.array(
        [[3.5, 0.5], [0.5, 5.0], [-2.0, 3.5], [4.0, 6.0], [1.0, 2.5], [1.8, 2.5], [-1.0, 0.5]]
    )
    offset = (0.4, 0.2, 0.0)
    sensor, model, dt = BearingRangeSensor(offset), UnicycleModel(), 0.1
    sv, sw, sr, sb = 0.1, 0.05, 0.3, 0.05
    truth = model.integrate(np.zeros(3), np.tile([1.0, 0.25], (steps, 1)), dt)
    u = np.tile([1.0, 0.25], (steps, 1)) + rng.standard_normal((steps, 2)) * [sv, sw]
    k = np.repeat(np.arange(1, steps + 1), len(lm))
    ids = np.tile(np.arange(len(lm)), steps)
    z = sensor.h(truth[k], lm[ids]) + rng.standard_normal((len(k), 2)) * [sr, sb]
    times = np.arange(steps + 1) * dt
    return Log(
        name="lever-arm-world",
        times=times,
        controls=u,
        motion=MotionSpec("velocity"),
        control_cov=np.diag([sv**2, sw**2]),
        measurements=Measurements(k, np.full(len(k), -1), z[:, 0], z[:, 1], times[k]),
        meas_cov=np.diag([(sr / 2) ** 2, (sb / 2) ** 2]),
        initial_pose=np.zeros(3),
        initial_cov=np.eye(3) * 1e-12,
        sensor_offset=np.asarray(offset),
        truth=Truth(times, truth, {i: lm[i] for i in range(len(lm))}),
    )


@pytest.mark.parametrize("iterations", [1, 3])
def test_compiled_path_equals_numpy_code_with_ml_association(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch, iterations: int
) -> None:
    """Whole runs with unknown association (``association="ml"``, per-particle maps that differ,
    a sensor lever arm): the compiled bearing-range pose and landmark updates (the default
    backend) give the trajectory, map and association ids of the numpy stacked-sigma-point code
    (``backend="numpy"``) on the same random numbers."""
    import dataclasses

    import slamkit.filtering.ufastslam_updates as uf

    log = _lever_arm_world(rng)
    cfg = UFastSLAMConfig(particles=15, association="ml", iterations=iterations)
    fast = run_ufastslam(log, np.random.default_rng(3), cfg)
    calls = {"pose": 0, "lm": 0}

    def count(name, f):
        def g(*a):
            calls[name] += 1
            return f(*a)

        return g

    mixed = []  # steps where some particles have a row's landmark and others do not
    proposal = uf.proposal

    def spy(st, cols, *a):
        seen = st.seen[:, cols]
        mixed.append(bool((seen.any(0) & ~seen.all(0)).any()))
        return proposal(st, cols, *a)

    monkeypatch.setattr(uf, "proposal", spy)
    monkeypatch.setattr(uf, "pose_update", count("pose", uf.pose_update))
    monkeypatch.setattr(uf, "landmark_update", count("lm", uf.landmark_update))
    slow = run_ufastslam(log, np.random.default_rng(3), dataclasses.replace(cfg, backend="numpy"))
    assert calls["pose"] > 50 and calls["lm"] > 50  # the numpy code did run
    assert sum(mixed) >= 5  # and on particle sets that disagree
    np.testing.assert_allclose(fast.poses, slow.poses, rtol=0, atol=1e-8)
    assert sorted(fast.landmarks) == sorted(slow.landmarks)
    for i in fast.landmarks:
        np.testing.assert_allclose(fast.landmarks[i], slow.landmarks[i], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(fast.params["association_ids"], slow.params["association_ids"])


@pytest.mark.parametrize(
    ("method", "association"), [("ufastslam", "known"), ("ufastslam", "ml"), ("hfslam", "known")]
)
def test_control_offset_learns_an_unmodelled_yaw_rate_offset(method: str, association: str) -> None:
    """FastSLAM's planted-offset test (``check_learns_a_yaw_rate_offset``) for UFastSLAM (known
    ids and ML) and Hf SLAM. Measured when written (known ids): without the offset a pose RMSE
    of 0.57-0.96 m, with it the offset 0.000-0.004 rad/s off and the RMSE 0.02-0.14 m."""
    from slamkit.filtering.hfslam import HfSLAMConfig, run_hfslam
    from tests.helpers.fastslam import check_learns_a_yaw_rate_offset

    run, config = (
        (run_ufastslam, UFastSLAMConfig) if method == "ufastslam" else (run_hfslam, HfSLAMConfig)
    )

    def run_with(log: Log, rng: np.random.Generator, sigmas: tuple[float, ...] | None) -> Estimate:
        cfg = config(particles=50, control_bias_sigmas=sigmas, association=association)  # type: ignore[arg-type]
        return run(log, rng, cfg)  # type: ignore[arg-type]

    check_learns_a_yaw_rate_offset(run_with)
