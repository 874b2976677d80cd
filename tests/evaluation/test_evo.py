"""Cross-check against evo, the de-facto trajectory evaluation tool, on real data: CMU Plaza1 truth
against dead reckoning, the planar poses padded to SE(3) with z = 0."""

from __future__ import annotations

import numpy as np
import pytest

evo_metrics = pytest.importorskip("evo.core.metrics")
evo_trajectory = pytest.importorskip("evo.core.trajectory")

from slamkit.datasets import load  # noqa: E402
from slamkit.evaluation import evaluate, relative_errors  # noqa: E402
from slamkit.filtering.dead_reckoning import dead_reckoning  # noqa: E402

PoseRelation = evo_metrics.PoseRelation
Unit = evo_metrics.Unit


def to_se3(poses: np.ndarray) -> list[np.ndarray]:
    out = np.tile(np.eye(4), (len(poses), 1, 1))
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    out[:, 0, 3], out[:, 1, 3] = poses[:, 0], poses[:, 1]
    return list(out)


@pytest.fixture(scope="module")
def plaza1():
    log = load("plaza1")
    est = dead_reckoning(log)
    assert log.truth is not None
    ref = evo_trajectory.PoseTrajectory3D(
        poses_se3=to_se3(log.truth.poses), timestamps=log.truth.times
    )
    traj = evo_trajectory.PoseTrajectory3D(poses_se3=to_se3(est.poses), timestamps=est.times)
    return log, est, ref, traj


def stats(metric) -> dict[str, float]:
    return {k: float(v) for k, v in metric.get_all_statistics().items()}


def test_aligned_ate_equals_evo_ape(plaza1) -> None:
    log, est, ref, traj = plaza1
    aligned = evo_trajectory.PoseTrajectory3D(poses_se3=traj.poses_se3, timestamps=traj.timestamps)
    R, t, _ = aligned.align(ref, correct_scale=False)
    # evo's Umeyama runs in 3-D: with z = 0 everywhere it must not tilt the plane
    np.testing.assert_allclose(R[2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(R[:2, 2], 0.0, atol=1e-12)
    assert t[2] == pytest.approx(0.0, abs=1e-12)
    ape = evo_metrics.APE(PoseRelation.translation_part)
    ape.process_data((ref, aligned))
    s = stats(ape)

    m = evaluate(est, log, alignment="se2")
    assert m.align_theta == pytest.approx(np.arctan2(R[1, 0], R[0, 0]), abs=1e-12)
    assert (m.align_tx, m.align_ty) == pytest.approx((t[0], t[1]), abs=1e-9)
    assert m.series is not None
    np.testing.assert_allclose(m.series.ate, ape.error, rtol=0, atol=1e-9)
    for ours, theirs in [
        ("ate_mean", "mean"),
        ("ate_rmse", "rmse"),
        ("ate_median", "median"),
        ("ate_max", "max"),
        ("ate_std", "std"),
    ]:
        assert m[ours] == pytest.approx(s[theirs], abs=1e-9), ours
    # and unaligned: evo's APE on the raw trajectories
    ape_raw = evo_metrics.APE(PoseRelation.translation_part)
    ape_raw.process_data((ref, traj))
    assert m.ate_abs_mean == pytest.approx(stats(ape_raw)["mean"], abs=1e-9)
    assert m.ate_abs_mean > m.ate_mean  # the alignment helps, by construction of least squares


def test_consecutive_relative_error_equals_evo_rpe(plaza1) -> None:
    log, est, ref, traj = plaza1
    m = evaluate(est, log)
    for relation, prefix in [
        (PoseRelation.translation_part, "rel_trans"),
        (PoseRelation.rotation_angle_rad, "rel_rot"),
    ]:
        rpe = evo_metrics.RPE(relation, delta=1, delta_unit=Unit.frames, all_pairs=False)
        rpe.process_data((ref, traj))
        s = stats(rpe)
        assert m.rel_n == len(rpe.error)
        for stat in ("mean", "rmse", "median", "max", "std"):
            assert m[f"{prefix}_{stat}"] == pytest.approx(s[stat], abs=1e-9), (prefix, stat)


@pytest.mark.parametrize("delta", [5.0, 25.0])
def test_distance_relations_equal_evo_rpe_in_metres(plaza1, delta: float) -> None:
    log, est, ref, traj = plaza1
    rpe = evo_metrics.RPE(
        PoseRelation.translation_part,
        delta=delta,
        delta_unit=Unit.meters,
        all_pairs=False,
        pairs_from_reference=True,
    )
    rpe.process_data((ref, traj))
    rel = relative_errors(est.poses, log.truth.poses, "distance", delta=delta)
    assert rel.j.tolist() == rpe.delta_ids
    np.testing.assert_allclose(rel.trans, rpe.error, rtol=0, atol=1e-9)
    # evo's default takes the pairs from the estimate's path
    rpe_est = evo_metrics.RPE(
        PoseRelation.translation_part, delta=delta, delta_unit=Unit.meters, all_pairs=False
    )
    rpe_est.process_data((ref, traj))
    rel_est = relative_errors(
        est.poses, log.truth.poses, "distance", delta=delta, pairs_from="estimate"
    )
    np.testing.assert_allclose(rel_est.trans, rpe_est.error, rtol=0, atol=1e-9)
