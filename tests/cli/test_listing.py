"""``slamkit methods`` and ``slamkit datasets``: one line each within 100 columns; with a NAME,
the method's options or the dataset in full."""

from __future__ import annotations

import dataclasses

import pytest

from slamkit.cli import main
from slamkit.experiments.methods import get_method, list_methods


def _lines(capsys) -> list[str]:
    return capsys.readouterr().out.splitlines()


@pytest.fixture(autouse=True)
def _wide_terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")  # the listing is capped at 100 whatever the terminal


def test_methods_lists_each_method_on_one_line_within_100_columns(capsys):
    assert main(["methods"]) == 0
    lines = _lines(capsys)
    assert all(len(line) <= 100 for line in lines)
    rows = {line.split()[0]: line for line in lines[2:] if line and not line.startswith("`")}
    assert set(rows) == {m.name for m in list_methods()}
    for m in list_methods():
        assert rows[m.name].split()[1] == m.family


@pytest.mark.parametrize("name", ["fastslam1", "sam", "hmm"])
def test_methods_name_prints_each_option_on_its_own_line(name, capsys):
    assert main(["methods", name]) == 0
    lines = _lines(capsys)
    config = get_method(name).config_type
    fields = dataclasses.fields(config)
    header = next(i for i, line in enumerate(lines) if line.startswith("option "))
    body = lines[header + 2 :]
    assert [line.split()[0] for line in body] == [f.name for f in fields]
    particles = next((line for line in body if line.split()[0] == "particles"), None)
    if particles is not None:  # its type, default and bound as the config declares them
        assert " int " in particles and " 100 " in particles and "an integer ≥ 1" in particles


def test_methods_of_an_unknown_name_is_one_line(capsys):
    assert main(["methods", "no-such"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown method 'no-such'" in err[0]


def test_datasets_lists_each_dataset_on_one_line_within_100_columns(capsys):
    from slamkit.datasets import list_datasets

    assert main(["datasets"]) == 0
    lines = _lines(capsys)
    assert all(len(line) <= 100 for line in lines)
    names = [d.name for d in list_datasets()]
    assert [line.split()[0] for line in lines[2 : 2 + len(names)]] == names


def test_datasets_name_gives_size_source_options_and_the_noise_model(shared_data, capsys):
    assert main(["datasets", "carpark", "--data-dir", str(shared_data)]) == 0
    text = capsys.readouterr().out
    assert "size: 5486 poses" in text and "source: shared/data: sydney_carpark" in text
    assert "  control_sigmas  σ of speed [m/s] and steering [rad]" in text
    assert "Q: σ of speed [m/s], steering [rad]" in text
    assert "meta.noise" in text and "hand-chosen defaults, not fitted" in text  # provenance


def test_datasets_name_of_a_simulation_gives_its_true_and_declared_noise(capsys):
    from slamkit.datasets import load

    log = load("sim-pythonrobotics")
    assert main(["datasets", "sim-pythonrobotics"]) == 0
    text = capsys.readouterr().out
    assert f"poses                {log.num_poses}" in text
    assert "meta.filter_control_sigmas" in text and "meta.control_sigmas_true" in text


def test_datasets_name_without_its_files_says_where_it_looked(monkeypatch, tmp_path, capsys):
    monkeypatch.delenv("SLAMKIT_DATA", raising=False)
    assert main(["datasets", "carpark", "--data-dir", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "available: no: dataset 'carpark' needs file" in text and str(tmp_path) in text
    assert "noise model" not in text
