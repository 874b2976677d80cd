"""A Log's and an Estimate's ``.npz`` files, corrupted at random (property-based): reading one
either gives the object back or raises :class:`~slamkit.DatasetError`, never another exception.

Two kinds of damage: to the bytes of the file (flipped bytes, a truncated file: what a broken
copy or a full disk leaves), and to its fields (one removed, or replaced by an array of another
dtype, shape or value: what a hand-edited or foreign file holds)."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slamkit.datasets import load
from slamkit.errors import DatasetError
from slamkit.experiments.methods import run_method
from slamkit.types import load_estimate, load_log, save_estimate, save_log

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """One small Log and an estimate made on it, as the bytes of their files."""
    root = tmp_path_factory.mktemp("npz")
    log = load("sim-pythonrobotics", seed=0)
    est = run_method("fastslam1", log, 0, {"particles": 5})
    return {
        "log": save_log(log, root / "log.npz").read_bytes(),
        "estimate": save_estimate(est, root / "estimate.npz").read_bytes(),
    }


READERS = {"log": load_log, "estimate": load_estimate}


def _read(kind: str, data: bytes, tmp_path: Path) -> None:
    path = tmp_path / f"{kind}.npz"
    path.write_bytes(data)
    try:
        READERS[kind](path)
    except DatasetError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)  # one line naming the file


@pytest.mark.parametrize("kind", ["log", "estimate"])
def test_the_files_read_back(files: dict[str, bytes], kind: str, tmp_path: Path) -> None:
    path = tmp_path / "f.npz"
    path.write_bytes(files[kind])
    READERS[kind](path)  # the fixture's files are valid: damage below is what fails


@pytest.mark.parametrize("kind", ["log", "estimate"])
@SETTINGS
@given(data=st.data())
def test_damaged_bytes_raise_only_dataset_errors(
    files: dict[str, bytes], kind: str, tmp_path: Path, data: st.DataObject
) -> None:
    raw = bytearray(files[kind])
    if data.draw(st.booleans(), label="truncate"):
        raw = raw[: data.draw(st.integers(0, len(raw) - 1), label="length")]
    else:
        for _ in range(data.draw(st.integers(1, 8), label="flips")):
            i = data.draw(st.integers(0, len(raw) - 1), label="at")
            raw[i] = data.draw(st.integers(0, 255).filter(lambda b, i=i: b != raw[i]))
    _read(kind, bytes(raw), tmp_path)


def _fields(data: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(data), allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


REPLACEMENTS = st.sampled_from(
    [
        np.array(np.nan),
        np.array([]),
        np.array("not json {"),
        np.array('{"kind": 3}'),
        np.array([[1.0, 2.0], [3.0, 4.0]]),
        np.array([-1, 2**40], dtype=np.int64),
        np.array([True, False]),
        np.array(["a", "b"]),
        np.full((3, 3, 3), np.inf),
        np.array(1e308),
    ]
)


@pytest.mark.parametrize("kind", ["log", "estimate"])
@SETTINGS
@given(data=st.data())
def test_damaged_fields_raise_only_dataset_errors(
    files: dict[str, bytes], kind: str, tmp_path: Path, data: st.DataObject
) -> None:
    fields = _fields(files[kind])
    names = sorted(fields)
    for _ in range(data.draw(st.integers(1, 3), label="damages")):
        name = data.draw(st.sampled_from(names), label="field")
        if data.draw(st.booleans(), label="remove") and name in fields:
            del fields[name]
        else:
            fields[name] = data.draw(REPLACEMENTS, label="value")
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:  # as np.savez writes it, from any arrays
        for name, value in fields.items():
            with z.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)
    _read(kind, buffer.getvalue(), tmp_path)
