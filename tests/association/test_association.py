"""Data association: closed cases, vectorised = reference loops, pruning, and accuracy on
sim-large measured from the true poses (isolating association from estimation error)."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.association import (
    NEW,
    REJECT,
    AssociationConfig,
    OnlineAssociator,
    associate_known_poses,
    gates,
    greedy_assign,
    hide_associations,
    jcbb,
    mahalanobis2,
    ml_per_particle,
    nearest_neighbour,
    predict,
    update_counters,
)
from slamkit.datasets import load
from slamkit.errors import EstimatorError
from slamkit.evaluation import score_association
from slamkit.models.sensors import BearingRangeSensor

SENSOR = BearingRangeSensor()
R_SMALL = np.diag([0.05**2, 0.005**2])


def _z(pose, landmarks, sensor=SENSOR):
    return sensor.h(np.asarray(pose, float), np.asarray(landmarks, float))


# --------------------------------------------------------------------------------------------
# closed cases


def test_two_separated_landmarks_new_and_reject():
    lms = np.array([[10.0, -5.0], [10.0, 5.0]])
    pose = np.zeros(3)
    z_hat, _, _, C = predict(
        SENSOR, pose, lms, np.diag([0.01, 0.01, 1e-4]), np.tile(np.eye(2) * 1e-3, (2, 1, 1))
    )
    S = C + R_SMALL
    acc, new = gates(2, 0.99, 0.9999)
    # measurement 0 of landmark 1, measurement 1 of landmark 0, one far away (new), one between
    z = np.vstack([z_hat[1], z_hat[0], [25.0, 2.5], z_hat[0] + [0.0, 0.0]])
    # the last: put it at D² between the gates from landmark 0
    sd = np.sqrt(S[0, 1, 1])
    z[3] = z_hat[0] + [0.0, np.sqrt(0.5 * (acc + new)) * sd]
    D2, logdet = mahalanobis2(z, z_hat, S)
    assert acc < D2[3, 0] < new
    a = nearest_neighbour(D2, acc, new, exclusive=False)
    assert a.tolist() == [1, 0, NEW, REJECT]
    # exclusive: landmark 0 goes to its closer measurement (row 1); row 3 falls back → REJECT
    assert nearest_neighbour(D2, acc, new).tolist() == [1, 0, NEW, REJECT]
    ml, ll = ml_per_particle(D2[None], logdet[None], acc, new)
    assert ml[0].tolist() == [1, 0, NEW, REJECT]
    assert np.isfinite(ll[0, :2]).all() and np.isnan(ll[0, 2:]).all()
    Cj = np.zeros((4, 4))
    Cj[:2, :2], Cj[2:, 2:] = C[0], C[1]
    assert jcbb(z[:3], z_hat, Cj, R_SMALL, 0.99, 0.9999).tolist() == [1, 0, NEW]


def test_ambiguous_case_nn_fails_jcbb_succeeds():
    """Two landmarks 2 m apart; the robot is 1.2 m off its estimate sideways (σ_y = 1 m), so both
    measurements are shifted by the same amount. Individually the first measurement is closer to
    the wrong landmark; jointly only the common shift is consistent (Neira & Tardós 2001 Fig. 1)."""
    lms = np.array([[10.0, 0.0], [10.0, 2.0]])
    est_pose = np.zeros(3)
    true_pose = np.array([0.0, -1.2, 0.0])
    z = _z(true_pose, lms)  # noise-free measurements of landmarks 0 and 1
    Pxx = np.diag([1e-4, 1.0, 1e-8])
    z_hat, Hx, _, C = predict(SENSOR, est_pose, lms, Pxx, np.tile(np.eye(2) * 1e-6, (2, 1, 1)))
    acc, new = gates(2, 0.999, 0.99999)
    D2, _ = mahalanobis2(z, z_hat, C + R_SMALL)
    assert D2[0, 1] < D2[0, 0]  # individually, measurement 0 looks like landmark 1
    nn = nearest_neighbour(D2, acc, new)
    assert nn.tolist() != [0, 1]
    Cj = np.einsum("jab,bc,kdc->jakd", Hx, Pxx, Hx).reshape(4, 4)
    Cj[:2, :2], Cj[2:, 2:] = C[0], C[1]
    assert jcbb(z, z_hat, Cj, R_SMALL, 0.999, 0.99999).tolist() == [0, 1]


def test_jcbb_prefers_more_pairings_then_smaller_joint_d2():
    lms = np.array([[8.0, -3.0], [8.0, 3.0], [15.0, 0.0]])
    z_hat, Hx, _, _ = predict(SENSOR, np.zeros(3), lms, np.diag([0.01, 0.01, 1e-4]))
    Cj = np.einsum("jab,bc,kdc->jakd", Hx, np.diag([0.01, 0.01, 1e-4]), Hx).reshape(6, 6)
    z = z_hat[[2, 0, 1]] + 0.01
    assert jcbb(z, z_hat, Cj, R_SMALL).tolist() == [2, 0, 1]
    with pytest.raises(EstimatorError, match="C_joint has shape"):
        jcbb(z, z_hat, np.eye(4), R_SMALL)


# --------------------------------------------------------------------------------------------
# equivalences


def _greedy_reference(score, allowed):
    score = np.where(allowed, score, np.inf)
    M, L = score.shape
    out = [-1] * M
    pairs = sorted(
        (score[i, j], i, j) for i in range(M) for j in range(L) if np.isfinite(score[i, j])
    )
    used_i, used_j = set(), set()
    for _, i, j in pairs:
        if i not in used_i and j not in used_j:
            out[i] = j
            used_i.add(i)
            used_j.add(j)
    return out


def test_greedy_assign_batched_equals_reference(rng):
    score = rng.random((30, 6, 5))
    allowed = rng.random((30, 6, 5)) < 0.6
    got = greedy_assign(score, allowed)
    for n in range(30):
        assert got[n].tolist() == _greedy_reference(score[n], allowed[n])


def test_mahalanobis_equals_solve_loop(rng):
    z = np.column_stack([rng.uniform(1, 20, 4), rng.uniform(-3, 3, 4)])
    z_hat = np.column_stack([rng.uniform(1, 20, (3, 5)), rng.uniform(-3, 3, (3, 5))]).reshape(
        3, 5, 2
    )
    z_hat = np.stack([rng.uniform(1, 20, (3, 5)), rng.uniform(-3, 3, (3, 5))], -1)
    A = rng.normal(size=(3, 5, 2, 2))
    S = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(2)
    D2, logdet = mahalanobis2(z, z_hat, S)
    for n in range(3):
        for i in range(4):
            for j in range(5):
                nu = z[i] - z_hat[n, j]
                nu[1] = (nu[1] + np.pi) % (2 * np.pi) - np.pi
                assert D2[n, i, j] == pytest.approx(nu @ np.linalg.solve(S[n, j], nu), rel=1e-10)
                assert logdet[n, i, j] == pytest.approx(np.log(np.linalg.det(2 * np.pi * S[n, j])))


def test_mahalanobis_per_row_covariances_equal_numpy_cholesky(rng):
    """The written-out 2×2 factor equals ``np.linalg.cholesky``'s on per-row covariances
    (N, M, L, 2, 2); a covariance that is not positive definite names its landmark."""
    N, M, L = 4, 3, 6
    z = np.column_stack([rng.uniform(1, 20, M), rng.uniform(-3, 3, M)])
    z_hat = np.stack([rng.uniform(1, 20, (N, L)), rng.uniform(-3, 3, (N, L))], -1)
    A = rng.normal(size=(N, M, L, 2, 2))
    S = A @ np.swapaxes(A, -1, -2) + 1e-3 * np.eye(2)
    D2, logdet = mahalanobis2(z, z_hat, S)
    Lc = np.linalg.cholesky(S)
    nu = z[:, None, :] - z_hat[:, None]
    nu[..., 1] = (nu[..., 1] + np.pi) % (2 * np.pi) - np.pi
    y = np.linalg.solve(Lc, nu[..., None])[..., 0]
    np.testing.assert_allclose(D2, (y**2).sum(-1), rtol=1e-12)
    np.testing.assert_allclose(logdet, np.linalg.slogdet(2 * np.pi * S)[1], rtol=1e-12)
    S[1, 2, 4] = [[1.0, 2.0], [2.0, 1.0]]  # indefinite
    with pytest.raises(EstimatorError, match="landmark 4 is not positive definite"):
        mahalanobis2(z, z_hat, S)


def test_ml_vectorised_equals_per_particle_loop(rng):
    N, M, L = 25, 5, 7
    lms = rng.uniform(-20, 20, (N, L, 2))
    poses = np.column_stack([rng.normal(0, 0.3, (N, 2)), rng.normal(0, 0.05, N)])
    Pl = np.tile(np.eye(2) * 0.05, (N, L, 1, 1))
    z_hat, _, _, C = predict(SENSOR, poses, lms, None, Pl)
    z = z_hat[0, rng.choice(L, M, replace=False)] + rng.normal(0, 0.05, (M, 2))
    valid = rng.random((N, L)) < 0.8
    D2, logdet = mahalanobis2(z, z_hat, C + R_SMALL)
    acc, new = gates(2)
    a, ll = ml_per_particle(D2, logdet, acc, new, valid=valid)
    for n in range(N):  # the reference: one particle at a time
        a1, ll1 = ml_per_particle(
            D2[n : n + 1], logdet[n : n + 1], acc, new, valid=valid[n : n + 1]
        )
        np.testing.assert_array_equal(a[n], a1[0])
        np.testing.assert_array_equal(ll[n], ll1[0])
        assert not np.isin(a[n][a[n] >= 0], np.flatnonzero(~valid[n])).any()


# --------------------------------------------------------------------------------------------
# pruning and the online front end


def test_update_counters_sequence():
    c = np.array([1, 1, 1])
    seen = [np.array([1, 0, 0]), np.array([1, 0, 0]), np.array([0, 0, 0])]
    visible = [np.array([1, 1, 0]), np.array([1, 1, 0]), np.array([1, 1, 0])]
    removed = []
    for s, v in zip(seen, visible, strict=True):
        c, rm = update_counters(c, s.astype(bool), v.astype(bool))
        removed.append(rm.tolist())
    assert c.tolist() == [2, -2, 1]
    assert removed == [[False, False, False], [False, True, False], [False, True, False]]


def test_online_associator_prunes_a_spurious_detection():
    lms = np.array([[10.0, -3.0], [10.0, 3.0]])
    pose, Pxx = np.zeros(3), np.diag([1e-4, 1e-4, 1e-6])
    Pl = np.tile(np.eye(2) * 1e-3, (2, 1, 1))
    front = OnlineAssociator(SENSOR, R_SMALL, AssociationConfig("nn"), max_range=30.0)
    ids, rm = front.associate(_z(pose, lms), pose, Pxx, [], np.zeros((0, 2)), np.zeros((0, 2, 2)))
    assert ids.tolist() == [0, 1] and rm == []
    ghost = np.array([[6.0, 0.5]])  # seen once, then never again although in view
    z = np.vstack([_z(pose, lms), _z(pose, ghost)])
    known = [0, 1]
    ids, rm = front.associate(z, pose, Pxx, known, lms, Pl)
    assert ids.tolist() == [0, 1, 2]
    all_lm, all_P = np.vstack([lms, ghost]), np.tile(np.eye(2) * 1e-3, (3, 1, 1))
    history = []
    for _ in range(3):
        ids, rm = front.associate(_z(pose, lms), pose, Pxx, [0, 1, 2], all_lm, all_P)
        assert ids.tolist() == [0, 1]
        history.append(rm)
    # counter of the ghost: 1 on creation, 0 after the first miss, −1 after the second → removed
    assert history == [[], [2], []]
    assert 2 not in front.counters and front.counters[0] > 0


def test_jcbb_front_end_matches_nn_when_unambiguous():
    lms = np.array([[10.0, -3.0], [10.0, 3.0], [20.0, 0.0]])
    pose, Pxx = np.zeros(3), np.diag([0.01, 0.01, 1e-4])
    Pl = np.tile(np.eye(2) * 1e-3, (3, 1, 1))
    z = _z(pose, lms[[2, 0]])
    out = {}
    for m in ("nn", "jcbb"):
        f = OnlineAssociator(SENSOR, R_SMALL, AssociationConfig(m, prune=False), next_id=3)
        out[m] = f.associate(z, pose, Pxx, [7, 8, 9], lms, Pl)[0].tolist()
    assert out["nn"] == out["jcbb"] == [9, 7]


@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_accept_scale_rejects_a_near_miss_instead_of_pairing_or_creating(method):
    """Closed case. One landmark, pose and map (almost) exact, so ``S ≈ R``: a measurement 3 σ_r
    off in range has D² ≈ 9 at R, inside the accept gate (13.8). With the acceptance test at
    half the σ (``accept_scale = 0.5``) its D² is ≈ 36: not paired; at R it is inside the
    new-landmark gate (23.0), so it is rejected, not made a landmark. One 6 σ_r off (D² ≈ 36 at
    R) is new either way."""
    lm = np.array([[10.0, 0.0]])
    pose, Pxx, Pl = np.zeros(3), np.diag([1e-8, 1e-8, 1e-10]), np.eye(2)[None] * 1e-8
    sr = np.sqrt(R_SMALL[0, 0])
    z_hat = _z(pose, lm)
    near, far = z_hat + np.array([3 * sr, 0.0]), z_hat + np.array([6 * sr, 0.0])
    got = {}
    for scale in (1.0, 0.5):
        front = OnlineAssociator(
            SENSOR, R_SMALL, AssociationConfig(method, accept_scale=scale), next_id=1
        )
        got[scale] = [front.associate(z, pose, Pxx, [0], lm, Pl)[0].tolist() for z in (near, far)]
    assert got[1.0] == [[0], [1]]
    assert got[0.5] == [[REJECT], [1]]
    # the same decision from nearest_neighbour's two D² directly
    D2, _ = mahalanobis2(near, z_hat, R_SMALL[None])
    D2t, _ = mahalanobis2(near, z_hat, 0.25 * R_SMALL[None])
    acc, new = gates(2)
    assert 8.9 < D2[0, 0] < 9.1 and nearest_neighbour(D2, acc, new).tolist() == [0]
    assert nearest_neighbour(D2t, acc, new, D2_new=D2).tolist() == [REJECT]
    assert nearest_neighbour(D2t, acc, new).tolist() == [NEW]  # one R for both: a duplicate
    # per particle (ML): the gate at the tight R, the likelihood of a pairing at R
    D2f, logdet = mahalanobis2(np.vstack([near, z_hat]), z_hat, R_SMALL[None])
    D2ft, _ = mahalanobis2(np.vstack([near, z_hat]), z_hat, 0.25 * R_SMALL[None])
    ml, ll = ml_per_particle(D2f[None], logdet[None], acc, new, D2_accept=D2ft[None])
    assert ml[0].tolist() == [REJECT, 0]
    assert ll[0, 1] == pytest.approx(-0.5 * (D2f[1, 0] + logdet[1, 0]))


def test_accept_scale_is_checked():
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(EstimatorError, match="accept_scale"):
            AssociationConfig("nn", accept_scale=bad)
    with pytest.raises(EstimatorError, match="known ids"):
        AssociationConfig("known", accept_scale=0.5)
    with pytest.raises(EstimatorError, match="D2_new has shape"):
        nearest_neighbour(np.zeros((2, 3)), 1.0, 2.0, D2_new=np.zeros((2, 2)))


# --------------------------------------------------------------------------------------------
# scoring


def test_score_association_closed():
    true = np.array([5, 5, 7, 7, 7, 9])
    assert score_association(np.array([0, 0, 1, 1, 1, 2]), true).accuracy == 1.0
    s = score_association(np.array([0, 0, 1, 1, 0, REJECT]), true)
    assert s.n_correct == 4 and s.n_rejected == 1 and s.accuracy == pytest.approx(4 / 6)
    split = score_association(np.array([0, 0, 1, 3, 3, 2]), true)  # landmark 7 split in two
    assert split.n_correct == 5


def test_hide_associations_keeps_true_ids():
    log = load("sim-floor", seed=3)
    hidden = hide_associations(log)
    assert (hidden.measurements.landmark_id == -1).all()
    np.testing.assert_array_equal(hidden.truth.association, log.measurements.landmark_id)
    assert score_association(log.measurements.landmark_id, hidden.truth.association).accuracy == 1


# --------------------------------------------------------------------------------------------
# accuracy on sim-large from the true poses


@pytest.fixture(scope="module")
def sim_large():
    return hide_associations(load("sim-large", seed=11))


@pytest.mark.parametrize("method", ["nn", "jcbb", "ml"])
def test_sim_large_accuracy_from_true_poses(sim_large, method):
    """≥ 99 % of all rows (rejections count as errors) with the Hf SLAM paper's standard noise. With
    the default gates a correct pairing is rejected with probability 1e-3 and a spurious landmark is
    started with probability 1e-5 per row: the expected accuracy is ≈ 99.9 %, so a 99 % bound is
    missed by chance with probability far below 1e-6 (binomial tail over 13 718 rows)."""
    log = sim_large
    kw = {}
    if method == "ml":
        kw = dict(
            n_particles=10, pose_cov=np.diag([0.05, 0.05, 0.005]) ** 2, rng=np.random.default_rng(5)
        )
    a = associate_known_poses(log, log.truth.poses, AssociationConfig(method), **kw)
    s = score_association(a, log.truth.association)
    assert s.accuracy >= 0.99, s
    assert s.n_landmarks_estimated <= s.n_landmarks_true + 2
