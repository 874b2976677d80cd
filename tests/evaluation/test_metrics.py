"""Closed-form tests of the evaluator (see docs/evaluation.md) and its error handling."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from slamkit.errors import EvaluationError
from slamkit.evaluation import (
    FIELDS,
    KEY_FIELDS,
    Metrics,
    evaluate,
    markdown_table,
    match_truth,
    pairs_by_distance,
    records_to_csv,
    records_to_frame,
    relative_errors,
)
from slamkit.geometry import compose, wrap
from slamkit.types import Estimate, Truth


def integrate(increments: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Poses from body-frame increments (a reference loop, independent of the evaluator)."""
    poses = [np.zeros(3) if start is None else np.asarray(start, float)]
    for u in increments:
        poses.append(compose(poses[-1], u))
    return np.array(poses)


def random_walk(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    inc = np.column_stack(
        [rng.uniform(0.5, 1.5, n - 1), rng.normal(0, 0.05, n - 1), rng.normal(0, 0.2, n - 1)]
    )
    return integrate(inc)


def make_estimate(poses: np.ndarray, times: np.ndarray | None = None, **kw) -> Estimate:
    t = np.arange(len(poses), dtype=float) if times is None else times
    return Estimate(times=t, poses=poses, method=kw.pop("method", "test"), **kw)


# --------------------------------------------------------------------------------------------
# Herranz et al. 2016, Fig. 3: one heading error at step k


@pytest.mark.parametrize("k", [1, 5, 17, 30, 48])
def test_single_heading_error_is_one_relation_whatever_k(k: int) -> None:
    n, phi = 50, 0.1
    true_inc = np.tile([1.0, 0.0, 0.0], (n - 1, 1))
    est_inc = true_inc.copy()
    est_inc[k - 1, 2] = phi  # the heading goes wrong on the step into pose k
    x, x_hat = integrate(true_inc), integrate(est_inc)

    rel = relative_errors(x_hat, x, "consecutive")
    nonzero = np.flatnonzero((rel.trans > 1e-12) | (rel.rot > 1e-12))
    assert nonzero.tolist() == [k - 1]  # only the relation (k-1, k)
    assert rel.rot[k - 1] == pytest.approx(phi, abs=1e-12)
    assert rel.trans[k - 1] == pytest.approx(0.0, abs=1e-12)
    assert rel.eps == pytest.approx(phi**2 / (n - 1), rel=1e-12)

    # the absolute (unaligned) error grows with the distance travelled after k
    m = evaluate(make_estimate(x_hat), Truth(np.arange(n, dtype=float), x), alignment="none")
    assert m.series is not None
    e = m.series.ate_abs
    np.testing.assert_allclose(e[: k + 1], 0.0, atol=1e-12)
    expected = (np.arange(n) - k).clip(0) * 2 * np.sin(phi / 2)  # chord of the turned path
    np.testing.assert_allclose(e, expected, atol=1e-9)
    assert m.rel_rot_max == pytest.approx(phi)


@pytest.mark.parametrize("k", [3, 20, 41])
def test_single_heading_error_in_distance_relations_is_one_relation(k: int) -> None:
    n = 50
    true_inc = np.tile([1.0, 0.0, 0.0], (n - 1, 1))
    est_inc = true_inc.copy()
    est_inc[k - 1, 2] = 0.05
    rel = relative_errors(integrate(est_inc), integrate(true_inc), "distance", delta=4.0)
    assert rel.i.tolist() == list(range(0, 45, 4)) and rel.j.tolist() == list(range(4, 49, 4))
    bad = (rel.trans > 1e-12) | (rel.rot > 1e-12)
    assert bad.sum() == 1
    assert rel.i[bad][0] < k <= rel.j[bad][0]


def test_pairs_by_distance_semantics() -> None:
    # steps of 1, 2, 0.5, 0.5, 3 m; delta 2 m: 0 -> 2 (3 m), 2 -> 5 (4 m)
    x = np.cumsum([0, 1, 2, 0.5, 0.5, 3])
    i, j = pairs_by_distance(np.column_stack([x, 0 * x]), 2.0)
    assert i.tolist() == [0, 2] and j.tolist() == [2, 5]
    with pytest.raises(EvaluationError, match="positive"):
        pairs_by_distance(np.zeros((3, 2)), 0.0)


# --------------------------------------------------------------------------------------------
# a rigid motion of the estimate


@pytest.mark.parametrize("alignment", ["se2", "first"])
def test_rigid_motion_gives_zero_aligned_error(alignment: str) -> None:
    rng = np.random.default_rng(1)
    x = random_walk(rng)
    T = np.array([12.0, -7.0, 2.5])
    x_hat = compose(T, x)
    lm_true = {3: np.array([5.0, 5.0]), 9: np.array([-20.0, 40.0])}
    lm_est = {b: compose(T, np.r_[p, 0.0])[:2] for b, p in lm_true.items()}
    truth = Truth(np.arange(len(x), dtype=float), x, lm_true)
    m = evaluate(make_estimate(x_hat, landmarks=lm_est), truth, alignment=alignment)
    assert m.ate_max == pytest.approx(0.0, abs=1e-9)
    assert m.map_max == pytest.approx(0.0, abs=1e-9)
    assert m.rel_trans_max == pytest.approx(0.0, abs=1e-9)
    assert m.rel_rot_max == pytest.approx(0.0, abs=1e-9)
    assert m.ate_abs_mean > 1.0  # unaligned, the motion shows
    # the alignment found is the inverse of T
    assert wrap(m.align_theta + T[2]) == pytest.approx(0.0, abs=1e-9)


def test_map_error_after_alignment() -> None:
    rng = np.random.default_rng(2)
    x = random_walk(rng)
    T = np.array([3.0, 1.0, -0.7])
    lm_true = {0: np.array([1.0, 2.0]), 1: np.array([10.0, -3.0]), 7: np.array([0.0, 9.0])}
    offset = {0: np.array([0.3, 0.4]), 1: np.array([0.0, -1.0]), 7: np.zeros(2)}
    # offsets in the truth's frame, then the whole estimate moved by T
    lm_est = {b: compose(T, np.r_[lm_true[b] + offset[b], 0.0])[:2] for b in lm_true}
    lm_est[42] = np.zeros(2)  # no truth for it
    truth = Truth(np.arange(len(x), dtype=float), x, {**lm_true, 5: np.ones(2)})
    m = evaluate(make_estimate(compose(T, x), landmarks=lm_est), truth)
    assert m.map_n == 3 and m.map_n_missing == 1 and m.map_n_extra == 1
    assert m.map_mean == pytest.approx((0.5 + 1.0 + 0.0) / 3, abs=1e-9)
    assert m.map_max == pytest.approx(1.0, abs=1e-9)


def test_map_error_of_an_estimator_that_numbered_its_own_landmarks() -> None:
    """Equivalence: an estimate whose landmarks carry the estimator's own ids (unknown
    association, ``params['association_ids']``) scores the same map error as the same landmarks
    under their true ids, once matched through the rows; an extra id (a duplicate) counts as
    extra. Without a true id per row the landmarks are paired by distance instead, never id by
    id."""
    rng = np.random.default_rng(3)
    x = random_walk(rng)
    lm_true = {0: np.array([1.0, 2.0]), 1: np.array([10.0, -3.0]), 7: np.array([0.0, 9.0])}
    lm_est = {b: lm_true[b] + rng.normal(0.0, 0.3, 2) for b in lm_true}
    rows_true = np.array([0, 1, 7, 0, 1, 7, 7, 0])
    own_of = {0: 5, 1: 3, 7: 0}  # the estimator's numbering
    rows_own = np.array([own_of[b] for b in rows_true])
    rows_own[-1] = 9  # one row of landmark 0 went to a duplicate the estimator started
    own = {own_of[b]: v for b, v in lm_est.items()} | {9: lm_true[0] + 5.0}
    times = np.arange(len(x), dtype=float)
    ref = evaluate(make_estimate(x, landmarks=lm_est), Truth(times, x, lm_true))
    truth = Truth(times, x, lm_true, association=rows_true)
    got = evaluate(
        make_estimate(x, landmarks=own, params={"association_ids": rows_own.tolist()}), truth
    )
    assert got.map_n == 3 and got.map_mean == pytest.approx(ref.map_mean, abs=1e-12)
    assert got.map_n_extra == 1 and "matched" in got.reasons["map_mean"]
    blind = evaluate(
        make_estimate(x, landmarks=own, params={"association_ids": rows_own.tolist()}),
        Truth(times, x, lm_true),
    )
    assert blind.map_matching == "distance" and "distance" in blind.reasons["map_mean"]
    # the duplicate (5 m off) loses to landmark 0's own estimate (0.3 m off), so the pairing is
    # the rows' one and the map error the same
    assert blind.map_n == 3 and blind.map_mean == pytest.approx(ref.map_mean, abs=1e-12)
    assert blind.map_n_extra == 1 and got.map_matching == "rows" and ref.map_matching == "ids"


def test_map_error_by_distance_closed_form() -> None:
    """Closed form of the distance pairing: the estimate moved by a rigid transform whose
    trajectory alignment undoes it. Estimate 2 is nearest true landmark 10, but pairing 1 with 10
    and 2 with 11 has the smaller sum, so the Hungarian pairing, not the greedy nearest, is the
    one scored. Estimate 3, 7 m off, is paired and scored as 7 m; estimate 4, far from all, is
    counted as extra, not scored."""
    rng = np.random.default_rng(4)
    x = random_walk(rng)
    T = np.array([-2.0, 5.0, 0.4])
    true = {10: np.array([0.0, 0.0]), 11: np.array([3.0, 0.0]), 12: np.array([20.0, 20.0])}
    in_truth = {
        1: np.array([-1.0, 0.0]),
        2: np.array([0.5, 0.0]),
        3: np.array([20.0, 27.0]),
        4: np.array([60.0, 60.0]),
    }
    est = {b: compose(T, np.r_[v, 0.0])[:2] for b, v in in_truth.items()}
    rows = np.zeros(len(x) - 1, int)  # the estimator's own ids, no truth for them
    m = evaluate(
        make_estimate(compose(T, x), landmarks=est, params={"association_ids": rows.tolist()}),
        Truth(np.arange(len(x), dtype=float), x, true),
    )
    assert m.map_matching == "distance" and m.map_n == 3 and m.map_n_extra == 1
    # 1-10 (1.0) + 2-11 (2.5) = 3.5 against 2-10 (0.5) + 1-11 (4.0) = 4.5; 3-12 is 7 m off
    assert m.map_mean == pytest.approx((1.0 + 2.5 + 7.0) / 3, abs=1e-9)
    assert m.map_max == pytest.approx(7.0, abs=1e-9)
    # an estimate without a finite position is left out of the pairing, not paired as NaN
    from slamkit.evaluation import match_landmarks_by_distance

    est[5] = np.array([np.nan, 0.0])
    relabel = match_landmarks_by_distance(est, true, None)
    assert 5 not in relabel and sorted(relabel.values()) == [10, 11, 12]


def test_ate_statistics_closed_form() -> None:
    x = integrate(np.tile([1.0, 0.0, 0.0], (9, 1)))
    shift = np.arange(10, dtype=float)  # error k at pose k, sideways
    x_hat = x + np.column_stack([0 * shift, shift, 0 * shift])
    m = evaluate(make_estimate(x_hat), Truth(np.arange(10.0), x), alignment="none")
    assert m.ate_mean == pytest.approx(4.5)
    assert m.ate_rmse == pytest.approx(np.sqrt(np.mean(shift**2)))
    assert m.ate_median == pytest.approx(4.5)
    assert m.ate_p90 == pytest.approx(8.1)
    assert m.ate_max == pytest.approx(9.0)
    assert m.ate_abs_mean == m.ate_mean


# --------------------------------------------------------------------------------------------
# sparse truth (GPS): interpolation, exclusion, 2-dof NEES


def test_sparse_positions_are_interpolated_and_counted() -> None:
    t_est = np.arange(0.0, 100.0, 0.1)
    v = np.array([1.5, -0.5])
    poses = np.column_stack(
        [v[0] * t_est, v[1] * t_est, np.full_like(t_est, np.arctan2(-0.5, 1.5))]
    )
    covs = np.tile(np.diag([0.04, 0.04, 0.01]), (len(t_est), 1, 1))
    est = make_estimate(poses, t_est, pose_covariances=covs)
    t_gps = np.arange(-5.3, 110.0, 1.0)  # some rows before and after the run
    gps = np.column_stack([v[0] * t_gps + 0.2, v[1] * t_gps, np.full_like(t_gps, np.nan)])
    gps[50, :2] = np.nan  # a gap
    m = evaluate(est, Truth(t_gps, gps, source="gps"), alignment="none")
    inside = (t_gps >= 0) & (t_gps <= t_est[-1])
    assert m.matching == "time"
    assert m.n_truth_outside == int((~inside).sum()) and m.n_truth_unknown == 1
    assert m.n_matched == int(inside.sum()) - 1
    assert m.ate_abs_mean == pytest.approx(0.2, abs=1e-9)  # linear interpolation is exact here
    assert m.nees_dof == "2"
    assert m.nees_mean == pytest.approx(0.2**2 / 0.04, rel=1e-9)
    assert m.rel_trans_mean is None and "heading" in m.reasons["rel_trans_mean"]


def test_heading_interpolated_on_the_circle() -> None:
    poses = np.array([[0.0, 0.0, np.pi - 0.1], [1.0, 0.0, -np.pi + 0.1]])
    est = make_estimate(poses, np.array([0.0, 1.0]))
    truth = Truth(np.array([0.5]), np.array([[0.5, 0.0, np.pi]]))
    mt = match_truth(est, truth, check_units=False)
    assert abs(wrap(mt.est[0, 2] - np.pi)) < 1e-12  # not 0, the average of the two numbers


# --------------------------------------------------------------------------------------------
# covariances: missing and singular are reported, not hidden


def test_missing_and_singular_covariances_are_counted() -> None:
    rng = np.random.default_rng(3)
    x = random_walk(rng, 30)
    covs = np.tile(np.eye(3) * 0.1, (30, 1, 1))
    covs[4] = 0.0  # singular
    covs[9] = np.nan  # missing
    covs[20] = np.diag([1.0, 1.0, 0.0])  # singular, rank 2
    est = make_estimate(x + 0.1, pose_covariances=covs)
    m = evaluate(est, Truth(np.arange(30.0), x))
    assert m.nees_n_singular == 2 and m.nees_n_missing == 1
    assert m.nees_first_invalid == 4 and "first" in m.reasons["nees_first_invalid"]
    assert m.nees_n == 27
    assert np.isfinite(m.nees_mean)
    assert m.series is not None and np.isnan(m.series.nees[[4, 9, 20]]).all()

    no_cov = evaluate(make_estimate(x + 0.1), Truth(np.arange(30.0), x))
    for name in ("nees_mean", "anees", "ci_mean"):
        assert no_cov[name] is None and "covariance" in no_cov.reasons[name]


def test_online_nees_uses_the_online_covariances() -> None:
    """Scoring ``online_poses`` takes ``online_pose_covariances`` (what the estimator claimed at
    the time), not the smoothed ones: 4× the covariance gives ¼ of the NEES, row by row."""
    rng = np.random.default_rng(5)
    x = random_walk(rng, 40)
    truth = Truth(np.arange(40.0), x)
    err = x + rng.normal(0, 0.1, x.shape)
    covs = np.tile(np.diag([0.01, 0.01, 0.01]), (40, 1, 1))
    est = make_estimate(
        x, pose_covariances=covs, online_poses=err, online_pose_covariances=4 * covs
    )
    smoothed = make_estimate(err, pose_covariances=covs)
    on, ref = evaluate(est, truth, poses="online"), evaluate(smoothed, truth)
    assert on.series is not None and ref.series is not None
    np.testing.assert_allclose(on.series.nees, ref.series.nees / 4, rtol=1e-12)
    assert evaluate(est, truth)["nees_mean"] == 0.0  # the smoothed poses are exact here
    no_online = evaluate(
        make_estimate(x, pose_covariances=covs, online_poses=err), truth, poses="online"
    )
    assert no_online["nees_mean"] is None
    assert "online pose covariances" in no_online.reasons["nees_mean"]


# --------------------------------------------------------------------------------------------
# errors a user can make


def test_errors_are_clear() -> None:
    x = random_walk(np.random.default_rng(4), 50)
    est = make_estimate(x)
    with pytest.raises(EvaluationError, match="mismatched lengths: 50 .* 40"):
        evaluate(est, Truth(np.arange(40.0), x[:40]), matching="index")
    with pytest.raises(EvaluationError, match="no time overlap"):
        evaluate(est, Truth(np.arange(100.0, 140.0), x[:40]))
    with pytest.raises(EvaluationError, match="truth is empty"):
        evaluate(est, Truth(np.zeros(0), np.zeros((0, 3))))
    with pytest.raises(EvaluationError, match="radians"):
        deg = x.copy()
        deg[:, 2] = np.degrees(deg[:, 2]) + 400.0
        evaluate(est, Truth(np.arange(50.0), deg))
    with pytest.raises(EvaluationError, match="time units"):
        evaluate(est, Truth(np.arange(50.0) * 1000.0, x))
    with pytest.raises(EvaluationError, match="length units"):
        mm = x.copy()
        mm[:, :2] *= 1000.0
        evaluate(est, Truth(np.arange(50.0), mm))
    with pytest.raises(EvaluationError, match="no known position"):
        evaluate(est, Truth(np.arange(50.0), np.full((50, 3), np.nan)))
    with pytest.raises(EvaluationError, match="unknown alignment"):
        evaluate(est, Truth(np.arange(50.0), x), alignment="sim3")  # type: ignore[arg-type]
    with pytest.raises(EvaluationError, match="online"):
        evaluate(est, Truth(np.arange(50.0), x), poses="online")


# --------------------------------------------------------------------------------------------
# the record: JSON, CSV, DataFrame, markdown


def test_record_round_trips(tmp_path) -> None:
    rng = np.random.default_rng(5)
    x = random_walk(rng, 80)
    covs = np.tile(np.eye(3) * 0.05, (80, 1, 1))
    est = make_estimate(
        x + rng.normal(0, 0.1, x.shape),
        pose_covariances=covs,
        step_seconds=np.full(79, 0.001),
        seed=7,
    )
    m = evaluate(est, Truth(np.arange(80.0), x), dataset="walk")
    d = m.to_dict()
    assert list(d)[:-1] == list(FIELDS) and set(KEY_FIELDS) <= set(d)
    # every None has a reason, every number is finite
    for k in FIELDS:
        if d[k] is None:
            assert k in d["reasons"], k
        elif isinstance(d[k], float):
            assert np.isfinite(d[k])
    assert d["map_mean"] is None and "landmarks" in d["reasons"]["map_mean"]
    assert d["runtime_s"] == pytest.approx(0.079)
    assert d["nees_first_invalid"] is None and "usable" in d["reasons"]["nees_first_invalid"]
    path = tmp_path / "metrics.json"
    m.to_json(path)
    back = Metrics.from_json(path)
    assert back.to_dict() == json.loads(path.read_text())
    assert back.ate_rmse == m.ate_rmse

    other = evaluate(est, Truth(np.arange(80.0), x), alignment="none", dataset="walk")
    df = records_to_frame([m, other])
    assert isinstance(df, pd.DataFrame) and df.shape == (2, len(FIELDS) + 1)
    assert df["alignment"].tolist() == ["se2", "none"]
    csv = records_to_csv([m, other], tmp_path / "m.csv")
    back_df = pd.read_csv(csv)
    np.testing.assert_allclose(back_df["ate_mean"], df["ate_mean"])
    assert back_df["map_mean"].isna().all() and "map_mean: " in back_df["unavailable"][0]

    table = markdown_table([m, other]).splitlines()
    assert table[0].split(" | ")[2] == "ate_mean"
    assert len(table) == 4 and "–" in table[2]  # map_mean unavailable
    with pytest.raises(EvaluationError, match="unknown columns"):
        markdown_table([m], columns=("nope",))


# --------------------------------------------------------------------------------------------
# a truth of landmarks only (beacons surveyed in their own frame, no pose truth)


def landmark_truth(n_poses: int = 30) -> Truth:
    t = np.arange(n_poses, dtype=float)
    beacons = {0: [700.0, 430.0], 1: [635.0, 168.0], 2: [243.0, 364.0], 5: [900.0, 100.0]}
    return Truth(t, np.full((n_poses, 3), np.nan), {b: np.array(p) for b, p in beacons.items()})


def test_landmarks_only_truth_aligns_on_the_landmarks_and_scores_the_map(rng) -> None:
    tr = landmark_truth()
    motion = np.array([-40.0, 12.0, 2.1])  # the estimate's frame → the truth's is its inverse
    est_lm = {b: compose(motion, np.r_[p, 0.0])[:2] for b, p in tr.landmarks.items()}
    est = make_estimate(random_walk(rng, 30), landmarks=est_lm)
    m = evaluate(est, tr)
    assert m.map_n == 4 and m.map_mean < 1e-9
    back = compose(np.array([m.align_tx, m.align_ty, m.align_theta]), np.r_[est_lm[5], 0.0])
    np.testing.assert_allclose(back[:2], tr.landmarks[5], atol=1e-9)
    for name in ("ate_mean", "ate_abs_mean", "rel_trans_mean", "nees_mean"):
        assert m.values[name] is None and "landmark positions only" in m.reasons[name]
    assert "degrees of freedom" in m.reasons["map_mean"]


def test_landmarks_only_map_error_is_the_rigid_fit_residual(rng) -> None:
    tr = landmark_truth()
    true = np.array([tr.landmarks[b] for b in sorted(tr.landmarks)])
    noisy = true + rng.normal(0, 2.0, true.shape)
    est = make_estimate(
        random_walk(rng, 30), landmarks=dict(zip(sorted(tr.landmarks), noisy, strict=True))
    )
    m = evaluate(est, tr)
    # the residual of the least-squares rigid fit, by an independent closed form (Kabsch)
    pc, qc = noisy - noisy.mean(0), true - true.mean(0)
    U, _, Vt = np.linalg.svd(pc.T @ qc)
    Rm = (U @ Vt).T
    resid = np.linalg.norm(pc @ Rm.T - qc, axis=1)
    assert m.map_rmse == pytest.approx(np.sqrt(np.mean(resid**2)), rel=1e-9)
    unaligned = evaluate(est, tr, "none")
    assert unaligned.map_mean == pytest.approx(np.linalg.norm(noisy - true, axis=1).mean())


def test_landmarks_only_truth_refuses_first_alignment_and_needs_two_landmarks(rng) -> None:
    tr = landmark_truth()
    est = make_estimate(random_walk(rng, 30), landmarks={0: np.zeros(2)})
    with pytest.raises(EvaluationError, match="'first' alignment needs a true pose"):
        evaluate(est, tr, "first")
    m = evaluate(est, tr)
    assert m.map_mean is None and "a rigid fit needs two" in m.reasons["map_mean"]
    assert m.map_n_missing == 3
