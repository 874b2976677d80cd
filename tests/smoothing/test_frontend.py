"""Unknown data association in the smoothers (slamkit.smoothing.frontend): closed cases,
equivalence with known ids, seeded accuracy on sim-large with stated false-alarm rates."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from slamkit.association import hide_associations
from slamkit.datasets import load
from slamkit.errors import EstimatorError
from slamkit.evaluation import score_association
from slamkit.experiments.runner import head
from slamkit.geometry import compose, wrap
from slamkit.models import BearingRangeSensor, motion_model
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
from slamkit.smoothing.frontend import associations
from slamkit.smoothing.isam2 import propagate_pose_covariance
from slamkit.smoothing.options import SmootherAssociation
from slamkit.smoothing.smoothers import worse_than_front_end
from slamkit.types import Estimate, Log, Measurements, MotionSpec, Truth

LANDMARKS = np.array([[-6.0, -6.0], [26.0, -5.0], [25.0, 23.0], [-5.0, 24.0], [10.0, 9.0]])


def square_run(rng: np.random.Generator, steps: int = 200, clutter: int = 0) -> Log:
    """Odometry around a rounded square, bearing-range to every landmark within 25 m each second
    step; ``clutter`` extra detections at random places (each seen once, id 99+)."""
    model = motion_model(MotionSpec("odometry"))
    side = steps // 4
    turn = np.zeros(steps)
    for c in range(4):
        turn[c * side + side - 6 : c * side + side] = (np.pi / 2) / 6
    u_true = np.column_stack([np.full(steps, 0.4), np.zeros(steps), turn])
    truth = model.integrate(np.zeros(3), u_true, np.ones(steps))
    sig = np.array([0.02, 0.005, 0.004])
    u = u_true + sig * rng.standard_normal((steps, 3))
    sensor = BearingRangeSensor()
    rows: list[tuple[Any, ...]] = []
    clutter_at = set(rng.choice(np.arange(2, steps, 2), size=clutter, replace=False).tolist())
    for k in range(0, steps + 1, 2):
        for lid, m in enumerate(LANDMARKS):
            z = sensor.h(truth[k], m)
            if z[0] <= 25.0:
                rows.append(
                    (
                        k,
                        lid,
                        z[0] + 0.1 * rng.standard_normal(),
                        wrap(z[1] + 0.01 * rng.standard_normal()),
                    )
                )
        if k in clutter_at:
            rows.append((k, 99 + k, rng.uniform(2, 20), rng.uniform(-np.pi, np.pi)))
    a = np.array(rows)
    meas = Measurements(
        a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2], a[:, 3], a[:, 0].astype(float)
    )
    return Log(
        name="square",
        times=np.arange(steps + 1, dtype=float),
        controls=u,
        motion=MotionSpec("odometry"),
        control_cov=np.diag(sig**2),
        measurements=meas,
        meas_cov=np.diag([0.1**2, 0.01**2]),
        initial_pose=np.zeros(3),
        initial_cov=np.diag([1e-6, 1e-6, 1e-8]),
        truth=Truth(
            np.arange(steps + 1, dtype=float), truth, {i: m for i, m in enumerate(LANDMARKS)}
        ),
    )


def _true_ids(log: Log) -> np.ndarray:
    assert log.truth is not None and log.truth.association is not None
    return log.truth.association


def test_ml_and_unknown_values_are_rejected_for_smoothers() -> None:
    with pytest.raises(EstimatorError, match="per-particle"):
        Isam2Config(association="ml")
    with pytest.raises(EstimatorError, match="'known', 'nn' or 'jcbb'"):
        SamConfig(association="mhn")  # type: ignore[arg-type]


def test_range_only_rows_refused_with_unknown_association(rng: np.random.Generator) -> None:
    log = square_run(rng)
    m = log.measurements
    ro = Measurements(m.pose_index, m.landmark_id, m.range, np.full(len(m), np.nan), m.time)
    with pytest.raises(EstimatorError, match="range-only"):
        isam2(log.replace(measurements=ro), Isam2Config(association="nn"))


def test_pose_covariance_propagation_matches_monte_carlo(rng: np.random.Generator) -> None:
    """Closed form against 20 000 samples of (pose ⊕ Δ ⊕ e); tolerance ≈ 6 standard errors."""
    pose, delta = np.array([1.0, 2.0, 0.7]), np.array([1.5, 0.3, 0.4])
    P = np.diag([0.04, 0.02, 0.01])
    cov = np.diag([0.01, 0.005, 0.002])
    n = 20_000
    x = pose + rng.multivariate_normal(np.zeros(3), P, n)
    e = rng.multivariate_normal(np.zeros(3), cov, n)
    y = compose(compose(x, np.broadcast_to(delta, (n, 3))), e)
    d = y - compose(pose, delta)
    d[:, 2] = wrap(d[:, 2])
    want = propagate_pose_covariance(P, pose, delta, cov)
    sd = np.sqrt(np.outer(np.diag(want), np.diag(want)) * 2 / n)
    assert np.all(np.abs(np.cov(d.T) - want) < 6 * sd + 2e-4)


@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_perfect_association_gives_the_known_id_solution(
    rng: np.random.Generator, method: SmootherAssociation
) -> None:
    """Equivalence: with every row associated correctly the graph equals the known-id graph up to
    the landmark labels, so the iSAM2 estimates agree."""
    log = square_run(rng)
    hidden = hide_associations(log)
    est = isam2(hidden, Isam2Config(association=method, covariances="none"))
    score = score_association(associations(est), _true_ids(hidden))
    assert score.accuracy == 1.0 and score.n_landmarks_estimated == len(LANDMARKS)
    ref = isam2(log, Isam2Config(covariances="none", online_covariances=True))
    assert np.abs(est.poses - ref.poses).max() < 1e-6
    got = sorted(map(tuple, np.round(list(est.landmarks.values()), 5)))
    want = sorted(map(tuple, np.round(list(ref.landmarks.values()), 5)))
    np.testing.assert_allclose(got, want, atol=1e-4)
    # the front end records the pose covariance it gates with: the known-id run's online one, to
    # first order in how far the two runs' linearisation points part online: the landmarks'
    # keys differ, so do the Bayes trees, and iSAM2's partial back-substitution (it stops where a
    # change is under the wildfire threshold, 1e-3) leaves each run's deltas, and the variables
    # relinearised every 10 updates past the 0.1 threshold, up to ~1e-3 apart
    assert est.online_pose_covariances is not None and ref.online_pose_covariances is not None
    scale = np.abs(ref.online_pose_covariances).max(axis=(1, 2), keepdims=True)
    diff = np.abs(est.online_pose_covariances - ref.online_pose_covariances)
    assert (diff / scale).max() < 1e-3


def test_spurious_detections_are_pruned(rng: np.random.Generator) -> None:
    """Clutter seen once starts a tentative landmark; predicted visible and not seen again, its
    counter drops below zero and its factor is removed (Montemerlo 2003 §4.3.4)."""
    log = square_run(rng, clutter=8)
    hidden = hide_associations(log)
    est = isam2(hidden, Isam2Config(association="nn", covariances="none"))
    ids = associations(est)
    true = _true_ids(hidden)
    real = true < 99
    assert (ids[~real] == -2).all()  # every clutter row ends rejected (its landmark pruned)
    # a real row is lost only to the χ²(0.999) gate (p = 0.001 each; > 6 of ~300: tail < 1e-6)
    score = score_association(ids[real], true[real])
    assert score.accuracy_accepted == 1.0 and score.n_rejected <= 6
    assert est.params["landmarks_pruned"] >= 8 and len(est.landmarks) == len(LANDMARKS)


def test_sam_with_unknown_association_uses_the_front_end_ids(rng: np.random.Generator) -> None:
    log = square_run(rng)
    hidden = hide_associations(log)
    s = sam(hidden, SamConfig(association="nn", covariances="none"))
    ref = sam(log, SamConfig(covariances="none"))
    assert s.params["association_source"].startswith("iSAM2")
    assert np.abs(s.poses - ref.poses).max() < 1e-6
    # the batch solve and its front end end at the same minimum of the same graph
    front = s.params["front_end_final_error"]
    assert abs(s.params["final_error"] - front) <= 1e-6 * front
    assert "start_warning" not in s.params


def test_sam_started_from_its_front_end_refines_that_minimum(rng: np.random.Generator) -> None:
    """Equivalence: started from the iSAM2 front end's estimate (``initial="front_end"``, the
    default with unknown association) the batch solve starts at the front end's error and ends
    no higher, at the minimum the dead reckoning start also reaches on this run; with known ids
    there is no front end to start from, and saying so beats silently starting from dead
    reckoning."""
    hidden = hide_associations(square_run(rng))
    base = SamConfig(association="nn", covariances="none")
    assert base.initial == "front_end"
    s = sam(hidden, base)
    ref = sam(hidden, dataclasses.replace(base, initial="dead_reckoning"))
    front = s.params["front_end_final_error"]
    assert abs(s.params["initial_error"] - front) <= 1e-9 * front  # it started there
    assert s.params["final_error"] <= front * (1 + 1e-9)
    assert np.abs(s.poses - ref.poses).max() < 1e-6
    assert s.params["association_ids"] == ref.params["association_ids"]
    with pytest.raises(EstimatorError, match="front_end"):
        sam(square_run(np.random.default_rng(1)), SamConfig(initial="front_end"))


def test_sam_starts_where_its_association_has_an_estimate() -> None:
    """``initial="auto"`` resolves in the config, so what ran is what the config records."""
    assert SamConfig().initial == "dead_reckoning"
    assert SamConfig(association="jcbb").initial == "front_end"
    assert SamConfig(association="nn", initial="incremental").initial == "incremental"
    known = dataclasses.replace(SamConfig(association="nn"), association="known")
    assert known.initial == "front_end"  # resolved once, so sam_unknown's own replace keeps it


def test_sam_stuck_above_its_front_end_is_said() -> None:
    assert worse_than_front_end(4510.2675, 4510.2677) is None  # converged: equal
    assert worse_than_front_end(1.05 * 4510, 4510) is None  # within the margin
    note = worse_than_front_end(1.64e6, 4510.27)  # Victoria from dead reckoning
    assert note is not None and "1.64e+06" in note and "4510.27" in note
    assert worse_than_front_end(float("nan"), 1.0) is None


def test_isam2_acceptance_gate_at_its_own_r_rejects_rather_than_creating(
    rng: np.random.Generator,
) -> None:
    """``assoc_accept_scale`` reaches the front end: at 1/4 of the stated σ (R the data's own),
    re-observations whose innovation is large against ``C + R/16`` fail the acceptance test but
    pass the new-landmark test at ``C + R``, so they are rejected and no landmark is added; what
    pairs is right. How many fail depends on the prediction covariance C (measured: 54 of 305
    rows on this seed, none at scale 1); the bound is 5 %."""
    hidden = hide_associations(square_run(rng))
    base = isam2(hidden, Isam2Config(association="nn", covariances="none"))
    tight = isam2(
        hidden, Isam2Config(association="nn", covariances="none", assoc_accept_scale=0.25)
    )
    true = _true_ids(hidden)
    s0 = score_association(associations(base), true)
    s1 = score_association(associations(tight), true)
    assert s0.n_rejected <= 6 and s1.n_rejected > 0.05 * s1.n
    assert s1.accuracy_accepted == 1.0 and s1.n_landmarks_estimated == len(LANDMARKS)
    with pytest.raises(EstimatorError, match="assoc_accept_scale"):
        Isam2Config(association="nn", assoc_accept_scale=-1.0)


@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_isam2_association_accuracy_on_sim_large_prefix(method: SmootherAssociation) -> None:
    """≥ 99 % on the first 600 poses of sim-large (standard noise, true Q and R declared).

    With the χ²(0.999) acceptance gate a correct pairing is rejected with probability 0.001; over
    the ~3200 rows, failing the 1 % bound needs > 32 such misses: binomial tail < 1e-12.
    (The Ackermann odometry needs a 1 mm floor σ: with the default 1e-4 iSAM2 reports an
    indeterminate system at pose 268 with the known ids too.)
    """
    log = hide_associations(head(load("sim-large"), 599))
    cfg = Isam2Config(association=method, covariances="none", odometry_floor_sigma=1e-3)
    est = isam2(log, cfg)
    score = score_association(associations(est), _true_ids(log))
    assert score.accuracy >= 0.99
    assert score.accuracy_accepted >= 0.999


@pytest.mark.slow
def test_isam2_association_accuracy_on_full_sim_large() -> None:
    """The same bound on the whole run (13 718 rows, ~50 s); same false-alarm argument."""
    log = hide_associations(load("sim-large"))
    cfg = Isam2Config(association="nn", covariances="none", odometry_floor_sigma=1e-3)
    est = isam2(log, cfg)
    score = score_association(associations(est), _true_ids(log))
    assert score.accuracy >= 0.99


# ------------------------------------------------------- Cholesky, then QR (factorization="auto")
@pytest.fixture(scope="module")
def victoria_head(shared_data: Any) -> Log:
    """Victoria Park's first 2500 poses, undecimated: with pruning, Cholesky fails at pose 2470."""
    return head(load("victoria-park", data_dir=shared_data), 2500)


@pytest.fixture(scope="module")
def victoria_front_ends(victoria_head: Log) -> dict[str, Estimate]:
    """iSAM2's nearest-neighbour front end on ``victoria_head`` with each factorization
    (``cholesky``, ``qr``): the runs the tests below compare with (each made once)."""
    return {
        f: isam2(victoria_head, Isam2Config(association="nn", covariances="none", factorization=f))  # type: ignore[arg-type]
        for f in ("cholesky", "qr")
    }


@pytest.mark.xdist_group("victoria-front-ends")
def test_auto_factorization_reruns_a_failed_cholesky_run_with_qr(
    victoria_head: Log, victoria_front_ends: dict[str, Estimate]
) -> None:
    """The real failure: Victoria undecimated (1-2 ms control steps) with pruning stops GTSAM's
    Cholesky; ``auto`` reruns with QR, and its estimate is the QR run's, exactly."""
    chol, qr = victoria_front_ends["cholesky"], victoria_front_ends["qr"]
    assert "Indeterminate" in chol.params["failure"]
    auto = isam2(victoria_head, Isam2Config(association="nn", covariances="none"))
    assert "failure" not in auto.params and "failure" not in qr.params
    assert auto.params["factorization_used"] == "qr"
    assert (auto.params["factorization"], auto.params["on_failure"]) == ("auto", "return")  # asked
    assert auto.params["cholesky_failure"].endswith(chol.params["failure"].split(": ", 1)[1])
    np.testing.assert_array_equal(auto.poses, qr.poses)
    assert associations(auto).tolist() == associations(qr).tolist()


def test_auto_factorization_is_cholesky_where_cholesky_runs(rng: np.random.Generator) -> None:
    log = square_run(rng)
    auto = isam2(log, Isam2Config(association="nn", covariances="none"))
    chol = isam2(log, Isam2Config(association="nn", covariances="none", factorization="cholesky"))
    assert auto.params["factorization_used"] == "cholesky" and "cholesky_failure" not in auto.params
    np.testing.assert_array_equal(auto.poses, chol.poses)


@pytest.mark.xdist_group("victoria-front-ends")
def test_sam_refuses_the_ids_of_a_failed_front_end(
    victoria_head: Log, victoria_front_ends: dict[str, Estimate], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A front end that stopped at pose 2470 has no ids after it: SAM on them scored 93 m on the
    full run as if it were a result. Now SAM raises, naming the failure. (Its front end is the
    fixture's Cholesky run, which is SAM's own iSAM2 with ``cholesky``: not made again.)"""
    import dataclasses

    import slamkit.smoothing.smoothers as smoothers

    def front_end(log: Log, cfg: Isam2Config) -> Estimate:
        assert log is victoria_head
        assert dataclasses.replace(cfg, factorization="cholesky") == Isam2Config(
            association="nn", covariances="none", factorization="cholesky"
        )
        return victoria_front_ends["cholesky"]

    monkeypatch.setattr(smoothers, "isam2", front_end)
    with pytest.raises(EstimatorError, match="front end failed.*Indeterminate"):
        sam(victoria_head, SamConfig(association="nn", covariances="none"))


@pytest.mark.xdist_group("victoria-front-ends")
def test_sam_says_its_front_end_was_redone_by_qr(
    victoria_head: Log, victoria_front_ends: dict[str, Estimate]
) -> None:
    """SAM's front end is iSAM2 with ``auto`` too: its ids are the QR front end's, and it says so."""
    s = sam(victoria_head, SamConfig(association="nn", covariances="none"))
    assert s.params["front_end_factorization"] == "qr"
    assert "Indeterminate" in s.params["front_end_cholesky_failure"]
    assert associations(s).tolist() == associations(victoria_front_ends["qr"]).tolist()
