"""The slamkit command end to end (in-process: ``main(argv)``)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from slamkit.cli import main
from slamkit.datasets.io import read_tum
from slamkit.types import Estimate


def test_datasets_lists_plaza_as_available_without_network_or_data(monkeypatch, capsys):
    monkeypatch.delenv("SLAMKIT_DATA", raising=False)
    assert main(["datasets"]) == 0
    table, _, options = capsys.readouterr().out.partition("\n\n")
    rows = {line.split()[0]: line for line in table.splitlines()[2:]}
    assert rows["plaza1"].rstrip().endswith("yes")
    assert rows["plaza2"].rstrip().endswith("yes")
    assert options.startswith("dataset options (--dataset-option KEY=VALUE):")
    assert "  victoria-park steering_offset: " in options


def test_methods_lists_dead_reckoning(capsys):
    assert main(["methods"]) == 0
    assert "dead-reckoning" in capsys.readouterr().out


def test_run_writes_estimate_trajectory_and_config(tmp_path, capsys):
    out = tmp_path / "dr"
    argv = ["run", "dead-reckoning", "--dataset", "plaza2", "--out", str(out), "--seed", "5"]
    assert main([*argv, "--plot"]) == 0
    est = Estimate.load(out / "estimate.npz")
    assert est.poses.shape == (4091, 3) and est.seed == 5
    times, poses = read_tum(out / "trajectory.tum")
    np.testing.assert_allclose(times, est.times, atol=1e-6)
    np.testing.assert_allclose(poses[:, :2], est.poses[:, :2], atol=1e-6)
    config = json.loads((out / "config.json").read_text())
    assert config["method"] == "dead-reckoning" and config["dataset"] == "plaza2"
    figure = out / "trajectory.png"
    assert (
        figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        and "trajectory.png" in capsys.readouterr().out
    )


def test_run_draws_an_estimate_without_truth_in_its_own_frame(plaza2, tmp_path):
    from slamkit.experiments.single import evaluation_record, trajectory_figure
    from slamkit.filtering.dead_reckoning import dead_reckoning

    log = plaza2.replace(truth=None)
    est = dead_reckoning(log)
    assert evaluation_record(est, log) is None
    path = trajectory_figure(est, log, None, tmp_path / "t.png")
    assert path.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "no-such-method", "--dataset", "plaza1"], "unknown method 'no-such-method'"),
        (["run", "dead-reckoning", "--dataset", "nowhere"], "unknown dataset 'nowhere'"),
        (
            ["run", "dead-reckoning", "--dataset", "plaza1", "--set", "bogus=1"],
            "has no option bogus",
        ),
        (["run", "dead-reckoning", "--dataset", "plaza1", "--set", "novalue"], "expects key=value"),
        (["convert", "cmu", "/no/such/file.mat", "-o", "x.npz"], "no such file"),
    ],
)
def test_user_errors_exit_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("slamkit: error: ") and message in err and len(err.strip().splitlines()) == 1
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "fastslam2", "--dataset", "sim-floor", "--particles", "0"], "particles must be"),
        (["noise-fit", "--dataset", "plaza2", "--probes", "0"], "probes must be at least 1, got 0"),
        (["noise-fit", "--dataset", "sim-floor", "--max-iterations", "0"], "max_iterations must"),
    ],
)
def test_bad_counts_exit_2_with_one_line(argv, message, capsys):
    """No particle, no probe or no iteration gave a wrong message or an IndexError (bad seeds:
    tests/test_validation.py)."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("slamkit: error: ") and message in err[0]


def test_run_writes_metrics_with_every_field_valued_or_explained(tmp_path, capsys):
    out = tmp_path / "dr1"
    assert main(["run", "dead-reckoning", "--dataset", "plaza1", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    names = [
        "ate_mean",
        "ate_rmse",
        "ate_p90",
        "ate_abs_mean",
        "rel_trans_mean",
        "rel_trans_p90",
        "rel_rot_mean",
        "rel_rot_p90",
        "map_mean",
        "nees_mean",
        "anees",
        "ci_mean",
        "runtime_s",
    ]
    for name in names:
        assert metrics[name] is not None or name in metrics["reasons"], name
    assert metrics["map_mean"] is None  # dead reckoning makes no map, and says so
    assert "no landmarks" in metrics["reasons"]["map_mean"]
    assert metrics["ate_mean"] < metrics["ate_abs_mean"]  # alignment can only help
    assert "map_mean: - (the estimate has no landmarks)" in capsys.readouterr().out


def test_evaluate_a_saved_estimate(tmp_path, capsys):
    out = tmp_path / "dr2"
    main(["run", "dead-reckoning", "--dataset", "plaza2", "--out", str(out)])
    saved = json.loads((out / "metrics.json").read_text())
    capsys.readouterr()
    target = tmp_path / "again.json"
    assert (
        main(["evaluate", str(out / "estimate.npz"), "--dataset", "plaza2", "--out", str(target)])
        == 0
    )
    assert json.loads(target.read_text())["ate_mean"] == saved["ate_mean"]
    main(
        [
            "evaluate",
            str(out / "estimate.npz"),
            "--dataset",
            "plaza2",
            "--alignment",
            "none",
            "--out",
            str(target),
        ]
    )
    assert json.loads(target.read_text())["ate_mean"] == saved["ate_abs_mean"]


def test_show_prints_the_summary_and_writes_a_png(tmp_path, capsys):
    png = tmp_path / "plaza2.png"
    assert main(["show", "plaza2", "--out", str(png)]) == 0
    out = capsys.readouterr().out
    assert "poses: 4091" in out and "measurements: 1816" in out
    assert "meta.truth_heading_correction: 3.14159" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    # --dataset, as run and compare take it, names the same dataset
    assert main(["show", "--dataset", "plaza2", "--out", str(tmp_path / "b.png")]) == 0
    assert "poses: 4091" in capsys.readouterr().out
    assert main(["show", "plaza2", "--dataset", "plaza1"]) == 2
    assert "two datasets named" in capsys.readouterr().err
    assert main(["show"]) == 2
    assert "name a dataset" in capsys.readouterr().err


def test_hfslam_ablation_flags_reach_the_config(tmp_path):
    from slamkit.types import load_estimate

    out = tmp_path / "hf"
    argv = [
        "run",
        "hfslam",
        "--dataset",
        "sim-pythonrobotics",
        "--particles",
        "5",
        "--no-ifls",
        "--no-cso",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    params = load_estimate(out / "estimate.npz").params
    assert params["ifls"] is False and params["cso"] is False and params["particles"] == 5


# ------------------------------------------------------------------ noise-fit


def test_noise_fit_prints_and_writes_what_fit_noise_scales_finds(tmp_path, capsys):
    """The subcommand is fit_noise_scales on the loaded dataset (same scales, same solves)."""
    from slamkit.datasets import load
    from slamkit.smoothing import SamConfig
    from slamkit.smoothing.noise_fit import fit_noise_scales

    out = tmp_path / "fit.json"
    argv = [
        "noise-fit",
        "--dataset",
        "sim-floor",
        "--seed",
        "3",
        "--set",
        "control_scale=2",
        "--max-iterations",
        "3",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    record = json.loads(out.read_text())
    cfg = SamConfig(covariances="none", control_scale=2.0)
    log = load("sim-floor", seed=3)
    direct = fit_noise_scales(log, cfg, rng=np.random.default_rng(3), max_iterations=3)
    assert record["control_scale"] == pytest.approx(direct.control_scale, rel=1e-9)
    assert record["meas_scale"] == pytest.approx(direct.meas_scale, rel=1e-9)
    assert len(record["steps"]) == len(direct.steps) and record["converged"] == direct.converged
    assert record["steps"][0]["control_scale"] == 2.0  # the --set start reached the fit
    assert f"control_scale={direct.control_scale:.4g}" in text
    assert len([ln for ln in text.splitlines() if ln[:1].isdigit()]) == len(direct.steps)


def test_noise_fit_fits_and_prints_the_pass_offsets(tmp_path, capsys):
    """With ``--set pass_offset_sigma`` the fit has the pass group; the σ it prints is the fit's
    and the ``use:`` line carries it with the gap."""
    from slamkit.smoothing import SamConfig
    from slamkit.smoothing.noise_fit import fit_noise_scales
    from tests.helpers.worlds import GAP, pass_world

    log = pass_world(np.random.default_rng(7), laps=6, sigma_p=0.3)
    path = log.save(tmp_path / "passes.npz")  # a Log file is a dataset
    argv = [
        "noise-fit",
        "--dataset",
        str(path),
        "--seed",
        "2",
        "--set",
        "pass_offset_sigma=0.1",
        "--set",
        f"pass_gap={GAP}",
        "--max-iterations",
        "4",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    cfg = SamConfig(covariances="none", pass_offset_sigma=0.1, pass_gap=GAP)
    direct = fit_noise_scales(log, cfg, rng=np.random.default_rng(2), max_iterations=4)
    assert f"pass_offset_sigma={direct.pass_offset_sigma:.4g} m" in text
    assert f"--set pass_offset_sigma={direct.pass_offset_sigma:.4g} --set pass_gap={GAP:g}" in text
    assert "r_pass" in text.splitlines()[1]


def test_noise_fit_prints_the_descriptor_sigma_its_ids_say(tmp_path, capsys):
    """On a Log with descriptors the subcommand also prints (and writes) the pooled
    within-landmark SD on its ids, ``descriptor_scatter``'s value, as the option to pass."""
    import dataclasses

    from slamkit.association import descriptor_scatter
    from slamkit.datasets import load

    log = load("sim-floor", seed=3)
    m = log.measurements
    rng = np.random.default_rng(0)
    d = rng.uniform(0.1, 1.0, m.landmark_id.max() + 1)[m.landmark_id] + rng.normal(0, 0.05, len(m))
    log = log.replace(measurements=dataclasses.replace(m, descriptor=d))
    path = log.save(tmp_path / "described.npz")
    out = tmp_path / "fit.json"
    assert (
        main(["noise-fit", "--dataset", str(path), "--max-iterations", "2", "--out", str(out)]) == 0
    )
    sigma, dof = descriptor_scatter(m.landmark_id, d)
    text = capsys.readouterr().out
    assert f"--set assoc_descriptor_sigma={sigma:.4g}" in text and f"({dof} dof)" in text
    assert json.loads(out.read_text())["descriptor_sigma"] == pytest.approx(sigma)


def test_noise_fit_rejects_ids_of_another_run_and_data_without_ids(tmp_path, capsys):
    from slamkit.datasets import load

    plaza2 = load("plaza2")
    n, k = len(plaza2.measurements), plaza2.num_poses

    def est(ids, k):
        return Estimate(
            np.arange(k, dtype=float), np.zeros((k, 3)), "isam2", params={"association_ids": ids}
        )

    short, poses, none = tmp_path / "short.npz", tmp_path / "poses.npz", tmp_path / "none.npz"
    est([0, 1, 2], k).save(short)
    est([0] * n, 2).save(poses)
    est([-2] * n, k).save(none)
    for path, message in [
        (short, "3 per-row ids and"),
        (poses, f"and 2 poses for {n}"),
        (none, "has no landmark ids"),
    ]:
        assert main(["noise-fit", "--dataset", "plaza2", "--ids", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("slamkit: error: ") and message in err


def test_noise_fit_starts_from_the_estimate_whose_ids_it_fits_on(tmp_path, capsys):
    """Equivalence: ``--ids`` is ``fit_noise_scales(start=that estimate)`` on its ids, on the
    graph the dataset's settings give its smoothers (as ``run`` does; not its association
    settings, and ``--set`` wins): the same scales and the same first solve. With one LM
    iteration per solve the start shows: from the front end's estimate the first solve is at
    the minimum, from dead reckoning it is above it (on Victoria dead reckoning never gets
    there: the batch solve stops 364× above)."""
    from slamkit.association import hide_associations
    from slamkit.datasets import load
    from slamkit.smoothing import Isam2Config, SamConfig, isam2
    from slamkit.smoothing.frontend import associations, with_associations
    from slamkit.smoothing.noise_fit import fit_noise_scales

    hidden = hide_associations(load("sim-floor", seed=3))
    graph = {"decimation": "measurements", "decimate_every": 5, "odometry_floor_sigma": 1e-3}
    defaults = {**graph, "decimate_every": 9, "assoc_prune": False}  # --set decimate_every=5 wins
    hidden = hidden.replace(meta={**hidden.meta, "method_defaults": defaults})
    front = isam2(hidden, Isam2Config(association="nn", covariances="none"))
    path = tmp_path / "front.npz"
    front.save(path)
    dataset = hidden.save(tmp_path / "hidden.npz")
    out = tmp_path / "fit.json"
    argv = [
        "noise-fit",
        "--dataset",
        str(dataset),
        "--ids",
        str(path),
        "--max-iterations",
        "2",
        "--set",
        "max_iterations=1",
        "--set",
        "decimate_every=5",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "the dataset's settings decimation=measurements, odometry_floor_sigma=0.001 " in text
    assert f"from the estimate of {path}" in text
    record = json.loads(out.read_text())
    log = with_associations(hidden, associations(front))
    cfg = SamConfig(covariances="none", max_iterations=1, **graph)
    fits = {
        start is None: fit_noise_scales(
            log, cfg, rng=np.random.default_rng(0), max_iterations=2, start=start
        )
        for start in (front, None)
    }
    direct = fits[False]
    assert record["control_scale"] == pytest.approx(direct.control_scale, rel=1e-9)
    assert record["meas_scale"] == pytest.approx(direct.meas_scale, rel=1e-9)
    chi2 = {start: sum(f.steps[0].chi2.values()) for start, f in fits.items()}
    assert sum(record["steps"][0]["chi2"].values()) == pytest.approx(chi2[False], rel=1e-12)
    assert chi2[True] > 1.01 * chi2[False]  # from dead reckoning: still above the minimum


# ------------------------------------------------------------------ data without landmark ids


def test_every_method_with_an_association_option_says_what_to_use_without_ids():
    import dataclasses
    import typing

    from slamkit.experiments.methods import list_methods

    for m in list_methods():
        hints = typing.get_type_hints(m.config_type)
        fields = {f.name for f in dataclasses.fields(m.config_type)}
        if "association" in fields:
            assert m.unknown_association in typing.get_args(hints["association"]), m.name
            assert m.unknown_association != "known", m.name
        else:
            assert m.unknown_association is None, m.name


def test_unknown_association_is_filled_in_only_where_ids_are_missing_and_unset():
    from slamkit.association import hide_associations
    from slamkit.datasets import load
    from slamkit.experiments.methods import unknown_association_options

    log = load("sim-floor", seed=1)
    methods = ["dead-reckoning", "ekf", "fastslam2", "isam2"]
    user = {"ekf": {"association": "jcbb"}, "isam2": {"decimate_every": "5"}}
    assert unknown_association_options(log, methods, user) == (user, {})  # ids known: as given
    site = {"assoc_prune": "true", "assoc_max_range": 30.0, "assoc_fov": 1.5}
    with_site = log.replace(meta={**log.meta, "method_defaults": site})
    known, chosen = unknown_association_options(with_site, methods, user)
    assert chosen == {}  # ids known: no association is chosen, the user's stays
    assert known["ekf"] == {"association": "jcbb", **site}  # the dataset's settings with ids too
    out, chosen = unknown_association_options(hide_associations(log), methods, user)
    assert chosen == {"fastslam2": "ml", "isam2": "nn"}  # the user's jcbb stays
    assert out["ekf"]["association"] == "jcbb" and out["fastslam2"]["association"] == "ml"
    assert out["isam2"]["decimate_every"] == "5" and out["isam2"]["association"] == "nn"
    one = log.replace(meta={**log.meta, "method_defaults": {"ekf.gate": 0.99, "assoc_fov": 1.0}})
    assert unknown_association_options(one, methods, {})[0] == {
        "ekf": {"gate": 0.99, "assoc_fov": 1.0},  # METHOD.KEY for that method alone
        "fastslam2": {"assoc_fov": 1.0},  # a bare KEY for every method that has the option
    }
    out, chosen = unknown_association_options(hide_associations(log), methods, user)
    assert chosen == {"fastslam2": "ml", "isam2": "nn"}  # the user's jcbb stays
    assert out == {
        "ekf": {"association": "jcbb"},
        "fastslam2": {"association": "ml"},
        "isam2": {"decimate_every": "5", "association": "nn"},
    }


def test_a_datasets_association_settings_go_to_the_methods_that_have_them():
    """``meta["method_defaults"]`` (Victoria's sensor span, half plane, no pruning): given
    to each method with the option, never over the caller's value, with ids known too (but
    then no association is chosen); ``METHOD.KEY`` to that method alone."""
    from slamkit.association import hide_associations
    from slamkit.datasets import load
    from slamkit.experiments.methods import describe_associations, unknown_association_options

    log = load("sim-floor", seed=1)
    given = {"assoc_max_range": 30.0, "assoc_fov": 1.5, "assoc_prune": False}
    log = log.replace(meta={**log.meta, "method_defaults": given})
    methods = ["dead-reckoning", "ekf", "isam2"]
    user = {"ekf": {"assoc_prune": "true"}}
    known, chosen = unknown_association_options(log, methods, user)
    assert chosen == {} and "association" not in known["ekf"]
    assert known["ekf"] == {"assoc_prune": "true", "assoc_max_range": 30.0, "assoc_fov": 1.5}
    one = log.replace(meta={**log.meta, "method_defaults": {"ekf.gate": 0.99, "assoc_fov": 1.0}})
    assert unknown_association_options(one, methods, {})[0] == {
        "ekf": {"gate": 0.99, "assoc_fov": 1.0}
    }
    hidden = hide_associations(log)
    out, chosen = unknown_association_options(hidden, methods, user)
    assert out == {
        "ekf": {
            "assoc_prune": "true",
            "association": "nn",
            "assoc_max_range": 30.0,
            "assoc_fov": 1.5,
        },
        "isam2": {"association": "nn", "assoc_max_range": 30.0, "assoc_prune": False},
    }  # (iSAM2 takes its field of view from the data: no assoc_fov)
    line = describe_associations(hidden, chosen)
    assert "assoc_max_range=30, assoc_fov=1.5, assoc_prune=False" in line
    # with what was asked and what was filled in, only the settings some method took
    mine = {"ekf": {"assoc_fov": "1"}, "isam2": {"assoc_max_range": "none"}}
    out, chosen = unknown_association_options(hidden, methods, mine)
    line = describe_associations(hidden, chosen, mine, out)
    assert "assoc_max_range=30" in line and "assoc_prune=False" in line  # the EKF took them
    assert "assoc_fov" not in line
    mine = {
        m: {"assoc_max_range": "none", "assoc_fov": "1", "assoc_prune": "true"} for m in methods
    }
    out, chosen = unknown_association_options(hidden, methods, mine)
    line = describe_associations(hidden, chosen, mine, out)
    assert "settings" not in line and "association nn for ekf, isam2" in line


def test_victoria_logs_carry_the_settings_for_their_methods(shared_data):
    import dataclasses

    from slamkit.datasets import load
    from slamkit.datasets.vehicle_log import SMOOTHER_DEFAULTS
    from slamkit.datasets.victoria import METHOD_DEFAULTS
    from slamkit.experiments.methods import smoother_graph_options
    from slamkit.smoothing import Isam2Config, SamConfig

    log = load("victoria-park", data_dir=shared_data)
    assert log.meta["method_defaults"] == METHOD_DEFAULTS
    assert smoother_graph_options(log) == SMOOTHER_DEFAULTS  # what noise-fit --ids takes
    assert METHOD_DEFAULTS["assoc_max_range"] == 30.0  # the Hf SLAM paper §4's sensor span
    left = {Isam2Config: {"assoc_fov"}, SamConfig: {"assoc_fov"}}
    for config, not_taken in left.items():  # the smoothers take every setting but these
        fields = {f.name for f in dataclasses.fields(config)}
        assert set(METHOD_DEFAULTS) - fields == not_taken, config


def test_compare_on_victoria_runs_each_method_with_an_association_it_can_use(
    shared_data, tmp_path, capsys
):
    out = tmp_path / "cmp"
    argv = [
        "compare",
        "--dataset",
        "victoria-park",
        "--data-dir",
        str(shared_data),
        "--methods",
        "ekf,isam2",
        "--steps",
        "300",
        "--workers",
        "1",
        "--no-figures",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "association nn for ekf, isam2" in text
    methods = json.loads((out / "summary.json").read_text())["methods"]
    for name in ("ekf", "isam2"):
        assert methods[name]["ok"] == 1 and methods[name]["failed"] == 0, methods[name]["errors"]
        assert methods[name]["config"]["association"] == "nn"
        assert methods[name]["config"]["assoc_max_range"] == 30.0  # Victoria's own settings
        assert methods[name]["config"]["assoc_prune"] is False
    assert methods["isam2"]["config"]["decimation"] == "measurements"  # the smoothers' graph
    assert "decimation" not in methods["ekf"]["config"]


def test_compare_on_the_carpark_scores_every_map_against_the_surveyed_beacons(
    shared_data, tmp_path, capsys
):
    """The whole Car Park through ``compare`` at its own settings: no pruning counter and the
    smoothers' graph reach the methods, every map is scored against the 15 surveyed beacons
    (paired by distance: the rows have no true ids), the smoothers beat dead reckoning, and the
    EKF, which draws nothing on bearing-range data, runs once."""
    from slamkit.datasets.carpark import METHOD_DEFAULTS

    out = tmp_path / "cmp"
    argv = [
        "compare",
        "--dataset",
        "carpark",
        "--data-dir",
        str(shared_data),
        "--methods",
        "dead-reckoning,ekf,isam2,sam",
        "--runs",
        "2",
        "--workers",
        "1",
        "--no-figures",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "run once: dead-reckoning, ekf, isam2, sam" in text
    assert "map_mean of ekf, isam2, sam: landmarks paired with the true ones by distance" in text
    assert METHOD_DEFAULTS["assoc_prune"] is False
    methods = json.loads((out / "summary.json").read_text())["methods"]
    for name in ("ekf", "isam2", "sam"):
        m = methods[name]
        assert m["ok"] == 1 and m["failed"] == 0, m["errors"]
        assert m["config"]["assoc_prune"] is False
    assert methods["isam2"]["config"]["decimation"] == "measurements"
    assert methods["sam"]["config"]["initial"] == "front_end"  # SAM's own start here
    rows = {r["method"]: r for r in csv.DictReader((out / "results.csv").open())}
    for name in ("ekf", "isam2", "sam"):
        r = rows[name]
        assert r["map_matching"] == "distance" and int(r["map_n"]) == 15, r
        assert float(r["map_mean"]) < 1.0  # beacons found where they were surveyed
        assert float(r["ate_rmse"]) < float(rows["dead-reckoning"]["ate_rmse"])


def test_smoothers_refuse_known_association_on_a_log_without_ids():
    from slamkit.association import hide_associations
    from slamkit.datasets import load
    from slamkit.errors import EstimatorError
    from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam

    log = hide_associations(load("sim-floor", seed=1))
    for run in (lambda: sam(log, SamConfig()), lambda: isam2(log, Isam2Config())):
        with pytest.raises(EstimatorError, match="none of its .* measurements has a landmark id"):
            run()


def test_run_of_an_estimate_that_says_it_failed_keeps_it_but_scores_nothing(tmp_path, capsys):
    import contextlib
    import dataclasses

    from slamkit.experiments.methods import MethodInfo, register_method
    from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

    def stops_early(log, rng, cfg):
        est = dead_reckoning(log, cfg)
        return dataclasses.replace(est, params={**est.params, "failure": "injected at pose 3"})

    with contextlib.suppress(ValueError):
        register_method(
            MethodInfo(
                "test-cli-stops-early", "baseline", "fails", DeadReckoningConfig, stops_early
            )
        )
    out = tmp_path / "run"
    assert main(["run", "test-cli-stops-early", "--dataset", "plaza2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "test-cli-stops-early failed: injected at pose 3" in err and "not scored" in err
    assert (out / "estimate.npz").exists() and (out / "config.json").exists()
    assert not (out / "metrics.json").exists()
