"""UFastSLAM / Hf SLAM with unknown data association (association='ml'): the vectorised ML step
= a per-particle reference loop on the same random numbers; the known-id path = the pure core run
by hand (regression guard); pruning of a spurious detection; association accuracy on a sim-large
prefix with the ids hidden; clear refusals."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import slamkit.datasets as ds
from slamkit import association as da
from slamkit.association import hide_associations
from slamkit.errors import EstimatorError, SlamkitError
from slamkit.evaluation import score_association
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head
from slamkit.filtering.hfslam import HfSLAMConfig
from slamkit.filtering.particle_core import MLOptions
from slamkit.filtering.resampling import effective_sample_size, normalize_log_weights, resample
from slamkit.filtering.ufastslam import (
    UFastSLAMConfig,
    UnscentedSet,
    UParticles,
    init_landmarks,
    matrix_sqrt,
    ml_step,
    pose_mean_cov,
    predict,
    run_ufastslam,
    ufastslam_correct,
    ufastslam_step,
)
from slamkit.geometry import wrap
from slamkit.models import BearingRangeSensor, UnicycleModel
from slamkit.types import Log, Measurements, Truth
from tests.helpers.descriptors import check_descriptor_sums, planted_descriptors
from tests.helpers.worlds import small_world

# ------------------------------------------------------------------ the ML step, one particle at a time


def _reference_ml(st, z, R, sensor, us, normal, acc, new, desc=None, sigma_d=None):
    """Per particle: linearised gate, greedy exclusive ML by explicit loops, then the unscented
    correction on that particle's own map with its mapped rows only, eq. 36 for the new rows.
    With descriptors ``desc`` of σ ``sigma_d`` (``st.desc_sum``/``desc_n``): each pair's test
    and likelihood gain the descriptor's scalar Gaussian, its gates a degree of freedom, a new
    row's p0 is at the 3-dof gate with σ_d² in the volume, a paired row's weight gains the
    descriptor's likelihood; a row with one against a slot without one gains p0's descriptor
    share instead (2 degrees of freedom)."""
    acc3, new3 = da.gates(3)
    N, L = st.seen.shape
    M = len(z)
    assoc = np.full((N, M), da.REJECT, np.int64)
    out = []
    for i in range(N):
        D2 = np.full((M, L), np.inf)
        ll = np.full((M, L), -np.inf)
        ll_d = np.zeros((M, L))
        dof3 = np.zeros((M, L), bool)
        for j in range(M):
            for c in range(L):
                if not st.seen[i, c]:
                    continue
                zh = sensor.h(st.x[i], st.mu[i, c])
                Hx, Hm = sensor.jacobians(st.x[i], st.mu[i, c])
                S = Hx @ st.P[i] @ Hx.T + Hm @ st.Sigma[i, c] @ Hm.T + R[j]
                nu = z[j] - zh
                nu[1] = wrap(nu[1])
                D2[j, c] = nu @ np.linalg.solve(S, nu)
                ll[j, c] = -0.5 * (D2[j, c] + np.log(np.linalg.det(2 * np.pi * S)))
                if sigma_d is not None and st.desc_n[i, c] > 0 and np.isfinite(desc[j]):
                    s2 = sigma_d**2 * (1 + 1 / st.desc_n[i, c])
                    q = (desc[j] - st.desc_sum[i, c] / st.desc_n[i, c]) ** 2 / s2
                    D2[j, c] += q
                    ll_d[j, c] = -0.5 * (q + np.log(2 * np.pi * s2))
                    ll[j, c] += ll_d[j, c]
                    dof3[j, c] = True
                elif sigma_d is not None and np.isfinite(desc[j]):  # a slot without one
                    ll_d[j, c] = -0.5 * (new3 - new + np.log(2 * np.pi * sigma_d**2))
                    ll[j, c] += ll_d[j, c]
        free_r, free_l = set(range(M)), set(range(L))
        while True:  # greedy by likelihood inside the acceptance gate
            cand = [
                (ll[j, c], j, c)
                for j in free_r
                for c in free_l
                if D2[j, c] <= (acc3 if dof3[j, c] else acc)
            ]
            if not cand:
                break
            _, j, c = max(cand)
            assoc[i, j] = c
            free_r.discard(j)
            free_l.discard(c)
        for j in free_r:
            far = all(D2[j, c] > (new3 if dof3[j, c] else new) for c in range(L))
            assoc[i, j] = da.NEW if far else da.REJECT
        one = UParticles(
            st.x[i : i + 1],
            st.P[i : i + 1],
            mu=st.mu[i : i + 1],
            Sigma=st.Sigma[i : i + 1],
            seen=st.seen[i : i + 1],
            log_w=st.log_w[i : i + 1],
        )
        rows = [j for j in range(M) if assoc[i, j] >= 0]
        cols = np.array([assoc[i, j] for j in rows], np.int64)
        r, _ = ufastslam_correct(one, cols, z[rows], R[rows], sensor, us, normal[i : i + 1])
        lw = float(r.log_w[0])
        lms = {j: r.mu[0, assoc[i, j]] for j in rows}
        for j in range(M):
            if assoc[i, j] == da.NEW:
                m0, _ = init_landmarks(r.x, z[j : j + 1], R[j : j + 1], sensor, us)
                lms[j] = m0[0, 0]
                if sigma_d is not None and np.isfinite(desc[j]):
                    lw += -0.5 * (
                        new3
                        + np.log(np.linalg.det(2 * np.pi * R[j]))
                        + np.log(2 * np.pi * sigma_d**2)
                    )
                else:
                    lw += -0.5 * (new + np.log(np.linalg.det(2 * np.pi * R[j])))
            elif assoc[i, j] == da.REJECT:
                lw += ll[j].max()
            else:
                lw += ll_d[j, assoc[i, j]]
        out.append((r.x[0], lms, lw))
    return assoc, out


@pytest.mark.parametrize("cue", [False, True])
def test_ml_step_equals_reference_loop(cue: bool, rng: np.random.Generator) -> None:
    """The vectorised ML step equals the per-particle loop, without and with a descriptor
    (``cue``: 0-4 values per slot and one row without one)."""
    N, L = 6, 6
    model, sensor = UnicycleModel(), BearingRangeSensor()
    us = UnscentedSet.create(2, 1.0, 2.0, 0.0, "clip")
    lm_true = rng.uniform(-8, 8, (L, 2))
    x = np.tile([0.0, 0.0, 0.3], (N, 1)) + rng.normal(0, [0.3, 0.3, 0.05], (N, 3))
    seen = rng.random((N, L)) < 0.7
    seen[0] = True
    mu = lm_true[None] + rng.normal(0, 0.3, (N, L, 2))
    A = rng.normal(0, 0.2, (N, L, 2, 2))
    Sigma = A @ np.swapaxes(A, -1, -2) + 0.05 * np.eye(2)
    st0 = UParticles(
        x,
        np.zeros((N, 3, 3)),
        mu=mu,
        Sigma=Sigma,
        seen=seen,
        log_w=rng.normal(0, 1, N),
        counts=np.ones((N, L), np.int64),
        ids=np.arange(N * L).reshape(N, L),
    )
    u, dt = np.array([1.0, 0.1]), 0.5
    Qr = matrix_sqrt(np.diag([0.1**2, 0.05**2]), "clip")
    st = predict(st0, model, u, Qr, dt, us)  # a non-zero UKF pose covariance for the gate
    x_true = model.predict(np.array([0.0, 0.0, 0.3]), u, dt)
    z = np.vstack([sensor.h(x_true, lm_true[[0, 2, 3, 5]]), [[7.0, 2.5], [0.5, -1.0]]])
    z[:4] += rng.normal(0, [0.1, 0.02], (4, 2))
    R = np.tile(np.diag([0.1**2, 0.02**2]), (len(z), 1, 1))
    normal = rng.standard_normal((N, 3))
    acc, new = da.gates(2)
    d = sigma_d = None
    if cue:
        sigma_d = 0.1
        n_d, s_d, d = planted_descriptors(rng, N, L, [0, 2, 3, 5])
        st = replace(st, desc_n=n_d, desc_sum=s_d)
    res = ml_step(
        st,
        z,
        R,
        sensor,
        lambda g, c, zz, RR: ufastslam_correct(g, c, zz, RR, sensor, us, normal),
        next_id=1000,
        options=MLOptions(prune=False, descriptor_sigma=sigma_d),
        descriptors=d,
    )
    assoc, ref = _reference_ml(st, z, R, sensor, us, normal, acc, new, d, sigma_d)
    np.testing.assert_array_equal(res.assoc, assoc)
    assert (assoc >= 0).any() and (assoc == da.NEW).any()  # both kinds exercised
    out = res.particles
    assert out.ids is not None
    for i, (pose, lms, lw) in enumerate(ref):
        np.testing.assert_allclose(out.x[i], pose, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(out.log_w[i], lw, rtol=1e-9, atol=1e-9)
        for j, mu_ref in lms.items():
            slot = int(np.nonzero(out.ids[i] == res.rows[i, j])[0][0])
            np.testing.assert_allclose(out.mu[i, slot], mu_ref, rtol=1e-9, atol=1e-10)
            assert out.seen[i, slot]
            if cue:
                assert d is not None
                check_descriptor_sums(st, out, i, int(assoc[i, j]), slot, float(d[j]))
        # landmarks not paired keep their prior
        untouched = [c for c in range(L) if seen[i, c] and c not in assoc[i]]
        np.testing.assert_array_equal(out.mu[i, untouched], mu[i, untouched])


# ------------------------------------------------------------------ known ids: the pure core


def test_known_association_equals_the_pure_core_run_by_hand() -> None:
    log = small_world(np.random.default_rng(2), steps=40)
    cfg = UFastSLAMConfig(particles=8)
    est = run_ufastslam(log, np.random.default_rng(7), cfg)
    rng = np.random.default_rng(7)
    model, sensor = UnicycleModel(), BearingRangeSensor()
    us = UnscentedSet.create(2, 1.0, 2.0, 0.0, cfg.sqrt_method)
    Qr = matrix_sqrt(log.control_cov, cfg.sqrt_method)
    R = np.tile(log.meas_cov, (5, 1, 1))
    st = UParticles.initial(log.initial_pose, 8, 5, log.initial_cov)
    m = log.measurements
    for k in range(log.num_poses - 1):
        sl = m.at_pose(k + 1)
        z = np.column_stack([m.range[sl], m.bearing[sl]])
        normal = rng.standard_normal((8, 3))
        st = ufastslam_step(
            st,
            model,
            sensor,
            log.controls[k],
            Qr,
            log.dt[k],
            m.landmark_id[sl],
            z,
            R[: len(z)],
            us,
            normal,
        )
        st = replace(st, log_w=normalize_log_weights(st.log_w))
        mean, _ = pose_mean_cov(st)
        assert np.array_equal(est.poses[k + 1], mean)
        if len(z) and effective_sample_size(st.log_w) < 0.5 * 8:
            st = st.take(resample("systematic", np.exp(st.log_w), rng))


# ------------------------------------------------------------------ refusals and the registry


def test_configs_refuse_associations_they_do_not_have() -> None:
    with pytest.raises(SlamkitError, match="association"):
        UFastSLAMConfig(association="nn")  # type: ignore[arg-type]
    with pytest.raises(SlamkitError, match="association"):
        HfSLAMConfig(association="jcbb")  # type: ignore[arg-type]
    with pytest.raises(SlamkitError, match="assoc_accept_prob"):
        UFastSLAMConfig(assoc_accept_prob=0.999999, assoc_new_prob=0.99)


def test_unknown_ids_with_known_association_say_what_to_do() -> None:
    log = hide_associations(small_world(np.random.default_rng(1), steps=5))
    with pytest.raises(EstimatorError, match="association='ml'"):
        run_ufastslam(log, np.random.default_rng(0), UFastSLAMConfig(particles=3))


def test_run_method_accepts_association_ml() -> None:
    log = hide_associations(small_world(np.random.default_rng(1), steps=30))
    for name in ("ufastslam", "iufastslam", "hfslam"):
        est = run_method(name, log, 0, {"association": "ml", "particles": 10})
        assert log.truth is not None and log.truth.association is not None
        s = score_association(est.params["association_ids"], log.truth.association)
        assert len(est.params["association_ids"]) == len(log.measurements)
        # every accepted row right, at most 2% rejected (Hf SLAM's adapted R rejects a few
        # early rows here)
        assert s.accuracy_accepted == 1.0 and s.n_rejected <= 3, (name, s)
        assert len(est.landmarks) == 5, name


# ------------------------------------------------------------------ pruning


def _with_spurious(log: Log, at_pose: int, point: tuple[float, float]) -> Log:
    """Hide the ids and add one detection, at one pose, of a point that is not there."""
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


@pytest.mark.parametrize("method", ["ufastslam", "hfslam"])
def test_a_spurious_detection_is_pruned(method: str) -> None:
    base = hide_associations(small_world(np.random.default_rng(4), steps=80))
    log = _with_spurious(base, 40, (2.0, -3.0))
    on = run_method(method, log, 0, {"association": "ml", "particles": 20})
    off = run_method(method, log, 0, {"association": "ml", "particles": 20, "assoc_prune": False})
    assert len(on.landmarks) == 5
    assert min(np.linalg.norm(m - [2.0, -3.0]) for m in on.landmarks.values()) > 1.0
    assert len(off.landmarks) == 6  # without the counter the spurious landmark stays
    assert log.truth is not None and log.truth.association is not None
    assert score_association(on.params["association_ids"], log.truth.association).accuracy >= 0.99


# ------------------------------------------------------------------ accuracy on sim-large


@pytest.mark.parametrize("method", ["ufastslam", "hfslam"])
def test_acceptance_gate_at_a_small_r_rejects_rather_than_creating(method: str) -> None:
    """``assoc_accept_scale`` reaches the unscented filters' ML gate (as FastSLAM's test): far
    more rows rejected (measured 0 → 242 / 236 of 400). A row between the gates is rejected, not
    made a landmark, but with fewer updates the maps differ, so a later row can still start a
    duplicate (measured 5 → 5 landmarks); the bound is one. Hf SLAM runs with R held
    (``ifls=False``): its adaptation sees only the rows the gate accepted, whose spread a gate at
    0.1 σ truncates, so R shrinks (measured to 0.28 / 0.19 × R), more rows fail the gate and
    start landmarks (5 → 13); :func:`test_hfslam_adaptation_follows_a_strict_acceptance_gate`."""
    log = hide_associations(small_world(np.random.default_rng(4), steps=80))
    got = {}
    for scale in (1.0, 0.1):
        cfg = {"particles": 20, "association": "ml", "assoc_accept_scale": scale}
        if method == "hfslam":
            cfg["ifls"] = False
        est = run_method(method, log, 0, cfg)
        got[scale] = (est.params["rows_rejected"], len(est.landmarks))
    assert got[0.1][0] > got[1.0][0] + 100 and got[0.1][1] <= got[1.0][1] + 1, got


def test_hfslam_adaptation_follows_a_strict_acceptance_gate() -> None:
    """The interaction the test above avoids, pinned: with the acceptance gate at 0.1 σ Hf SLAM's
    adapted R ends below half the Log's (measured 0.28 / 0.19), with the default gate within
    [0.5, 2] (measured 0.97 / 0.82)."""
    log = hide_associations(small_world(np.random.default_rng(4), steps=80))
    got = {}
    for scale in (1.0, 0.1):
        cfg = {"particles": 20, "association": "ml", "assoc_accept_scale": scale}
        m = run_method("hfslam", log, 0, cfg).params["metrics"]
        got[scale] = np.array([m["r_scale_final_range"], m["r_scale_final_bearing"]])
    assert ((got[1.0] > 0.5) & (got[1.0] < 2.0)).all() and (got[0.1] < 0.5).all(), got


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ufastslam", "hfslam"])
def test_ml_association_accuracy_on_sim_large_prefix(method: str) -> None:
    """30 particles, the first 1500 poses of sim-large (seed 1, standard noise; 8163 rows, before
    the tour returns to its start), ids hidden: ≥ 99% of the rows go to their true landmark
    (measured 99.79% UFastSLAM, 99.55% Hf SLAM on this seed; one seed, so no Monte Carlo
    false-alarm rate — the margin is 0.5-0.8 points)."""
    log = head(hide_associations(ds.load("sim-large", seed=1)), 1499)
    cfg = {"particles": 30, "association": "ml"}
    est = run_method(method, log, 0, cfg)
    assert log.truth is not None and log.truth.association is not None
    s = score_association(est.params["association_ids"], log.truth.association)
    assert s.accuracy >= 0.99
    assert s.n_landmarks_estimated <= s.n_landmarks_true + 2
