"""sim-home, quantisers, training, localisation, planning and the registered HMM methods."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from slamkit.datasets import load
from slamkit.datasets.home import (
    HOME_WALLS,
    catastrophic_event,
    home_graph,
    load_home,
    scans_for,
)
from slamkit.errors import DatasetError, EstimatorError
from slamkit.topological.hmm import (
    HMM,
    expected_counts,
    m_step,
    online_update,
)
from slamkit.topological.localise import correct_odometry, decode_online, localise, select_model
from slamkit.topological.planning import plan_route, transition_graph
from slamkit.topological.quantise import affinity_propagation, fit_codebook, kmeans
from slamkit.topological.training import (
    TrainingConfig,
    add_states,
    emission_counts,
    labelled_poses,
    odometry_variance,
    pose_features,
    refine_online,
    train,
    transition_counts,
    transition_points,
)

SMALL = TrainingConfig(n_states=20, n_symbols=16, ap_max_samples=300)


@pytest.fixture(scope="module")
def training_runs():
    return [load_home(20_000 + i, n_rooms=8) for i in range(3)]


@pytest.fixture(scope="module")
def model(training_runs):
    return train(training_runs, SMALL, np.random.default_rng(5))


# ------------------------------------------------------------------------ sim-home


def _wall_clearance(xy: np.ndarray) -> np.ndarray:
    a, e = HOME_WALLS[:, :2], HOME_WALLS[:, 2:] - HOME_WALLS[:, :2]
    w = xy[:, None, :] - a[None]
    u = np.clip((w * e).sum(-1) / (e * e).sum(-1), 0, 1)
    return np.linalg.norm(w - u[..., None] * e, axis=-1).min(axis=1)


def test_home_routes_stay_in_free_space() -> None:
    g = home_graph()
    assert g.number_of_nodes() > 20
    for seed in range(8):
        run = load_home(seed, n_rooms=4)
        assert _wall_clearance(run.log.truth.poses[:, :2]).min() > 0.1


def test_home_is_reproducible_and_scans_regenerate() -> None:
    a = load_home(7, n_rooms=3)
    b = load_home(7, n_rooms=3)
    np.testing.assert_array_equal(a.scans, b.scans)
    np.testing.assert_array_equal(a.log.controls, b.log.controls)
    log = load("sim-home", seed=7)  # registry default route length
    run = scans_for(log)
    assert run.scans.shape == (log.num_poses, 108)
    assert run.log is log
    # scans are the truth's: the noise-free scan at the truth is within 5σ of every return
    from slamkit.datasets.lidar import scan

    clean, hit = scan(log.truth.poses, HOME_WALLS, run.lidar)
    assert np.abs(run.scans - clean)[hit].max() < 5 * run.lidar.sigma * 1.5


def test_scans_for_rejects_a_foreign_log() -> None:
    log = load("sim-home", seed=2)
    with pytest.raises(DatasetError, match="sim-home log"):
        scans_for(log.replace(meta={**log.meta, "world": "sim-floor"}))
    other = load_home(3, n_rooms=6).log
    with pytest.raises(DatasetError, match="does not give this log"):
        scans_for(other.replace(meta={**other.meta, "seed": 4}))


def test_occluded_door_jambs_are_dropped() -> None:
    from slamkit.datasets.lidar import segment_blocked

    log = load("sim-home", seed=1)
    m = log.measurements
    blocked = segment_blocked(
        log.truth.poses[m.pose_index, :2],
        [log.truth.landmarks[i] for i in m.landmark_id],
        HOME_WALLS,
    )
    assert len(m) > 0 and not blocked.any()
    assert log.meta["occluded_measurements"] > 0


def test_catastrophic_event_changes_only_the_odometry() -> None:
    log = load_home(4, n_rooms=3).log
    bad = catastrophic_event(log, 50, 8, 1.5, 0.5)
    d = bad.controls - log.controls
    assert np.allclose(d[:50], 0) and np.allclose(d[58:], 0)
    np.testing.assert_allclose(d[50:58, 1], 1.5)
    np.testing.assert_array_equal(bad.truth.poses, log.truth.poses)
    assert scans_for(bad).log is bad  # the scans still regenerate


# ------------------------------------------------------------------------ quantisers


def _blobs(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    labels = np.repeat(np.arange(3), 40)
    return centres[labels] + 0.5 * rng.standard_normal((120, 2)), labels


def test_kmeans_recovers_separated_blobs(rng: np.random.Generator) -> None:
    x, truth = _blobs(rng)
    centres, labels = kmeans(x, 3, rng)
    # the partition is the true one (up to relabelling)
    assert len({(a, b) for a, b in zip(truth, labels, strict=True)}) == 3
    for c in centres:  # every centre within 3 standard errors of a blob mean (σ/√40 ≈ 0.08)
        assert np.min(np.linalg.norm(c - np.array([[0, 0], [10, 0], [0, 10]]), axis=1)) < 0.4


def test_affinity_propagation_finds_one_exemplar_per_blob(rng: np.random.Generator) -> None:
    x, truth = _blobs(rng)
    ex = affinity_propagation(x, preference=-50.0)
    assert sorted(truth[ex].tolist()) == [0, 1, 2]
    cb = fit_codebook(x, "affinity", 3, rng, max_samples=120)
    assert cb.n_symbols == 3
    assert len({(a, b) for a, b in zip(truth, cb.encode(x), strict=True)}) == 3


# ------------------------------------------------------------------------ training


def test_counts_closed_form() -> None:
    s = [np.array([0, 0, 1, 1, 2]), np.array([2, 1])]
    c = transition_counts(s, 3)
    expected = np.zeros((3, 3))
    expected[0, 0] = expected[0, 1] = expected[1, 1] = expected[1, 2] = expected[2, 1] = 1
    np.testing.assert_array_equal(c, expected)
    e = emission_counts(s, [np.array([1, 1, 0, 0, 1]), np.array([0, 0])], 3, 2)
    np.testing.assert_array_equal(e, [[0, 2], [3, 0], [1, 1]])
    poses = [
        np.array([[0, 0, 0], [1, 0, 0], [2, 0, np.pi / 2], [3, 0, 0], [4, 0, 0.0]]),
        np.zeros((2, 3)),
    ]
    sums, counts = transition_points(poses, s, 3)
    assert counts[0, 1] == 1 and counts[1, 2] == 1
    np.testing.assert_allclose(sums[0, 1], [1.5, 0, np.cos(np.pi / 4), np.sin(np.pi / 4)])


def test_dual_hmm_shares_the_transition_matrix(model) -> None:
    assert len(model.hmms) == 2 and model.n_states == 20
    np.testing.assert_array_equal(model.hmms[0].log_A, model.hmms[1].log_A)
    assert model.codebooks[0].method == "kmeans" and model.codebooks[1].method == "affinity"
    for h in model.hmms:
        np.testing.assert_allclose(h.A.sum(axis=1), 1.0)
        np.testing.assert_allclose(h.B.sum(axis=1), 1.0)
    # transitions happen between neighbouring states: the most frequent crossing of every
    # state leads to a centroid within 4.5 m (20 states in ~100 m² are ~2.3 m apart; the flat's
    # diagonal is 15 m)
    off = model.trans_counts * (1 - np.eye(20))
    j = np.argmax(off, axis=1)
    d = np.hypot(*(model.centroids[j, :2] - model.centroids[:, :2]).T)
    assert np.all(d[off.max(axis=1) > 0] < 4.5)


def test_training_is_reproducible(training_runs, model) -> None:
    again = train(training_runs, SMALL, np.random.default_rng(5))
    np.testing.assert_array_equal(again.centroids, model.centroids)
    np.testing.assert_array_equal(again.hmms[1].log_B, model.hmms[1].log_B)


def test_add_states_keeps_the_old_model(model) -> None:
    new_runs = [load_home(30_000, n_rooms=3, start="E")]
    grown = add_states(model, new_runs, 3, np.random.default_rng(1), novelty=0.0)
    assert grown.n_states == 23
    np.testing.assert_array_equal(grown.centroids[:20], model.centroids)
    assert grown.codebooks is model.codebooks
    assert np.all(grown.trans_counts[:20, :20] >= model.trans_counts)
    added = grown.trans_counts[:20, :20] - model.trans_counts
    assert added.sum() + grown.trans_counts[20:].sum() + grown.trans_counts[:20, 20:].sum() == (
        pytest.approx(new_runs[0].log.num_steps)
    )


def test_baum_welch_with_exact_pose_labels_is_counting(training_runs) -> None:
    """With truth labels and σ → 0 the posteriors are the nearest-centroid labels: the fitted
    model's expected counts are the hard counts of its own states along the labelled poses, and
    its centroids the means of their poses (hard EM, as k-means)."""
    cfg = dataclasses.replace(SMALL, quantisers=("kmeans",), fit="baum-welch", pose_sigma=1e-3)
    fitted = train(training_runs, cfg, np.random.default_rng(5))
    poses = [r.log.truth.poses for r in training_runs]
    states = [fitted.states_of(p) for p in poses]
    counts = transition_counts(states, fitted.n_states)
    np.testing.assert_allclose(fitted.trans_counts, counts, atol=1e-6)
    f = pose_features(np.vstack(poses), 1.0)
    s = np.concatenate(states)
    for j in np.unique(s).tolist():
        mean = f[s == j].mean(axis=0)
        mean[2:] /= np.hypot(*mean[2:])  # the heading part on its unit circle
        np.testing.assert_allclose(pose_features(fitted.centroids[j], 1.0)[0], mean, atol=1e-6)


def test_the_odometry_pipeline_needs_no_truth(training_runs) -> None:
    """Odometry labels and Baum-Welch read only what a robot records: the runs with their truth
    removed train the same model; truth labels then refuse with a clear error."""
    blind = [dataclasses.replace(r, log=r.log.replace(truth=None)) for r in training_runs]
    cfg = dataclasses.replace(
        SMALL, quantisers=("kmeans",), labels="odometry", fit="baum-welch", n_iter=3
    )
    a = train(training_runs, cfg, np.random.default_rng(5))
    b = train(blind, cfg, np.random.default_rng(5))
    np.testing.assert_array_equal(a.hmms[0].log_A, b.hmms[0].log_A)
    np.testing.assert_array_equal(a.centroids, b.centroids)
    with pytest.raises(EstimatorError, match="needs a training run with truth"):
        train(blind, dataclasses.replace(cfg, labels="truth"), np.random.default_rng(5))
    # the odometry labels start at the known start and their variance grows from zero there
    run = blind[0]
    np.testing.assert_array_equal(labelled_poses(run, "odometry")[0], run.log.initial_pose)
    v = odometry_variance(run)
    assert v[0] == 0 and v[-1] > v[len(v) // 2] > v[1] > 0


def test_refinement_adds_each_episodes_counts(model) -> None:
    """Online refinement with exact pose labels (truth, σ → 0) adds each new episode's hard counts
    of transitions and symbols to the running counts, and A and B follow them (incremental EM,
    memory = ∞); a finite memory caps the running counts at that many steps plus the last
    episode's. The centroids stay, the transition points gain the new crossings."""
    exact = dataclasses.replace(model, config=dataclasses.replace(model.config, pose_sigma=1e-3))
    new = [load_home(40_000 + i, n_rooms=3) for i in range(2)]
    refined = refine_online(exact, new)
    states = [model.states_of(r.log.truth.poses) for r in new]
    added = transition_counts(states, model.n_states)
    np.testing.assert_allclose(refined.trans_counts - model.trans_counts, added, atol=1e-6)
    symbols = [model.codebooks[1].encode(r.scans) for r in new]
    seen = emission_counts(states, symbols, model.n_states, model.codebooks[1].n_symbols)
    np.testing.assert_allclose(
        refined.emission_counts[1] - model.emission_counts[1], seen, atol=1e-6
    )
    A = refined.trans_counts + model.prior.trans
    np.testing.assert_allclose(refined.hmms[0].A, A / A.sum(axis=1, keepdims=True), atol=1e-12)
    np.testing.assert_array_equal(refined.hmms[0].log_A, refined.hmms[1].log_A)
    np.testing.assert_array_equal(refined.centroids, model.centroids)
    assert refined.tp_counts.sum() > model.tp_counts.sum()
    short = refine_online(exact, new, memory=200.0)
    assert short.trans_counts.sum() <= 200 + new[-1].log.num_poses
    with pytest.raises(EstimatorError, match="memory"):
        refine_online(model, new, memory=0.0)


# ------------------------------------------------------------------------ localisation


def test_kidnapped_localisation_beats_chance(model) -> None:
    """Over 10 seeded runs with unknown start, the online dual HMM's trusted states are correct
    far more often than a uniform guess (1/20). The bound 0.4 sits well below the ~0.8 measured
    and far above chance: failing it means the pipeline broke, not bad luck."""
    hits, trusted = 0, 0
    for seed in range(10):
        run = load_home(seed, n_rooms=2)
        loc = localise(run.log, run.scans, model, n_hmms=2)
        truth = model.states_of(run.log.truth.poses)
        ok = loc.online_trusted
        hits += int((loc.online_states[0][ok] == truth[ok]).sum())
        trusted += int(ok.sum())
    assert trusted > 0 and hits / trusted > 0.4


#: Seeds of the paired claims below; none is a training run, none is used by another test.
CLAIM_SEEDS = range(300, 330)


@pytest.fixture(scope="module")
def kidnapped(model) -> list[dict[str, float]]:
    """Per run of :data:`CLAIM_SEEDS` (2 rooms, unknown start): the single HMM's online state
    accuracy, the dual HMM's trusted precision, and position errors of the dual HMM's corrected
    online poses against odometry — with no initial information (started at the centre of the
    flat; errors over the second half of the run), and from the true start through a
    catastrophic odometry event at a third of the run (ω +1.5 rad/s, v × 0.5 for 2 s; errors
    over the last third)."""
    from slamkit.models import motion_model

    out = []
    for seed in CLAIM_SEEDS:
        run = load_home(seed, n_rooms=2)
        log, xy = run.log, run.log.truth.poses[:, :2]
        truth = model.states_of(run.log.truth.poses)
        loc = localise(log, run.scans, model, n_hmms=2)
        right = loc.online_states[0] == truth
        half, last = slice(log.num_poses // 2, None), slice(2 * log.num_poses // 3, None)
        odo = motion_model(log.motion).integrate([6.0, 4.5, 0.0], log.controls, log.dt)
        bad = catastrophic_event(log, log.num_steps // 3, 8, 1.5, 0.5)
        loc_bad = localise(bad, run.scans, model, n_hmms=2)
        odo_bad = motion_model(bad.motion).integrate(log.truth.poses[0], bad.controls, bad.dt)

        def err(p: np.ndarray, sl: slice) -> float:
            return float(np.hypot(*(p[sl, :2] - xy[sl]).T).mean())

        row = {"single_acc": float(right.mean())}
        row["dual_precision"] = float(right[loc.online_trusted].mean())
        row["hmm_kidnapped"] = err(loc.online_poses, half)
        row["odometry_kidnapped"] = err(odo, half)
        row["hmm_event"] = err(loc_bad.online_poses, last)
        row["odometry_event"] = err(odo_bad, last)
        out.append(row)
    return out


def _sign_test(wins: int, n: int) -> float:
    """One-sided sign-test p-value: P(≥ wins of n | each run a fair coin)."""
    from scipy.stats import binomtest

    return float(binomtest(wins, n, 0.5, alternative="greater").pvalue)


def test_a_trusted_dual_state_is_right_more_often_than_a_single_hmm_state(kidnapped) -> None:
    """Fuentes et al. §4.2.1, §5.3: trusting only where the k-means and affinity-propagation
    HMMs agree makes the estimates more often right. Paired over 30 runs, a sign test of
    "trusted dual precision > single accuracy" at false-alarm rate α = 0.01 (the chance of
    passing if the dual HMM were no better). On 40 other seeds the dual HMM won 83% of the runs,
    which passes this test with probability ≈ 0.93."""
    wins = sum(r["dual_precision"] > r["single_acc"] for r in kidnapped)
    assert _sign_test(wins, len(kidnapped)) < 0.01, f"{wins} wins of {len(kidnapped)}"


@pytest.mark.parametrize("failure", ["kidnapped", "event"])
def test_the_correction_beats_odometry_after_a_failure(kidnapped, failure: str) -> None:
    """Fuentes et al. §5.5.1-5.5.2: after a kidnapping (no initial pose) or a catastrophic
    odometry event, odometry never recovers while the dual HMM's corrected poses reset at
    trusted transitions. Paired over 30 runs, sign test of "HMM error < odometry error" at
    α = 0.01; on 40 other seeds the HMM won 88% of the runs in both cases (passing probability
    ≈ 0.99)."""
    wins = sum(r[f"hmm_{failure}"] < r[f"odometry_{failure}"] for r in kidnapped)
    assert _sign_test(wins, len(kidnapped)) < 0.01, f"{wins} wins of {len(kidnapped)}"


def test_online_decoding_uses_only_the_past(model) -> None:
    run = load_home(3, n_rooms=2)
    sym = model.codebooks[0].encode(run.scans)
    h = model.hmms[0]
    full = decode_online(h, sym, "forward")
    part = decode_online(h, sym[:60], "forward")
    np.testing.assert_array_equal(full[:60], part)
    fb = decode_online(h, sym[:80], "viterbi-buffer", buffer=10)
    np.testing.assert_array_equal(fb[:50], decode_online(h, sym[:50], "viterbi-buffer", 10))
    idx, ll = select_model(model.hmms, model.encode(run.scans))
    assert idx in (0, 1) and np.all(np.isfinite(ll))


def test_correction_resets_to_transition_points(model) -> None:
    run = load_home(5, n_rooms=2)
    truth = model.states_of(run.log.truth.poses)
    poses, reset = correct_odometry(run.log, truth, np.ones(len(truth), bool), model)
    k = np.flatnonzero(reset)
    assert len(k) > 0
    np.testing.assert_allclose(poses[k], model.tpoints[truth[k - 1], truth[k]])
    # never trusted: the centroids of the states
    cen, none = correct_odometry(run.log, truth, np.zeros(len(truth), bool), model)
    assert not none.any()
    np.testing.assert_array_equal(cen, model.centroids[truth])


def test_online_refinement_moves_the_visited_rows(model) -> None:
    """The training counts as sufficient statistics give the model back; stepwise EM on a short
    batch (Fuentes et al. §4.1 on eqs. 5-6: "changes only happen on the row and column related to
    the reading") moves the rows of the states the batch visits far more than the others."""
    h = model.hmms[0]
    same = m_step(h, model.stats(0), update="te")
    np.testing.assert_allclose(same.A, h.A, atol=1e-12)
    np.testing.assert_allclose(same.B, h.B, atol=1e-12)
    run = load_home(6, n_rooms=1)
    batch = [model.codebooks[0].encode(run.scans)[:40]]
    new, _ = online_update(h, model.stats(0), batch, 0.05)
    mass = expected_counts(h, batch).trans.sum(axis=1)  # expected visits of each state
    change = np.abs(new.A - h.A).max(axis=1)
    assert isinstance(new, HMM)
    assert (mass > 1.0).any() and (mass < 0.01).any()
    assert change[mass > 1.0].min() > 10 * change[mass < 0.01].max()


def test_dijkstra_route_follows_the_graph(model) -> None:
    g = transition_graph(model)
    a, b = 0, int(np.argmax(np.hypot(*(model.centroids[:, :2] - model.centroids[0, :2]).T)))
    route = plan_route(model, a, b)
    assert route[0] == a and route[-1] == b
    assert all(g.has_edge(u, v) for u, v in itertools.pairwise(route))
    with pytest.raises(EstimatorError, match="not in 0"):
        plan_route(model, 0, 99)


# ------------------------------------------------------------------------ registered methods


def test_registered_methods_return_estimates() -> None:
    from slamkit.experiments.methods import get_method, run_method

    log = load_home(11, n_rooms=2).log
    opts = {"n_states": "20", "n_symbols": "16", "n_training_runs": "2", "training_rooms": "6"}
    est = run_method("dual-hmm", log, seed=0, options=opts)
    assert est.poses.shape == (log.num_poses, 3) and est.online_poses is not None
    assert est.method == "dual-hmm" and est.params["dual"] is True
    assert not get_method("hmm").applies(load("sim-floor"))
    cfg = dataclasses.replace(get_method("hmm").config_type(), n_states=5)
    assert cfg.n_states == 5


def test_the_training_option_names_labels_and_fit() -> None:
    from slamkit.topological.method import HMMConfig

    assert HMMConfig(training="truth").labels == "truth"
    assert HMMConfig(training="odometry").labels == "odometry"
    assert HMMConfig(training="baum-welch").labels == "odometry"
    with pytest.raises(EstimatorError, match="unknown training 'em'"):
        HMMConfig(training="em")  # type: ignore[arg-type]
    with pytest.raises(EstimatorError, match="pose_sigma"):
        TrainingConfig(pose_sigma=0.0)
    with pytest.raises(EstimatorError, match="unknown fit"):
        TrainingConfig(fit="viterbi")  # type: ignore[arg-type]
