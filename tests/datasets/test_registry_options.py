"""Dataset loader options: the registry checks them against what a dataset declares, the command
line passes them (``--dataset-option KEY=VALUE``), and a compare sweep records them so a resume
with other options is refused."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from slamkit.cli import main
from slamkit.datasets import load
from slamkit.datasets.registry import _REGISTRY, DatasetInfo, parse_options, register
from slamkit.errors import DatasetError
from slamkit.experiments.runner import head
from slamkit.types import Log


def _loader(data_dir: Path | None, seed: int | None, **options: str) -> Log:
    log = load("sim-floor", seed=seed)
    return head(log, int(options["steps"])) if "steps" in options else log


@pytest.fixture
def opts_dataset():
    info = register(
        DatasetInfo(
            name="test-options",
            kind="simulated",
            description="sim-floor, optionally cut",
            size="-",
            source="test",
            loader=_loader,
            options={"steps": "keep the first N steps"},
        )
    )
    yield info.name
    _REGISTRY.pop(info.name)


def test_options_reach_the_loader_and_unknown_ones_are_named(opts_dataset: str) -> None:
    assert load(opts_dataset, options={"steps": "25"}).num_steps == 25
    assert load(opts_dataset).num_steps > 25
    with pytest.raises(DatasetError, match=r"no option 'step'; its options: steps"):
        load(opts_dataset, options={"step": "25"})
    with pytest.raises(DatasetError, match="its options: none"):
        load("sim-floor", options={"steps": "25"})


def test_parse_options() -> None:
    assert parse_options(["a=1", " b = x ", "a=2", "c="]) == {"a": "2", "b": "x", "c": ""}
    assert parse_options(None) == {}
    for bad in ("novalue", "=3"):
        with pytest.raises(DatasetError, match="KEY=VALUE"):
            parse_options([bad])


def _summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "summary.json").read_text())


def test_compare_records_the_options_and_refuses_a_resume_with_others(
    opts_dataset: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp"
    argv = [
        "compare",
        "--dataset",
        opts_dataset,
        "--dataset-option",
        "steps=30",
        "--methods",
        "dead-reckoning",
        "--workers",
        "1",
        "--out",
        str(out),
        "--no-progress",
        "--no-figures",
    ]
    assert main(argv) == 0
    assert _summary(out)["dataset_options"] == {"steps": "30"}
    assert json.loads((out / "sweep.json").read_text())["dataset_options"] == {"steps": "30"}
    capsys.readouterr()
    assert main([*argv[:4], "steps=40", *argv[5:]]) == 2
    err = capsys.readouterr().err
    assert "dataset_options={'steps': '30'}" in err and "'40'" in err
    assert main(argv) == 0  # the same options resume
    assert "0 run(s) executed, 1 already" in capsys.readouterr().out


def test_run_writes_the_options_into_its_config(
    opts_dataset: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    argv = [
        "run",
        "dead-reckoning",
        "--dataset",
        opts_dataset,
        "--dataset-option",
        "steps=12",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["dataset_options"] == {"steps": "12"}
    assert "13 poses" in capsys.readouterr().out
    assert main([*argv[:5], "nope=1", "--out", str(out)]) == 2
    assert "no option 'nope'" in capsys.readouterr().err


def test_run_compare_in_python_fills_in_the_association_as_the_command_does(
    tmp_path: Path,
) -> None:
    """A Log whose rows carry no landmark id: ``run_compare`` gives a method with no
    ``association`` its unknown-association default (the EKF's ``nn``), records it in the
    manifest, and the run is scored, not refused; an explicit choice is kept."""
    from slamkit.association import hide_associations
    from slamkit.experiments.compare import CompareConfig, run_compare

    def hidden(data_dir: Path | None, seed: int | None, **options: str) -> Log:
        return hide_associations(head(load("sim-floor", seed=seed), 60))

    info = register(
        DatasetInfo(
            name="test-hidden-ids",
            kind="simulated",
            description="sim-floor, ids hidden",
            size="-",
            source="test",
            loader=hidden,
        )
    )
    try:
        res = run_compare(
            CompareConfig(dataset=info.name, methods=("ekf",), runs=1, seed=0, figures=False),
            tmp_path / "a",
        )
        assert res.summary["methods"]["ekf"]["ok"] == 1
        manifest = json.loads((tmp_path / "a" / "sweep.json").read_text())
        assert manifest["options"]["ekf"] == {"association": "nn"}
        cfg = CompareConfig(
            dataset=info.name,
            methods=("ekf",),
            runs=1,
            seed=0,
            figures=False,
            options={"ekf": {"association": "jcbb"}},
        )
        run_compare(cfg, tmp_path / "b")
        manifest = json.loads((tmp_path / "b" / "sweep.json").read_text())
        assert manifest["options"]["ekf"] == {"association": "jcbb"}
    finally:
        _REGISTRY.pop(info.name)


def test_the_acfr_logs_take_their_noise_as_options(shared_data: Path) -> None:
    """The Car Park's and Victoria's stated noise (hand-chosen in the loaders) can be given, e.g.
    the σ a truth-free noise fit finds; a malformed value names the option and is refused."""
    import numpy as np

    base = load("carpark", data_dir=shared_data)
    log = load(
        "carpark",
        data_dir=shared_data,
        options={"meas_sigmas": "0.04, 0.002", "control_sigmas": "0.6,0.06"},
    )
    np.testing.assert_allclose(log.R(0), np.diag([0.04**2, 0.002**2]))
    np.testing.assert_allclose(log.Q(0), np.diag([0.6**2, 0.06**2]))
    assert log.meta["meas_sigmas"] == [0.04, 0.002]
    np.testing.assert_array_equal(log.measurements.range, base.measurements.range)
    for bad in ("0.04", "0.04,0,1", "0.04,-1", "a,b", "0.04,nan"):
        with pytest.raises(DatasetError, match="meas_sigmas"):
            load("carpark", data_dir=shared_data, options={"meas_sigmas": bad})
    with pytest.raises(DatasetError, match="control_sigmas"):
        load("victoria-park", data_dir=shared_data, options={"control_sigmas": "1"})
