"""A measured descriptor (Victoria's trunk diameter) as an association cue: closed forms, the cue
switched off by NaN = no cue at all, a planted pair it must split, its σ from an association's
ids, and a seeded twin-landmark world where it must remove wrong pairings."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from scipy.stats import chi2

from slamkit.association import (
    REJECT,
    AssociationConfig,
    DescriptorMeans,
    OnlineAssociator,
    descriptor_d2,
    descriptor_gates,
    descriptor_scatter,
    ml_with_descriptor,
    nearest_neighbour,
    with_descriptor,
)
from slamkit.errors import DatasetError, EstimatorError, EvaluationError
from slamkit.evaluation import score_association
from slamkit.experiments.runner import head_seconds
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.filtering.fastslam import FastSLAMConfig
from slamkit.models.sensors import BearingRangeSensor
from slamkit.smoothing import Isam2Config, isam2
from slamkit.types import Measurements, load_log, save_log
from tests.helpers.twin import twin_world, twin_world_ekf

SENSOR = BearingRangeSensor()
R_SMALL = np.diag([0.05**2, 0.005**2])

# --------------------------------------------------------------------------------------------
# helpers the ML reference-loop tests share


# --------------------------------------------------------------------------------------------
# closed forms


def test_descriptor_d2_closed_form_and_nan_means_no_term():
    d = np.array([0.30, np.nan, 0.50])
    d_hat = np.array([0.20, 0.50, np.nan])
    var = np.array([0.01, 0.02, np.inf])
    D, both = descriptor_d2(d, d_hat, var, 0.1)
    assert both.tolist() == [[True, True, False], [False, False, False], [True, True, False]]
    assert D[0, 0] == pytest.approx(0.1**2 / (0.01 + 0.01))
    assert D[0, 1] == pytest.approx(0.2**2 / (0.01 + 0.02))
    assert D[2, 0] == pytest.approx(0.3**2 / 0.02)
    assert D[2, 1] == pytest.approx(0.0)
    assert (D[~both] == 0).all()


def test_descriptor_gates_add_a_degree_of_freedom_where_the_pair_has_one():
    both = np.array([[True, False]])
    acc, new = descriptor_gates(both, 0.99, 0.999)
    assert acc[0, 0] == pytest.approx(chi2.ppf(0.99, 3))
    assert acc[0, 1] == pytest.approx(chi2.ppf(0.99, 2))
    assert new[0, 0] == pytest.approx(chi2.ppf(0.999, 3))
    assert new[0, 1] == pytest.approx(chi2.ppf(0.999, 2))


def test_ml_weighs_every_candidate_of_a_row_and_its_p0_in_the_same_units():
    """A row with a diameter: against a slot with one it gains the descriptor's Gaussian, against
    a slot without one (n = 0) p₀'s descriptor share, so its likelihood over p₀ there is what it
    is with no cue at all; a row without a diameter is untouched."""
    rng = np.random.default_rng(3)
    D2, logdet = rng.uniform(0, 6, (1, 2, 2)), rng.uniform(-4, 0, (1, 2, 2))
    logdet_R = np.array([-3.0, -2.5])
    d, sigma = np.array([0.45, np.nan]), 0.1
    desc_sum, desc_n = np.array([[0.0, 3 * 0.40]]), np.array([[0, 3]])
    cue = ml_with_descriptor(D2, logdet, None, logdet_R, d, desc_sum, desc_n, sigma, 0.99, 0.999)
    n2, n3 = chi2.ppf(0.999, 2), chi2.ppf(0.999, 3)
    p0_plain = -0.5 * (n2 + logdet_R)

    def ll(D: np.ndarray, ld: np.ndarray) -> np.ndarray:
        return -0.5 * (D + ld)

    gain = ll(cue.D2, cue.logdet) - ll(D2, logdet)
    share = cue.log_p0[0] - p0_plain[0]  # the descriptor's share of the row's p₀
    assert share == pytest.approx(-0.5 * (n3 - n2 + np.log(2 * np.pi * sigma**2)))
    assert gain[0, 0, 0] == pytest.approx(share)  # slot without a diameter: as a new value
    assert cue.loglik[0, 0, 0] == pytest.approx(share)
    s2 = sigma**2 * (1 + 1 / 3)
    assert gain[0, 0, 1] == pytest.approx(-0.5 * (0.05**2 / s2 + np.log(2 * np.pi * s2)))
    assert cue.accept[0, 0].tolist() == pytest.approx([chi2.ppf(0.99, 2), chi2.ppf(0.99, 3)])
    assert (gain[0, 1] == 0).all() and (cue.loglik[0, 1] == 0).all()  # the NaN row
    assert cue.log_p0[1] == pytest.approx(p0_plain[1])


def test_nn_ranks_pairs_of_different_degrees_of_freedom_by_their_tail_probability():
    """Row 0 has a diameter; landmark 0 has none (a 2-D test), landmark 1 one (3-D). With D²
    4.0 against 4.5, plain D² would take landmark 0; P(χ²₂ > 4.0) = 0.135 < P(χ²₃ > 4.5) =
    0.212, so NN takes landmark 1. With a diameter on both landmarks the ranking is D²'s."""
    means = DescriptorMeans(0.1)
    means.add([1], [0.30])
    D2 = np.array([[4.0, 4.5 - 0.05**2 / (2 * 0.1**2)]])  # the term adds 0.05² / (σ² + σ²/1)
    t = with_descriptor(D2, None, np.array([0.35]), means, [0, 1], 0.999, 0.99999)
    assert t.D2[0].tolist() == pytest.approx([4.0, 4.5])
    assert t.score[0].tolist() == pytest.approx([-chi2.logsf(4.0, 2), -chi2.logsf(4.5, 3)])
    assert nearest_neighbour(t.D2, t.accept, t.new, True, t.D2_new, t.score).tolist() == [1]
    assert nearest_neighbour(t.D2, t.accept, t.new, False, t.D2_new, t.score).tolist() == [1]
    assert nearest_neighbour(t.D2, t.accept, t.new, True, t.D2_new).tolist() == [0]
    means.add([0], [0.35])  # now both landmarks have one: same dof, D² ranks
    u = with_descriptor(D2, None, np.array([0.35]), means, [0, 1], 0.999, 0.99999)
    assert u.score is u.D2


def test_descriptor_means_is_the_mean_with_variance_sigma2_over_n():
    m = DescriptorMeans(0.1)
    m.add([3, 3, 5, -2, 3], [0.2, 0.4, 0.7, 9.0, np.nan])  # −2 (rejected) and NaN skipped
    mean, var = m.estimate([3, 5, 8])
    assert mean[:2] == pytest.approx([0.3, 0.7])
    assert var[:2] == pytest.approx([0.01 / 2, 0.01])
    assert np.isnan(mean[2]) and np.isinf(var[2])
    m.remove(3)
    assert np.isnan(m.estimate([3])[0][0])


def test_descriptor_scatter_is_the_pooled_within_landmark_sd():
    ids = np.array([0, 0, 0, 1, 1, -2, 2])
    d = np.array([1.0, 2.0, 3.0, 5.0, 7.0, 100.0, 4.0])  # the rejected row and a singleton
    sigma, dof = descriptor_scatter(ids, d)
    assert dof == (3 - 1) + (2 - 1)
    assert sigma == pytest.approx(np.sqrt((1 + 0 + 1 + 1 + 1) / 3))
    with pytest.raises(EvaluationError, match="two descriptor values"):
        descriptor_scatter([0, 1], [0.1, 0.2])
    with pytest.raises(EvaluationError, match="3 ids for 2"):
        descriptor_scatter([0, 0, 1], [0.1, 0.2])


def test_descriptor_scatter_recovers_sigma_on_seeded_groups():
    """200 landmarks of 2-30 rows each, σ 0.08: the pooled SD's sampling SD is σ/√(2 dof) (about
    0.0009 here); the estimate must lie within 4 of them, on each of 20 seeds."""
    for seed in range(20):
        rng = np.random.default_rng(seed)
        n = rng.integers(2, 31, 200)
        ids = np.repeat(np.arange(200), n)
        d = rng.uniform(0.1, 1.0, 200)[ids] + rng.normal(0.0, 0.08, len(ids))
        sigma, dof = descriptor_scatter(ids, d)
        assert abs(sigma - 0.08) < 4 * 0.08 / np.sqrt(2 * dof)


def test_config_checks_descriptor_sigma():
    with pytest.raises(EstimatorError, match="finite positive"):
        AssociationConfig("nn", descriptor_sigma=0.0)
    with pytest.raises(EstimatorError, match="'nn' only, not 'jcbb'"):
        AssociationConfig("jcbb", descriptor_sigma=0.1)
    with pytest.raises(EstimatorError, match="'nn' or 'ml' only, not 'jcbb'"):
        EKFConfig(association="jcbb", assoc_descriptor_sigma=0.1)
    with pytest.raises(EstimatorError, match="'nn' or 'ml' only, not 'known'"):
        FastSLAMConfig(association="known", assoc_descriptor_sigma=0.1)
    with pytest.raises(EstimatorError, match="'nn' only, not 'known'"):
        Isam2Config(association="known", assoc_descriptor_sigma=0.1)
    with pytest.raises(EstimatorError, match="assoc_descriptor_sigma is NaN"):
        Isam2Config(association="nn", assoc_descriptor_sigma=float("nan"))


# --------------------------------------------------------------------------------------------
# the front end: a planted pair, and NaN = no cue


def _front(sigma: float | None, new: bool = True) -> OnlineAssociator:
    cfg = AssociationConfig("nn", prune=False, descriptor_sigma=sigma, descriptor_new=new)
    return OnlineAssociator(SENSOR, R_SMALL, cfg)


def test_a_different_diameter_at_the_same_place_starts_a_new_landmark():
    """One landmark seen five times with diameter 0.30; then a detection at the same place with
    0.90. Range and bearing alone pair it; with σ_d 0.05 its descriptor term is 0.6² /
    (0.05² (1 + 1/5)) = 120, beyond χ²₃(0.99999) ≈ 25.9, so it starts a new landmark, and a
    detection with 0.32 still pairs. With the new-landmark test on range and bearing alone
    (``descriptor_new=False``) the 0.90 row is rejected instead."""
    lm = np.array([[10.0, 2.0]])
    pose, Pxx, Pl = np.zeros(3), np.diag([1e-4, 1e-4, 1e-6]), np.eye(2)[None] * 1e-3
    z = SENSOR.h(pose, lm)
    for sigma, new, want in (
        (None, True, [0, 0]),
        (0.05, True, [1, 0]),  # 1: a new landmark
        (0.05, False, [REJECT, 0]),
    ):
        f = _front(sigma, new)
        first, _ = f.associate(
            z, pose, Pxx, [], np.zeros((0, 2)), np.zeros((0, 2, 2)), descriptors=[0.30]
        )
        assert first.tolist() == [0]
        for _ in range(4):
            f.associate(z, pose, Pxx, [0], lm, Pl, descriptors=[0.30])
        out = [
            int(f.associate(z, pose, Pxx, [0], lm, Pl, descriptors=[d])[0][0]) for d in (0.9, 0.32)
        ]
        assert out == want


def test_the_front_end_needs_the_descriptors_when_the_cue_is_on():
    with pytest.raises(EstimatorError, match="no descriptors"):
        _front(0.1).associate(
            np.zeros((1, 2)) + 5, np.zeros(3), np.eye(3), [], np.zeros((0, 2)), np.zeros((0, 2, 2))
        )


# --------------------------------------------------------------------------------------------
# a twin-landmark world with diameters


def test_measurements_carry_descriptors_through_select_save_and_load(tmp_path):
    log = twin_world(1, 1.0, 0.05)
    m = log.measurements
    assert m.descriptor is not None and m.descriptor.shape == (len(m),)
    part = head_seconds(log, 20.0)
    assert part.measurements.descriptor == pytest.approx(m.descriptor[: len(part.measurements)])
    back = load_log(save_log(log, tmp_path / "twin"))
    assert back.measurements.descriptor == pytest.approx(m.descriptor)
    plain = load_log(
        save_log(
            log.replace(measurements=dataclasses.replace(m, descriptor=None)), tmp_path / "plain"
        )
    )
    assert plain.measurements.descriptor is None
    with pytest.raises(DatasetError, match="descriptor"):
        Measurements(
            m.pose_index, m.landmark_id, m.range, m.bearing, m.time, descriptor=m.descriptor[:-1]
        )
    with pytest.raises(DatasetError, match="descriptor"):
        Measurements(
            m.pose_index[:1],
            m.landmark_id[:1],
            m.range[:1],
            m.bearing[:1],
            m.time[:1],
            descriptor=[np.inf],
        )


def test_nan_descriptors_give_the_plain_association_in_the_ekf_and_isam2():
    """A descriptor term is only made where the row and the landmark both have one, so with every
    row NaN the cue changes nothing: the same ids, row for row."""
    log = head_seconds(twin_world(1, 5.0, 0.05), 60.0)
    m = log.measurements
    blind = log.replace(measurements=dataclasses.replace(m, descriptor=np.full(len(m), np.nan)))
    ekf = [
        run_ekf(
            lg, np.random.default_rng(0), EKFConfig(association="nn", assoc_descriptor_sigma=s)
        ).params["association_ids"]
        for lg, s in ((log, None), (blind, 0.05))
    ]
    assert ekf[0] == ekf[1]
    sm = [
        isam2(lg, Isam2Config(association="nn", assoc_descriptor_sigma=s)).params["association_ids"]
        for lg, s in ((log, None), (blind, 0.05))
    ]
    assert list(sm[0]) == list(sm[1])


def test_the_cue_needs_a_log_with_descriptors():
    log = head_seconds(twin_world(1, 1.0, 0.05), 5.0)
    plain = log.replace(measurements=dataclasses.replace(log.measurements, descriptor=None))
    with pytest.raises(EstimatorError, match="no descriptor"):
        run_ekf(
            plain, np.random.default_rng(0), EKFConfig(association="nn", assoc_descriptor_sigma=0.1)
        )
    with pytest.raises(EstimatorError, match="no descriptor"):
        isam2(plain, Isam2Config(association="nn", assoc_descriptor_sigma=0.1))


@pytest.mark.xdist_group("twin-world-ekf")  # its runs without the cue are test_association's
@pytest.mark.parametrize("seed", [1, 2])
def test_ekf_nn_pairs_more_rows_right_with_the_diameter_cue(seed: int) -> None:
    """The whole twin world (2548 poses, 255 s) with R stated 5× too large in σ: on range and bearing alone
    nearest neighbour rejects the rows that fit a landmark and its twin 2.5 m away (4700-5000
    of 27 400) and pairs some with the twin. With the diameter (σ_d = 0.05 m, the value the data
    were drawn with, against 0.26 m between landmarks) the share of all rows paired with their
    own landmark must rise by at least 5 points (measured 80.9 → 95.6 % and 82.6 → 95.8 % on
    seeds 1, 2), the accepted rows stay ≥ 99.5 % right (measured 99.89 / 99.83 %; without the
    cue 99.19 / 99.89 %) and the map gains no duplicates beyond 5 % of the true landmarks."""
    log = twin_world(seed, 5.0, 0.05)
    assert log.truth is not None and log.truth.association is not None
    sc = {
        s: score_association(
            twin_world_ekf(seed, descriptor_sigma=s).params["association_ids"],
            log.truth.association,
        )
        for s in (None, 0.05)
    }
    assert sc[0.05].accuracy >= sc[None].accuracy + 0.05
    assert sc[0.05].accuracy_accepted >= 0.995
    assert sc[0.05].n_landmarks_estimated <= 1.05 * sc[0.05].n_landmarks_true


@pytest.mark.parametrize("seed", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_fastslam2_ml_pairs_more_rows_right_with_the_diameter_cue(seed: int) -> None:
    """The same twin world for FastSLAM 2.0 (30 particles, per-particle ML): with the diameter in
    each particle's association and weights the share of rows paired right must rise by at
    least 5 points (measured 76.7 → 93.7 % and 78.6 → 95.2 %, seeds 1, 2), the accepted rows be
    no less often right (96.6 → 97.8 %, 97.2 → 99.3 %) and the trajectory no worse (ATE 5.64 →
    3.78 m, 9.91 → 2.41 m)."""
    from slamkit.evaluation import evaluate
    from slamkit.filtering.fastslam import FastSLAMConfig, run_fastslam

    log = twin_world(seed, 5.0, 0.05)
    assert log.truth is not None and log.truth.association is not None
    sc, ate = {}, {}
    for s in (None, 0.05):
        cfg = FastSLAMConfig(
            particles=30, variant="2.0", association="ml", assoc_descriptor_sigma=s
        )
        est = run_fastslam(log, np.random.default_rng(0), cfg)
        sc[s] = score_association(est.params["association_ids"], log.truth.association)
        ate[s] = evaluate(est, log).ate_rmse
    assert sc[0.05].accuracy >= sc[None].accuracy + 0.05
    assert sc[0.05].accuracy_accepted >= sc[None].accuracy_accepted
    assert ate[0.05] <= ate[None]


def _unscented_scores(method: str) -> dict[float | None, Any]:
    """Association scores of UFastSLAM or Hf SLAM (30 particles, ML) on the twin world's first
    120 s, seed 1, without and with the diameter (σ_d 0.05 m)."""
    from slamkit.filtering.hfslam import HfSLAMConfig, run_hfslam
    from slamkit.filtering.ufastslam import UFastSLAMConfig, run_ufastslam

    log = head_seconds(twin_world(1, 5.0, 0.05), 120.0)
    assert log.truth is not None and log.truth.association is not None
    sc = {}
    for s in (None, 0.05):
        if method == "ufastslam":
            est = run_ufastslam(
                log,
                np.random.default_rng(0),
                UFastSLAMConfig(particles=30, association="ml", assoc_descriptor_sigma=s),
            )
        else:
            est = run_hfslam(
                log,
                np.random.default_rng(0),
                HfSLAMConfig(particles=30, association="ml", assoc_descriptor_sigma=s),
            )
        sc[s] = score_association(est.params["association_ids"], log.truth.association)
    return sc


def test_ufastslam_ml_pairs_more_rows_right_with_the_diameter_cue() -> None:
    """UFastSLAM on the twin world: the diameter must raise the share of rows paired right by at
    least 5 points and not lower the accepted rows' (measured 73.3 → 92.4 %, accepted 97.9 →
    99.7 %)."""
    sc = _unscented_scores("ufastslam")
    assert sc[0.05].accuracy >= sc[None].accuracy + 0.05
    assert sc[0.05].accuracy_accepted >= sc[None].accuracy_accepted


def test_hfslam_ml_keeps_its_association_with_the_diameter_cue() -> None:
    """Hf SLAM on the same world: its IFLS shrinks the stated R, which already resolves the twins
    (measured 99.64 % of rows right without the cue); with the cue the share must not fall by
    more than 0.2 points (measured 99.68 %)."""
    sc = _unscented_scores("hfslam")
    assert sc[None].accuracy >= 0.99  # the premise: IFLS resolves them
    assert sc[0.05].accuracy >= sc[None].accuracy - 0.002
