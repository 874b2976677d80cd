"""Unknown data association inside the filters: EKF (nearest neighbour, JCBB) and FastSLAM
(per-particle maximum likelihood).

Tiers: a closed case where NN pairs wrongly and JCBB rightly (EKF); the vectorised ML step equals
a loop over particles on the same random numbers; ``association="known"`` equals the pure EKF core
run by hand (guards the in-place predict); seeded runs on sim-large with the ids hidden, scored
against ``Truth.association``; Montemerlo pruning of an injected spurious detection.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import slamkit.datasets as ds
from slamkit import association as da
from slamkit.association import hide_associations
from slamkit.errors import SlamkitError
from slamkit.evaluation import score_association
from slamkit.experiments.runner import head
from slamkit.filtering.ekf import (
    EKFConfig,
    EKFSlam,
    run_ekf,
)
from slamkit.filtering.ekf_core import augment_inverse, ekf_predict, ekf_update
from slamkit.filtering.fastslam import (
    FastSLAMConfig,
    ParticleSet,
    StepDraws,
    fastslam_step_ml,
    psd_sqrt,
    run_fastslam,
)
from slamkit.filtering.particle_core import MLOptions
from slamkit.geometry import wrap
from slamkit.models import BearingRangeSensor, UnicycleModel
from slamkit.types import Log, Measurements, Truth
from tests.helpers.descriptors import check_descriptor_sums, planted_descriptors
from tests.helpers.fastslam import reference_step
from tests.helpers.twin import twin_world, twin_world_ekf
from tests.helpers.worlds import small_world


def test_configs_reject_association_values_they_do_not_have() -> None:
    with pytest.raises(SlamkitError, match="association must be one of"):
        EKFConfig(association="ml")  # type: ignore[arg-type]
    with pytest.raises(SlamkitError, match="association must be one of"):
        FastSLAMConfig(association="jcbb")  # type: ignore[arg-type]
    with pytest.raises(SlamkitError, match="assoc_accept_prob"):
        EKFConfig(association="nn", assoc_accept_prob=0.99999, assoc_new_prob=0.9)


# ------------------------------------------------------------------ closed case: NN vs JCBB


def _two_landmark_ekf(association: str) -> tuple[EKFSlam, np.ndarray]:
    """Two landmarks 10 m ahead at bearings ±0.05 rad, a heading uncertain by σ 0.05 rad, and
    the scan from a true heading 0.06 rad off: both measured bearings shift by −0.06, so z₂ lies
    nearer L₁ (0.04) than L₂ (0.06) individually, while only the correct pairing has innovations
    that agree as the shared heading error predicts."""
    cfg = EKFConfig(association=association, assoc_prune=False)  # type: ignore[arg-type]
    f = EKFSlam(
        UnicycleModel(),
        np.zeros(3),
        np.zeros(3),
        np.diag([1e-8, 1e-8, 0.05**2]),
        cfg,
        np.random.default_rng(0),
    )
    sensor = BearingRangeSensor()
    lm = np.array(
        [[10 * np.cos(-0.05), 10 * np.sin(-0.05)], [10 * np.cos(0.05), 10 * np.sin(0.05)]]
    )
    for i, m in enumerate(lm):  # put both landmarks in the state with tiny covariance
        f.index[i] = len(f.x)
        f.x, f.P = augment_inverse(f.x, f.P, m, np.zeros((2, 3)), np.eye(2), np.eye(2) * 1e-6)
    f.next_id = 2
    z = sensor.h(np.array([0.0, 0.0, 0.06]), lm)  # exact measurements from the true pose
    return f, z


def test_nn_pairs_wrongly_and_jcbb_rightly_under_a_shared_heading_error() -> None:
    R = np.tile(np.diag([0.01**2, 0.002**2]), (2, 1, 1))
    f, z = _two_landmark_ekf("nn")
    ids_nn = f.observe_unknown(z[:, 0], z[:, 1], R)
    f, z = _two_landmark_ekf("jcbb")
    ids_jc = f.observe_unknown(z[:, 0], z[:, 1], R)
    assert ids_nn.tolist() == [1, 0]  # greedy NN: z₂ → L₁ first, then z₁ → L₂ (inside the gate)
    assert ids_jc.tolist() == [0, 1]
    # and JCBB's update moved the heading to the truth (both innovations say 0.06)
    assert abs(f.x[2] - 0.06) < 0.005


# ------------------------------------------------------------------ regression: known = pure core


def test_known_association_equals_the_pure_core_run_by_hand() -> None:
    """run_ekf(association='known') = ekf_predict/ekf_update/augment_inverse in a loop, bit for
    bit (the wrapper's in-place predict and the association plumbing change nothing)."""
    log = small_world(np.random.default_rng(3), steps=60)
    est = run_ekf(log, np.random.default_rng(0), EKFConfig())
    sensor = BearingRangeSensor()
    model = UnicycleModel()
    x, P = log.initial_pose.copy(), log.initial_cov.copy()
    index: dict[int, int] = {}
    meas = log.measurements
    R = log.meas_cov
    for k in range(log.num_poses):
        if k:
            x, P = ekf_predict(x, P, model, log.controls[k - 1], log.control_cov, log.dt[k - 1])
        sl = meas.at_pose(k)
        for lid, r, b in zip(meas.landmark_id[sl], meas.range[sl], meas.bearing[sl], strict=True):
            zz = np.array([r, b])
            if lid not in index:
                Gx, Gz = sensor.inverse_jacobians(x[:3], zz)
                index[int(lid)] = len(x)
                x, P = augment_inverse(x, P, sensor.inverse(x[:3], zz), Gx, Gz, R)
                continue
            c = index[int(lid)]
            Hx, Hm = sensor.jacobians(x[:3], x[c : c + 2])
            nu = sensor.residual(zz, sensor.h(x[:3], x[c : c + 2]))
            x, P, _ = ekf_update(x, P, [0, 1, 2, c, c + 1], np.concatenate([Hx, Hm], 1), nu, R)
            x[2] = wrap(x[2])
    np.testing.assert_array_equal(est.poses[-1], x[:3])
    np.testing.assert_array_equal(est.pose_covariances[-1], P[:3, :3])
    for lid, c in index.items():
        np.testing.assert_array_equal(est.landmarks[lid], x[c : c + 2])


# ------------------------------------------------------------------ ML step = reference loop


def _ml_reference(
    ps,
    model,
    sensor,
    u,
    Q,
    dt,
    z,
    R,
    variant,
    draws,
    acc,
    new,
    motion_noise,  # type: ignore[no-untyped-def]
    desc=None,
    sigma_d=None,
):
    """Per-particle ML association written particle by particle and landmark by landmark, then
    the particle's step by the known-id reference on its paired and new rows. With descriptors
    ``desc (M,)`` of σ ``sigma_d`` (``ps.desc_sum``/``desc_n`` the particles' sums), each pair's
    test and likelihood gain the descriptor's scalar Gaussian, its gates a degree of freedom,
    and a new row's p0 is at the 3-dof gate with σ_d² in the volume; a row with one against a
    slot without one gains p0's descriptor share (2 degrees of freedom)."""
    acc3, new3 = da.gates(3)
    N, L = ps.seen.shape
    M = len(z)
    assoc = np.full((N, M), da.REJECT)
    out = []
    for i in range(N):  # the reference loop over particles
        if variant == "2.0":
            xa = model.predict(ps.poses[i], u, dt)
            _, G = model.jacobians(ps.poses[i], u, dt)
            Px = G @ Q @ G.T
        elif motion_noise == "pose":
            _, G = model.jacobians(ps.poses[i], u, dt)
            xa = model.predict(ps.poses[i], u, dt) + G @ psd_sqrt(Q) @ draws.motion[i]
            xa[2] = wrap(xa[2])
            Px = np.zeros((3, 3))
        else:
            xa = model.predict(ps.poses[i], u + psd_sqrt(Q) @ draws.motion[i], dt)
            Px = np.zeros((3, 3))
        ll = np.full((M, L), -np.inf)
        D2 = np.full((M, L), np.inf)
        ll_d = np.zeros((M, L))
        dof3 = np.zeros((M, L), bool)
        for j in range(L):
            if not ps.seen[i, j]:
                continue
            Hx, Hm = sensor.jacobians(xa, ps.mu[i, j])
            zh = sensor.h(xa, ps.mu[i, j])
            for m in range(M):
                S = Hx @ Px @ Hx.T + Hm @ ps.Sigma[i, j] @ Hm.T + R[m]
                nu = sensor.residual(z[m], zh)
                D2[m, j] = nu @ np.linalg.solve(S, nu)
                ll[m, j] = -0.5 * (D2[m, j] + np.log(np.linalg.det(2 * np.pi * S)))
                if sigma_d is not None and ps.desc_n[i, j] > 0 and np.isfinite(desc[m]):
                    s2 = sigma_d**2 * (1 + 1 / ps.desc_n[i, j])
                    q = (desc[m] - ps.desc_sum[i, j] / ps.desc_n[i, j]) ** 2 / s2
                    D2[m, j] += q
                    ll[m, j] += -0.5 * (q + np.log(2 * np.pi * s2))
                    ll_d[m, j] = -0.5 * (q + np.log(2 * np.pi * s2))
                    dof3[m, j] = True
                elif sigma_d is not None and np.isfinite(desc[m]):  # a slot without one
                    ll_d[m, j] = -0.5 * (new3 - new + np.log(2 * np.pi * sigma_d**2))
                    ll[m, j] += ll_d[m, j]
        # greedy exclusive assignment by likelihood, inside the acceptance gate
        free_m, free_l = set(range(M)), set(range(L))
        while True:
            pairs = [
                (ll[m, j], m, j)
                for m in free_m
                for j in free_l
                if D2[m, j] <= (acc3 if dof3[m, j] else acc)
            ]
            if not pairs:
                break
            _, m, j = max(pairs)
            assoc[i, m] = j
            free_m.discard(m)
            free_l.discard(j)
        for m in free_m:
            far = all(D2[m, j] > (new3 if dof3[m, j] else new) for j in range(L))
            assoc[i, m] = da.NEW if far else da.REJECT
        # the particle's step: its landmarks gathered in row order, new rows as unseen slots
        rows = [m for m in range(M) if assoc[i, m] != da.REJECT]
        one = ParticleSet(
            ps.poses[i : i + 1],
            mu=np.array(
                [[ps.mu[i, assoc[i, m]] if assoc[i, m] >= 0 else [0.0, 0.0] for m in rows]]
            ),
            Sigma=np.array(
                [[ps.Sigma[i, assoc[i, m]] if assoc[i, m] >= 0 else np.eye(2) for m in rows]]
            ),
            seen=np.array([[assoc[i, m] >= 0 for m in rows]]),
            log_w=ps.log_w[i : i + 1],
        )
        d = StepDraws(draws.motion[i : i + 1], draws.proposal[i : i + 1])
        r = reference_step(
            one,
            model,
            sensor,
            u,
            Q,
            dt,
            np.arange(len(rows)),
            z[rows],
            R[rows],
            variant,
            d,
            motion_noise,
        )
        lw = float(r.log_w[0])
        for m in range(M):  # rows not paired: p0 for new, best candidate for rejected
            if assoc[i, m] == da.NEW and sigma_d is not None and np.isfinite(desc[m]):
                lw += -0.5 * (
                    new3 + np.log(np.linalg.det(2 * np.pi * R[m])) + np.log(2 * np.pi * sigma_d**2)
                )
            elif assoc[i, m] == da.NEW:
                lw += -0.5 * (new + np.log(np.linalg.det(2 * np.pi * R[m])))
            elif assoc[i, m] == da.REJECT:
                lw += ll[m].max()
            else:  # paired: the descriptor's likelihood (0 without one)
                lw += ll_d[m, assoc[i, m]]
        out.append((r.poses[0], dict(zip(rows, r.mu[0], strict=True)), lw))
    return assoc, out


@pytest.mark.parametrize("cue", [False, True])
@pytest.mark.parametrize("motion_noise", ["control", "pose"])
@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_ml_step_equals_reference_loop(
    variant: str, motion_noise: str, cue: bool, rng: np.random.Generator
) -> None:
    """The vectorised ML step equals the per-particle loop, without and with a descriptor
    (``cue``: each slot holds 0-4 descriptor values, one row has none, so pairs with and
    without the descriptor term, and with 2 and 3 degrees of freedom, are all exercised)."""
    N, L = 7, 6
    model, sensor = UnicycleModel(), BearingRangeSensor()
    lm_true = rng.uniform(-8, 8, (L, 2))
    poses = np.tile([0.0, 0.0, 0.3], (N, 1)) + rng.normal(0, [0.3, 0.3, 0.05], (N, 3))
    seen = rng.random((N, L)) < 0.7
    seen[0] = True
    mu = lm_true[None] + rng.normal(0, 0.3, (N, L, 2))
    A = rng.normal(0, 0.2, (N, L, 2, 2))
    Sigma = A @ np.swapaxes(A, -1, -2) + 0.05 * np.eye(2)
    ps = ParticleSet(
        poses,
        mu=mu,
        Sigma=Sigma,
        seen=seen,
        log_w=rng.normal(0, 1, N),
        counts=np.ones((N, L), np.int64),
        ids=np.arange(N * L).reshape(N, L),
    )
    u, dt = np.array([1.0, 0.1]), 0.5
    Q = np.diag([0.1**2, 0.05**2])
    x_true = model.predict(np.array([0.0, 0.0, 0.3]), u, dt)
    z = np.vstack([sensor.h(x_true, lm_true[[0, 2, 3, 5]]), [[7.0, 2.5], [0.5, -1.0]]])
    z[:4] += rng.normal(0, [0.1, 0.02], (4, 2))
    R = np.tile(np.diag([0.1**2, 0.02**2]), (len(z), 1, 1))
    draws = StepDraws.draw(rng, N, 2)
    acc, new = da.gates(2)
    d = sigma_d = None
    if cue:
        sigma_d = 0.1
        n_d, s_d, d = planted_descriptors(rng, N, L, [0, 2, 3, 5])
        ps = dataclasses.replace(ps, desc_n=n_d, desc_sum=s_d)
    res = fastslam_step_ml(
        ps,
        model,
        sensor,
        u,
        Q,
        dt,
        z,
        R,
        variant,
        draws,  # type: ignore[arg-type]
        next_id=1000,
        options=MLOptions(prune=False, descriptor_sigma=sigma_d),
        motion_noise=motion_noise,
        descriptors=d,
    )  # type: ignore[arg-type]
    assoc, ref = _ml_reference(
        ps, model, sensor, u, Q, dt, z, R, variant, draws, acc, new, motion_noise, d, sigma_d
    )
    np.testing.assert_array_equal(res.assoc, assoc)
    assert (assoc >= 0).any() and (assoc == da.NEW).any()  # the test exercises both kinds
    out = res.particles
    for i, (pose, mus, lw) in enumerate(ref):
        np.testing.assert_allclose(out.poses[i], pose, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(out.log_w[i], lw, rtol=1e-9, atol=1e-9)
        for m, mu_ref in mus.items():
            slot = int(np.nonzero(out.ids[i] == res.rows[i, m])[0][0])  # type: ignore[index]
            np.testing.assert_allclose(out.mu[i, slot], mu_ref, rtol=1e-9, atol=1e-10)
            assert out.seen[i, slot]
            if cue:
                assert d is not None
                check_descriptor_sums(ps, out, i, int(assoc[i, m]), slot, float(d[m]))


# ------------------------------------------------------------------ in the loop on sim-large


@pytest.fixture(scope="module")
def sim_large() -> Log:
    return ds.load("sim-large", seed=1)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_ekf_association_accuracy_on_sim_large(method: str, sim_large: Log) -> None:
    """Full sim-large run (2548 poses, 13718 rows, standard noise), ids hidden: ≥ 99% of the rows
    go to their true landmark (measured 99.89% NN, 99.87% JCBB on this seed; one seed, so the
    false-alarm rate is not a Monte Carlo figure — the margin is ~0.9 points)."""
    hidden = hide_associations(sim_large)
    est = run_ekf(hidden, np.random.default_rng(0), EKFConfig(association=method))  # type: ignore[arg-type]
    assert hidden.truth is not None and hidden.truth.association is not None
    s = score_association(est.params["association_ids"], hidden.truth.association)
    assert s.accuracy >= 0.99
    assert s.n_landmarks_estimated <= 75


@pytest.mark.slow
def test_fastslam2_ml_association_accuracy_on_sim_large_prefix(sim_large: Log) -> None:
    """FastSLAM 2.0, 30 particles, the first 1500 poses of sim-large (of 2548; before the tour
    returns to its start), ids hidden: ≥ 99% (measured 99.78%, 99.76%, 99.76% on rng seeds 0-2).
    Over the full run the loop closure is not made (the start's landmarks are re-created:
    98.0%), see the next test."""
    log = head(hide_associations(sim_large), 1499)
    cfg = FastSLAMConfig(particles=30, variant="2.0", association="ml")
    est = run_fastslam(log, np.random.default_rng(0), cfg)
    assert log.truth is not None and log.truth.association is not None
    s = score_association(est.params["association_ids"], log.truth.association)
    assert s.accuracy >= 0.99


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="FastSLAM 2.0 (30 particles) does not close sim-large's "
    "loop by ML association: path degeneracy leaves one ancestor path whose drift "
    "against the start's landmarks is 0.8-3.3 m, and they are re-created (97.9%)",
)
def test_fastslam2_ml_association_accuracy_on_full_sim_large(sim_large: Log) -> None:
    """The issue's requirement at its configuration (30 particles, rng seed 0): 97.89% measured,
    79 landmarks for 73; every wrong row but the rejected ones is at the loop closure (pose 2359
    on), where the start's landmarks (true ids 0-2, 70-72) are re-created in every particle.

    Cause, measured (``benchmarks/bench_association.py --fastslam-closure``,
    ``results/sim-large-fastslam-loop-closure.md``): at the first re-observation the
    best of the 30 particles has D² 72.7 to its own start landmark (new-landmark gate 23.0);
    the innovation is the range, −0.88 m against √S_rr = 0.105 m (σ_r = 0.100 m: the pose term
    G Q Gᵀ at the predicted pose, as in Montemerlo 2003, and the landmark's Σ add 0.03 m in
    quadrature), so neither that term nor the cloud's own spread (0.03 m) can change the
    decision. The particles all descend from one particle
    40 steps back (of 2359); the predicted cloud's spread is 0.03 m while its error is 3.3 m
    (EKF-NN at the same pose: error 1.13 m, σ 1.29 m — the posterior's own uncertainty, which a
    degenerate particle set cannot represent; Bailey et al. 2006). More particles or rarer
    resampling do not make the closure reliable: the loop closes on 2/3 rng seeds at 100 and 300
    particles on this data seed and on 1/3 and 0/3 on data seed 2; with N_eff < 0.2 N on 1/3 and
    0/3. So the test stays a strict xfail at the issue's configuration."""
    log = hide_associations(sim_large)
    cfg = FastSLAMConfig(particles=30, variant="2.0", association="ml")
    est = run_fastslam(log, np.random.default_rng(0), cfg)
    assert log.truth is not None and log.truth.association is not None
    assert score_association(est.params["association_ids"], log.truth.association).accuracy >= 0.99


@pytest.mark.slow
@pytest.mark.xdist_group(
    "twin-world-ekf"
)  # its runs at scale 1 are test_descriptors' without the cue
@pytest.mark.parametrize("seed", [1, 2])
def test_ekf_nn_pairs_fewer_wrong_rows_with_the_acceptance_gate_at_the_true_r(seed: int) -> None:
    """With R stated 5× too large in σ, nearest neighbour accepts the twin of a landmark
    (measured 183 and 25 wrong accepted rows of ~22 400 on seeds 1, 2); with the acceptance test
    at the true R (``assoc_accept_scale = 1/5``) and the update and new-landmark test at the
    stated one, 18 and 9. The bound, at most half the wrong rows and no more landmarks, leaves
    the measured margin of 2.7-10×. (The twin world's Log carries diameters; these runs do not
    use them.)"""
    log = twin_world(seed, 5.0, 0.05)
    assert log.truth is not None and log.truth.association is not None
    wrong, made = {}, {}
    for scale in (1.0, 0.2):
        est = twin_world_ekf(seed, accept_scale=scale)
        sc = score_association(est.params["association_ids"], log.truth.association)
        wrong[scale] = (sc.n - sc.n_rejected) - sc.n_correct
        made[scale] = sc.n_landmarks_estimated
    assert 2 * wrong[0.2] <= wrong[1.0]
    assert made[0.2] <= made[1.0]


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_fastslam_acceptance_gate_at_a_small_r_rejects_rather_than_creating(variant: str) -> None:
    """``assoc_accept_scale`` reaches FastSLAM's per-particle ML: at 0.1 of R's σ a right pairing
    passes only when its innovation is small against ``C + R/100``, so the chosen particle
    rejects more rows than at 1; the new-landmark test is still at R, so a row between the gates
    is rejected, not made a landmark (no landmark was added here, on both variants)."""
    log = hide_associations(small_world(np.random.default_rng(4), steps=80))
    got = {}
    for scale in (1.0, 0.1):
        cfg = FastSLAMConfig(
            particles=20,
            variant=variant,
            association="ml",  # type: ignore[arg-type]
            assoc_accept_scale=scale,
        )
        est = run_fastslam(log, np.random.default_rng(0), cfg)
        got[scale] = (est.params["rows_rejected"], len(est.landmarks))
    assert got[0.1][0] > got[1.0][0] + 10 and got[0.1][1] <= got[1.0][1], got


def test_ekf_accept_scale_is_checked() -> None:
    with pytest.raises(SlamkitError, match="assoc_accept_scale"):
        EKFConfig(association="nn", assoc_accept_scale=0.0)


# ------------------------------------------------------------------ pruning


def _with_spurious(log: Log, at_pose: int, point: tuple[float, float]) -> Log:
    """Hide the ids and add one detection of a point that is not there, at one pose."""
    assert log.truth is not None
    m = log.measurements
    z = BearingRangeSensor().h(log.truth.poses[at_pose], np.asarray(point))
    i = int(np.searchsorted(m.pose_index, at_pose, side="right"))
    ins = lambda a, v: np.insert(a, i, v)  # noqa: E731
    meas = Measurements(
        ins(m.pose_index, at_pose),
        ins(m.landmark_id, -1),
        ins(m.range, z[0]),
        ins(m.bearing, z[1]),
        ins(m.time, log.times[at_pose]),
    )
    t = log.truth
    assert t.association is not None
    truth = Truth(t.times, t.poses, t.landmarks, association=ins(t.association, 99))
    return log.replace(measurements=meas, truth=truth, meta={**log.meta, "max_range": 100.0})


def test_ekf_prunes_a_spurious_detection() -> None:
    base = hide_associations(small_world(np.random.default_rng(4), steps=80))
    log = _with_spurious(base, 40, (2.0, -3.0))
    on = run_ekf(log, np.random.default_rng(0), EKFConfig(association="nn"))
    off = run_ekf(log, np.random.default_rng(0), EKFConfig(association="nn", assoc_prune=False))
    assert on.params["landmarks_pruned"] == 1 and len(on.landmarks) == 5
    assert len(off.landmarks) == 6
    spur = min(np.linalg.norm(m - [2.0, -3.0]) for m in on.landmarks.values())
    assert spur > 1.0


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_fastslam_prunes_a_spurious_detection(variant: str) -> None:
    base = hide_associations(small_world(np.random.default_rng(4), steps=80))
    log = _with_spurious(base, 40, (2.0, -3.0))
    cfg = FastSLAMConfig(particles=20, variant=variant, association="ml")  # type: ignore[arg-type]
    on = run_fastslam(log, np.random.default_rng(0), cfg)
    assert len(on.landmarks) == 5
    assert min(np.linalg.norm(m - [2.0, -3.0]) for m in on.landmarks.values()) > 1.0
    assert log.truth is not None and log.truth.association is not None
    s = score_association(on.params["association_ids"], log.truth.association)
    assert s.accuracy >= 0.99
