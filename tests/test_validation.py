"""Option bounds (slamkit.validation): bad values are refused when a config is made; seeds and
memory are checked before a run allocates or stores anything."""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np
import pytest

from slamkit.cli import main
from slamkit.errors import EstimatorError, SlamkitError
from slamkit.experiments.methods import get_method, list_methods, make_config
from slamkit.validation import (
    SEED_MAX,
    SIGMA_MAX,
    SIGMA_MIN,
    check_bounds,
    check_memory,
    check_seed,
    check_value,
    declared_bounds,
)

SIGMA = "must be in [1e-150, 1e150]"


@pytest.mark.parametrize(
    ("method", "options", "message"),
    [
        ("ekf", {"gate": -1.0}, "gate must be in (0, 1), got -1.0"),
        ("ekf", {"gate": 1.0}, "gate must be in (0, 1)"),
        ("ekf", {"beacon_particles": 0}, "beacon_particles must be an integer ≥ 1, got 0"),
        ("ekf", {"range_sigma": -1.0}, f"range_sigma {SIGMA}"),
        ("ekf", {"control_sigmas": (0.1, -0.1, 0.01)}, f"control_sigmas {SIGMA}"),
        ("fastslam2", {"particles": 0}, "particles must be an integer ≥ 1, got 0"),
        ("fastslam1", {"resample_threshold": 1.5}, "resample_threshold must be in [0, 1]"),
        ("fastslam1", {"bearing_sigma": 1e308}, f"bearing_sigma {SIGMA}"),
        ("fastslam1", {"range_sigma": 1e-200}, f"range_sigma {SIGMA}"),
        ("fastslam1", {"control_floor_sigmas": (0.0, -1e-3)}, "must be 0 or in [1e-150, 1e150]"),
        ("fastslam2", {"assoc_fov": float("nan")}, "assoc_fov is NaN"),
        ("fastslam2", {"range_sigma": float("inf")}, "range_sigma must be finite, got inf"),
        ("fastslam2", {"beacon_alpha": 0.0}, "beacon_alpha must be in (0, 1)"),
        ("fastslam2", {"control_bias_sigmas": (0.1, -0.1)}, "control_bias_sigmas must be 0 or"),
        ("ufastslam", {"iterations": 0}, "iterations must be an integer ≥ 1"),
        ("ufastslam", {"beacon_jitter": -0.5}, "beacon_jitter must be ≥ 0"),
        ("ufastslam", {"alpha": 2.0}, "alpha must be in (0, 1]"),
        ("ufastslam", {"control_sigmas": (0.1, float("nan"))}, "control_sigmas is NaN"),
        ("hfslam", {"cso_pa": 2.0}, "cso_pa must be in [0, 1]"),
        ("hfslam", {"ifls_window": 0}, "ifls_window must be an integer ≥ 1"),
        ("iufastslam", {"meas_cov_scale": 0.0}, f"meas_cov_scale {SIGMA}"),
        ("ro-fastslam", {"range_scale": -1.07}, f"range_scale {SIGMA}"),
        ("ro-fastslam", {"beacon_points": 2.5}, "beacon_points must be an integer"),
        ("ro-fastslam", {"heading_bias_walk": -1e-5}, "heading_bias_walk must be 0 or"),
        ("isam2", {"relinearize_skip": 0}, "relinearize_skip must be an integer ≥ 1"),
        ("isam2", {"decimate_every": -3}, "decimate_every must be an integer ≥ 1"),
        ("isam2", {"pass_offset_sigma": -0.5}, "pass_offset_sigma must be 0 or"),
        ("sam", {"max_iterations": 0}, "max_iterations must be an integer ≥ 1"),
        ("sam", {"bias_prior_sigma": 0.0}, f"bias_prior_sigma {SIGMA}"),
        ("sam", {"meas_scale": 1e200}, f"meas_scale {SIGMA}"),
        ("sam", {"control_sigmas": (0.01, 0.01, -0.001)}, f"control_sigmas {SIGMA}"),
        ("hmm", {"n_states": 0}, "n_states must be an integer ≥ 1"),
        ("hmm", {"training_seed": 2**64}, "training_seed must be an integer in [0, 2⁶³ − 1]"),
    ],
)
def test_an_option_outside_its_bound_is_refused(method, options, message):
    info = get_method(method)
    with pytest.raises(EstimatorError, match="must be|is NaN") as exc:
        dataclasses.replace(make_config(info, {}), **options)
    assert message in str(exc.value)


#: numeric options declared free, with the reason; every other numeric option of every
#: registered method's config must declare a bound
FREE = {
    "range_bias_mean": "a prior mean [m] of a range bias: any sign",
    "bias_prior_mean": "a prior mean of a range bias or scale error: any sign",
    "heading_rate_bias": "a heading drift [rad/s]: any sign",
    "heading_bias_grid": "candidate heading drifts [rad/s]: any sign (SamConfig wants ≥ 3)",
    "beta": "the scaled UT's β (prior knowledge of the distribution): any finite value",
    "kappa": "the scaled UT's κ: n + λ > 0 depends on the dimension, checked by sigma_weights",
    "ifls_bounds": "(lo, hi) with 0 ≤ lo ≤ 1 ≤ hi, checked by HfSLAMConfig itself",
}


def _is_numeric(annotation: object) -> bool:
    """An int, float or tuple-of-numbers option (optional or not), bool excluded."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)] or [annotation]
    for a in args:
        if a in (int, float):
            return True
        if typing.get_origin(a) is tuple:
            return all(x in (int, float, Ellipsis) for x in typing.get_args(a))
    return False


#: the methods slamkit ships (other test modules register toy methods of their own)
SHIPPED = [m.name for m in list_methods() if m.run.__module__.startswith("slamkit.")]


@pytest.mark.parametrize("name", SHIPPED)
def test_every_numeric_option_of_every_method_has_a_bound_or_a_reason(name):
    """Every σ, scale, count, probability ... of a registered method's config is checked when the
    config is made; the few free ones (means, biases, the UT's β and κ) are listed with why."""
    config = get_method(name).config_type
    hints = typing.get_type_hints(config)
    bounds = declared_bounds(config)
    unbounded = [
        f.name
        for f in dataclasses.fields(config)
        if _is_numeric(hints[f.name]) and f.name not in bounds and f.name not in FREE
    ]
    assert not unbounded, f"{name}: no bound declared for {', '.join(unbounded)}"
    assert not set(FREE) & set(bounds), "an option listed free declares a bound"


@pytest.mark.parametrize("name", [m for m in SHIPPED if m != "dead-reckoning"])
def test_an_infinite_value_of_any_float_option_is_refused(name):
    """Free options too: no config takes ±inf (e.g. ``kappa=inf`` or ``range_bias_mean=-inf``)."""
    config = get_method(name).config_type
    hints = typing.get_type_hints(config)
    floats = [f.name for f in dataclasses.fields(config) if hints[f.name] in (float, float | None)]
    assert floats
    for option in floats:
        with pytest.raises(EstimatorError, match=f"{option} must be"):
            config(**{option: -math.inf})


def test_the_sigma_bound_keeps_the_square_and_its_inverse_finite():
    """Closed form: σ at either end of the bound squares to a finite, non-zero variance whose
    inverse is finite; the squares just outside overflow (1e308) or underflow (1e-200) to what
    a run cannot use."""
    for s in (SIGMA_MIN, SIGMA_MAX):
        assert check_value(s, "sigma") is None
        assert math.isfinite(s * s) and s * s > 0 and math.isfinite(1 / (s * s))
    assert math.isinf(1e308 * 1e308) and 1e-200 * 1e-200 == 0.0
    assert check_value(1e308, "sigma") and check_value(1e-200, "sigma")
    assert check_value(0.0, "sigma0") is None and check_value(0.0, "sigma")
    assert check_value((0.1, 0.2), "sigma") is None and check_value((0.1, 0.0), "sigma")


def test_every_default_config_and_numpy_integers_pass():
    for info in list_methods():
        cfg = make_config(info, {})
        if dataclasses.is_dataclass(cfg) and hasattr(cfg, "particles"):
            dataclasses.replace(cfg, particles=np.int64(7))  # a sweep's counts are numpy ints


def test_unset_options_and_booleans_are_not_counts():
    @dataclasses.dataclass
    class Opts:
        n: int | None = None
        flag: bool = True
        x: float = 1.0
        xs: tuple[float, ...] = (1.0, 2.0)

    check_bounds(Opts(), {"n": "count", "x": "positive", "xs": "sigma"})
    with pytest.raises(EstimatorError, match="flag must be an integer"):
        check_bounds(Opts(), {"flag": "count"})
    with pytest.raises(EstimatorError, match="x must be > 0, got -2.0"):
        check_bounds(Opts(x=-2.0), {"x": "positive"})
    with pytest.raises(EstimatorError, match="xs is NaN"):
        check_bounds(Opts(xs=(1.0, math.nan)), {})


def test_the_command_line_says_which_option(capsys):
    assert main(["run", "ekf", "--dataset", "plaza2", "--set", "gate=-1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("slamkit: error: EKFConfig: gate must be in (0, 1), got -1.0")


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["bearing_sigma=1e308"], "FastSLAM1Config: bearing_sigma must be in [1e-150, 1e150]"),
        (["range_sigma=inf"], "FastSLAM1Config: range_sigma must be finite, got inf"),
        (["control_sigmas=-0.5,0.05"], "FastSLAM1Config: control_sigmas must be in"),
    ],
)
def test_a_sigma_the_run_cannot_square_is_one_line_before_the_run(capsys, tmp_path, sets, message):
    argv = ["run", "fastslam1", "--dataset", "sim-floor", "--out", str(tmp_path / "o")]
    assert main([*argv, *(a for s in sets for a in ("--set", s))]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"slamkit: error: {message}")
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------------
# seeds


def test_a_seed_is_an_integer_an_estimate_can_store():
    """Equivalence with what the Estimate stores: 2⁶³ − 1 fits an int64, 2⁶³ does not."""
    assert int(np.array(SEED_MAX, dtype=np.int64)) == SEED_MAX
    with pytest.raises(OverflowError):
        np.array(SEED_MAX + 1, dtype=np.int64)
    check_seed(SEED_MAX, "x")
    check_seed(None, "x")
    for bad in (SEED_MAX + 1, 10**400, -1, 1.5, True):
        with pytest.raises(SlamkitError, match="x: seed must be an integer in"):
            check_seed(bad, "x")  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", ["99999999999999999999999", "-3", "1e3"])
@pytest.mark.parametrize(
    "command",
    [
        ["run", "ekf", "--dataset", "plaza2"],
        ["compare", "--dataset", "plaza2"],
        ["show", "sim-floor"],
        ["datasets", "sim-floor"],
    ],
)
def test_a_seed_out_of_bounds_is_one_line_from_the_command_line(capsys, command, seed):
    """``--seed 99999999999999999999999`` ran and then failed to store the Estimate."""
    with pytest.raises(SystemExit) as exc:
        main([*command, "--seed", seed])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"slamkit {command[0]}: error: argument --seed: ")
    assert "must be an integer in [0, 2⁶³ − 1]" in err[0] or "not an integer" in err[0]


def test_a_seed_out_of_bounds_given_to_the_library_is_refused_before_the_run():
    from slamkit.datasets import load
    from slamkit.errors import DatasetError
    from slamkit.experiments.methods import run_method

    log = load("sim-floor")
    with pytest.raises(SlamkitError, match="method 'dead-reckoning': seed must be an integer"):
        run_method("dead-reckoning", log, seed=2**70)
    with pytest.raises(DatasetError, match="dataset 'sim-floor': seed must be an integer"):
        load("sim-floor", seed=-1)


# --------------------------------------------------------------------------------------------
# memory


def test_a_run_that_cannot_fit_in_memory_is_refused_with_both_figures(monkeypatch):
    import slamkit.validation as v

    monkeypatch.setattr(v, "available_memory", lambda: (2**30, "available"))
    check_memory(2**29, "small")
    with pytest.raises(EstimatorError) as exc:
        check_memory(3 * 2**30, "big", "fewer of them")
    assert str(exc.value) == (
        "big: about 3 GiB of memory, more than the 1 GiB available on this machine (fewer of them)"
    )
    monkeypatch.setattr(v, "available_memory", lambda: None)  # unknown: no check
    check_memory(1e30, "anything")


def test_the_machine_reports_its_available_memory():
    from slamkit.validation import available_memory

    free = available_memory()
    assert free is not None and free[0] > 2**20 and free[1]


@pytest.mark.parametrize(
    ("method", "dataset", "extra", "message"),
    [
        ("fastslam1", "sim-floor", ["--particles", "1000000000"], "FastSLAM with 1000000000"),
        (
            "fastslam2",
            "sim-floor",
            ["--particles", "1000000000", "--association", "ml"],
            "FastSLAM with 1000000000 particles × 16 landmark slots",
        ),
        ("ufastslam", "sim-floor", ["--particles", "1000000000"], "UFastSLAM with 1000000000"),
        ("ro-fastslam", "plaza2", ["--particles", "100000000"], "range-only FastSLAM with"),
        ("ekf", "plaza2", ["--set", "beacon_particles=100000000000"], "EKF-SLAM with a state"),
    ],
)
def test_absurd_sizes_are_refused_before_allocating(
    capsys, tmp_path, method, dataset, extra, message
):
    """The estimate is made before any array of that size exists (the run would otherwise be
    killed by the system as it fills them, or end in a MemoryError traceback)."""
    argv = ["run", method, "--dataset", dataset, "--out", str(tmp_path / "o"), *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"slamkit: error: {message}")
    assert "GiB of memory, more than the" in err[0]


def test_growing_a_particle_map_past_the_memory_is_refused(monkeypatch):
    """With unknown association the map grows by doubling; a doubling that cannot fit stops
    with one line instead of a traceback (or the system's kill)."""
    import slamkit.filtering.common as common
    from slamkit.filtering.fastslam_updates import ParticleSet

    ps = ParticleSet.initial(np.zeros(3), 10, 4)
    assert ps.add_slots(4).mu.shape == (10, 8, 2)
    monkeypatch.setattr(common, "check_memory", _refuse_above(ps.nbytes * 3))
    with pytest.raises(EstimatorError, match="10 particles × 8 landmark slots"):
        ps.add_slots(4)


def _refuse_above(limit: float) -> typing.Callable[..., None]:
    def check(nbytes: float, what: str, hint: str = "") -> None:
        if nbytes > limit:
            raise EstimatorError(f"{what}: {nbytes} > {limit}")

    return check
