"""The compiled kernels of the unscented filters (:mod:`slamkit.filtering._ukf_kernels`) equal the
numpy reference (``backend="numpy"``) on the same random numbers: the ``"cholesky-psd"`` root
(positive definite, semi-definite, a batch that falls back, a non-finite matrix), one proposal and
one landmark update on particle sets that disagree about their maps, and whole runs of UFastSLAM,
IUFastSLAM and Hf SLAM on sim-floor with the sensor offset zero and non-zero.

Tolerances: the two paths differ by rounding (libm's ``atan2``/``sin``/``cos`` against numpy's, a
different summation order); the pose root of a rank-deficient ``P`` turns a 10⁻¹⁶ relative
difference into ~10⁻¹⁰ absolute (the square root of the 10⁻¹² jitter's pivot), which is what the
whole-run tolerance of 10⁻⁹ allows for. Hf SLAM's cuckoo search replaces a nest only when its
fitness is strictly higher, so a 10⁻¹⁰ difference can flip a near-tie and the runs then part; it
is compared step by step from the same state (lockstep) instead.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

import slamkit.filtering.ufastslam as uf
import slamkit.filtering.ufastslam_updates as ufu
from slamkit.datasets import load
from slamkit.datasets.simulator import SimConfig, simulate
from slamkit.datasets.worlds import floor_world
from slamkit.errors import EstimatorError
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head
from slamkit.filtering import _ukf_kernels as kern
from slamkit.filtering.hfslam import HfSLAMConfig, HfSLAMRunner, _systems
from slamkit.filtering.particle_filter import run_particle_filter
from slamkit.filtering.resampling import normalize_log_weights
from slamkit.filtering.unscented import (
    PSD_JITTER,
    PSD_PIVOT_TOL,
    cholesky_psd,
    cholesky_psd_fast,
    matrix_sqrt,
)
from slamkit.models import BearingRangeSensor
from slamkit.types import Log

STEPS = 250  # poses of the whole-run comparisons
OFFSET = (0.3, -0.1, 0.05)


def _roots(S: np.ndarray) -> np.ndarray:
    out = np.empty_like(S)
    assert kern.psd_roots(np.ascontiguousarray(S), out, PSD_JITTER, PSD_PIVOT_TOL) == -1
    return out


def _random_cov(rng: np.random.Generator, n: int, m: int, rank: int) -> np.ndarray:
    G = rng.standard_normal((n, m, rank)) * rng.uniform(0.01, 2.0, (n, 1, 1))
    return G @ np.swapaxes(G, -1, -2)


# ------------------------------------------------------------------ the PSD root


@pytest.mark.parametrize("m", [2, 3, 5])
def test_psd_roots_equal_cholesky_psd_fast_on_definite_and_singular_batches(
    rng: np.random.Generator, m: int
) -> None:
    """Positive definite and rank-deficient batches: the jittered Cholesky factor, as LAPACK's
    (for a singular matrix the last pivot is √(10⁻¹² max S_ii + rounding): the rounding, ~n ε
    max S_ii, differs between the two, which moves the pivot by ~n ε √max S_ii / 2·10⁻⁶, about
    10⁻⁹ √max S_ii; the product L Lᵀ agrees to rounding)."""
    for rank in (m, m - 1):
        S = _random_cov(rng, 40, m, rank)
        L = _roots(S)
        scale = np.sqrt(S.diagonal(0, -2, -1).max())
        atol = 1e-12 * scale if rank == m else 1e-8 * scale
        np.testing.assert_allclose(L, cholesky_psd_fast(S), rtol=0, atol=atol)
        np.testing.assert_allclose(L @ np.swapaxes(L, -1, -2), S, rtol=0, atol=1e-10)
        assert np.all(np.triu(L, 1) == 0.0)


def test_psd_roots_fall_back_for_the_whole_batch_like_cholesky_psd_fast(
    rng: np.random.Generator,
) -> None:
    """One matrix with a negative direction beyond the jitter (and a zero matrix): the jittered
    factor fails, and every matrix of the batch gets the semi-definite factor."""
    S = _random_cov(rng, 12, 3, 2)
    S[4] -= 1e-6 * np.eye(3) * S[4].diagonal().max()  # indefinite: LAPACK fails
    S[7] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(
            S + PSD_JITTER * S.diagonal(0, -2, -1).max(-1)[:, None, None] * np.eye(3)
        )
    L = _roots(S)
    np.testing.assert_allclose(L, cholesky_psd(S), rtol=0, atol=1e-13)
    np.testing.assert_allclose(L, cholesky_psd_fast(S), rtol=0, atol=1e-13)
    assert np.all(L[7] == 0.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_covariance_raises_in_both_paths(bad: float) -> None:
    S = np.tile(np.eye(3), (5, 1, 1))
    S[3, 2, 1] = S[3, 1, 2] = bad
    with pytest.raises(EstimatorError, match=r"pose P: matrix at index \(3,\) has non-finite"):
        matrix_sqrt(S, "cholesky-psd", "pose P")
    with pytest.raises(EstimatorError, match=r"pose P: matrix at index \(3,\) has non-finite"):
        ufu._psd_roots(S, "pose P")


# ------------------------------------------------------------------ one step


def _particles(rng: np.random.Generator, N: int, L: int, singular: bool) -> uf.UParticles:
    x = np.column_stack([rng.normal(0, 0.3, N), rng.normal(0, 0.3, N), rng.normal(0, 0.2, N)])
    P = _random_cov(rng, N, 3, 2 if singular else 3) * 1e-2
    mu = rng.uniform(-8, 8, (N, L, 2))
    Sigma = _random_cov(rng, N * L, 2, 2).reshape(N, L, 2, 2) * 0.05
    seen = rng.random((N, L)) < 0.7
    seen[:, 0] = True  # one landmark every particle has, one none has
    seen[:, 1] = False
    return uf.UParticles(
        x, P, mu=mu, Sigma=Sigma, seen=seen, log_w=np.log(rng.dirichlet(np.ones(N)))
    )


def _obs(rng: np.random.Generator, st: uf.UParticles, cols: np.ndarray, sensor):
    truth = sensor.h(st.x[0], st.mu[0, cols])
    z = truth + rng.normal(0, [0.2, 0.05], truth.shape)
    R = np.tile(np.diag([0.2**2, 0.05**2]), (len(cols), 1, 1))
    R[:, 0, 1] = R[:, 1, 0] = 1e-4  # a correlated R exercises r01
    return z, R


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), OFFSET])
@pytest.mark.parametrize("iterations", [1, 3])
@pytest.mark.parametrize("noise", ["landmark", "R"])
@pytest.mark.parametrize("singular", [False, True])
def test_proposal_kernel_equals_numpy(
    rng: np.random.Generator, offset, iterations: int, noise: str, singular: bool
) -> None:
    """The sequential proposal over 9 rows (repeated landmarks, masks that differ per particle)
    and the landmark update of the step's first batch: kernel = numpy."""
    sensor = BearingRangeSensor(offset)
    st = _particles(rng, 23, 6, singular)
    cols = np.array([0, 2, 1, 3, 0, 4, 5, 2, 3])
    z, R = _obs(rng, st, cols, sensor)
    us_np = uf.UnscentedSet.create(2, 1.0, 2.0, 0.0, "cholesky-psd", "numpy")
    us_nb = dataclasses.replace(us_np, backend="numba")
    assert us_nb.compiled and not us_np.compiled
    a = uf.proposal(st, cols, z, R, sensor, us_np, iterations, noise)  # type: ignore[arg-type]
    b = uf.proposal(st, cols, z, R, sensor, us_nb, iterations, noise)  # type: ignore[arg-type]
    assert np.abs(a[0] - st.x).max() > 1e-3  # the updates moved the poses
    for u, v in zip(a, b, strict=True):
        np.testing.assert_allclose(v, u, rtol=1e-12, atol=1e-11)
    c = np.array([0, 2, 3, 4])
    for it in (1, iterations):
        a = uf.landmark_update(st.x, st.mu[:, c], st.Sigma[:, c], z[:4], R[:4], sensor, us_np, it)
        b = uf.landmark_update(st.x, st.mu[:, c], st.Sigma[:, c], z[:4], R[:4], sensor, us_nb, it)
        for u, v in zip(a, b, strict=True):
            np.testing.assert_allclose(v, u, rtol=1e-12, atol=1e-11)


def test_proposal_kernel_raises_on_a_non_finite_pose_covariance(rng: np.random.Generator) -> None:
    sensor = BearingRangeSensor()
    st = _particles(rng, 5, 3, False)
    P = st.P.copy()
    P[2, 0, 0] = np.nan
    st = dataclasses.replace(st, P=P)
    cols = np.array([0])
    z, R = _obs(rng, st, cols, sensor)
    for backend in ("numpy", "numba"):
        us = uf.UnscentedSet.create(2, 1.0, 2.0, 0.0, "cholesky-psd", backend)  # type: ignore[arg-type]
        with pytest.raises(EstimatorError, match="pose covariance.*(particle 2|index \\(2,\\))"):
            uf.proposal(st, cols, z, R, sensor, us, 1, "landmark")


# ------------------------------------------------------------------ whole runs


def _head(log: Log, k: int) -> Log:
    """The first ``k`` poses of ``log``."""
    return head(log, k - 1)


@pytest.fixture(scope="module", params=["zero", "offset"])
def floor_log(request) -> Log:
    if request.param == "zero":
        return _head(load("sim-floor", seed=3), STEPS)
    w = floor_world()
    w = dataclasses.replace(w, sensor=dataclasses.replace(w.sensor, offset=OFFSET))
    log = simulate(w, np.random.default_rng(3), SimConfig(), seed=3)
    assert np.allclose(log.sensor_offset, OFFSET)
    return _head(log, STEPS)


def _runner(log: Log, cfg: uf.UFastSLAMConfig, seed: int):
    sensor, Qr, zall, R = uf.prepare(log, cfg)
    runner = uf.make_runner(log, np.random.default_rng(seed), cfg, sensor)
    if isinstance(cfg, HfSLAMConfig):
        runner = HfSLAMRunner(
            runner.motion,
            runner.sensor,
            cfg,
            runner.rng,
            runner.particles,
            runner.index,
            systems=_systems(cfg, 2),
        )
    return runner, Qr, zall, R


def _max_diff(a: uf.UParticles, b: uf.UParticles) -> float:
    """Largest difference of the particle states and their normalised weights. The log-weights
    are sums of per-step log-likelihoods of −10…−1000 between resamplings, normalised by
    subtracting their log-sum: they agree to ~10⁻¹² relative of those sums, 10⁻⁹ absolute
    (measured 7·10⁻¹⁰ at most)."""
    np.testing.assert_allclose(b.log_w, a.log_w, rtol=0, atol=1e-8)
    w = [np.exp(normalize_log_weights(p.log_w)) for p in (a, b)]
    return max(
        [float(np.abs(getattr(a, f) - getattr(b, f)).max()) for f in ("x", "P", "mu", "Sigma")]
        + [float(np.abs(w[0] - w[1]).max())]
    )


CONFIGS = {
    "ufastslam": uf.UFastSLAMConfig(particles=10),
    "iufastslam": uf.UFastSLAMConfig(particles=10, iterations=3),
    "hfslam-no-cso": HfSLAMConfig(particles=10, cso=False),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_whole_run_kernel_equals_numpy(floor_log: Log, name: str) -> None:
    """250 steps of sim-floor on the same random numbers: trajectory, final particles (poses,
    covariances, landmark means and covariances, log-weights) and map equal to 10⁻⁹; the run
    resampled (so the weights mattered) and Hf SLAM's adapted R is the same. (Measured: at most
    2·10⁻¹⁰ on poses, 10⁻¹⁰ on landmark means.)"""
    out = {}
    for backend in ("numpy", "numba"):
        cfg = dataclasses.replace(CONFIGS[name], backend=backend)
        runner, Qr, zall, R = _runner(floor_log, cfg, 11)
        est = run_particle_filter(floor_log, runner, zall, R, Qr, name, {})
        out[backend] = (est, runner)
    (ea, ra), (eb, rb) = out["numpy"], out["numba"]
    assert ra.resample_count > 3 and ra.resample_count == rb.resample_count
    np.testing.assert_allclose(eb.poses, ea.poses, rtol=0, atol=1e-9)
    assert _max_diff(ra.particles, rb.particles) < 1e-9
    assert sorted(ea.landmarks) == sorted(eb.landmarks) and len(ea.landmarks) >= 10
    for i in ea.landmarks:
        np.testing.assert_allclose(eb.landmarks[i], ea.landmarks[i], rtol=0, atol=1e-9)
    if isinstance(ra, HfSLAMRunner):
        assert ra.adapt is not None and rb.adapt is not None
        assert len(ra.adapt.samples) > 50  # the adaptation ran
        np.testing.assert_allclose(rb.adapt.r, ra.adapt.r, rtol=1e-9, atol=0)


@pytest.mark.slow
def test_hfslam_with_cuckoo_search_kernel_equals_numpy_step_by_step(floor_log: Log) -> None:
    """Hf SLAM with cuckoo search and noise adaptation: from the numpy runner's state at every
    step, a copy switched to the kernels makes the same step (same random numbers): particles
    and adapted R equal to 10⁻⁹ at each of the 249 steps."""
    cfg = HfSLAMConfig(particles=10, backend="numpy")
    runner, Qr, zall, R = _runner(floor_log, cfg, 5)
    meas = floor_log.measurements
    sl = meas.at_pose(0)
    cols = np.array([runner.slot(int(i)) for i in meas.landmark_id[sl]], dtype=np.int64)
    runner.particles, _ = uf.observe_landmarks(
        runner.particles, cols, zall[sl], R[sl], runner.sensor, runner.us, 1
    )
    runner.finish(resample_now=False)
    worst = 0.0
    for k in range(floor_log.num_poses - 1):
        twin = copy.deepcopy(runner)
        twin.us = dataclasses.replace(twin.us, backend="numba")
        if twin.adapt is not None:
            twin.adapt.compiled = True
        sl = meas.at_pose(k + 1)
        args = (
            floor_log.controls[k],
            Qr[k],
            floor_log.dt[k],
            meas.landmark_id[sl],
            zall[sl],
            R[sl],
        )
        ma, _ = runner.step(*args)
        mb, _ = twin.step(*args)
        assert runner.last_resample is None or np.array_equal(
            runner.last_resample, twin.last_resample
        )
        worst = max(worst, _max_diff(runner.particles, twin.particles), np.abs(ma - mb).max())
        assert runner.adapt is not None and twin.adapt is not None
        np.testing.assert_allclose(twin.adapt.r, runner.adapt.r, rtol=1e-9, atol=0)
    assert runner.cso_iterations_run > 1000 and runner.resample_count > 3
    assert worst < 1e-9


def test_backend_option_through_the_registry() -> None:
    log = _head(load("sim-floor", seed=0), 30)
    a = run_method("iufastslam", log, 2, {"particles": 5, "backend": "numpy"})
    b = run_method("iufastslam", log, 2, {"particles": 5})
    assert a.params["backend"] == "numpy" and b.params["backend"] == "numba"
    np.testing.assert_allclose(b.poses, a.poses, rtol=0, atol=1e-9)
    with pytest.raises(EstimatorError, match="unknown backend 'cuda'"):
        uf.UFastSLAMConfig(backend="cuda")  # type: ignore[arg-type]


def test_kernels_import_and_run_where_no_cache_directory_is_writable(tmp_path) -> None:
    """A read-only clone with no writable user cache: numba refuses ``cache=True`` at import;
    the kernels then compile in memory and give the same root (a subprocess, so that this
    process's compiled kernels are not reused)."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json\nimport numpy as np\n"
        "from slamkit.filtering import _ukf_kernels as k\n"
        "S = np.array([[[4.0, 2.0], [2.0, 5.0]]]); out = np.empty_like(S)\n"
        "assert k.psd_roots(S, out, 1e-12, 1e-12) == -1\n"
        "print(json.dumps(out.tolist()))\n"
    )
    env = dict(
        os.environ,
        NUMBA_CACHE_DIR="/proc/slamkit-no-cache",
        NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator",
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    L = np.array(json.loads(res.stdout))
    np.testing.assert_allclose(
        L[0], np.linalg.cholesky(np.array([[4.0, 2.0], [2.0, 5.0]])), rtol=1e-12
    )
