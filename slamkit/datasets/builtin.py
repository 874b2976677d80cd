"""Registration of the built-in datasets (recorded ones here and in :mod:`slamkit.datasets.acfr`;
simulated worlds in :mod:`slamkit.datasets.worlds` and :mod:`slamkit.datasets.home`). The
registry imports this module on its first query; every loader imports its reader when it runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from slamkit.datasets.registry import DatasetInfo, register
from slamkit.errors import DataNotFoundError
from slamkit.types import Log


def gtsam_data_file(filename: str) -> Path:
    """A file shipped in the gtsam wheel's ``Data`` folder: found next to the installed package
    without importing it (GTSAM takes a fifth of a second to load, and the CMU and Victoria
    readers do not use it), else where ``gtsam.findExampleDataFile`` says."""
    spec = importlib.util.find_spec("gtsam")
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        candidate = Path(folder) / "Data" / filename
        if candidate.is_file():
            return candidate
    try:
        import gtsam

        return Path(gtsam.findExampleDataFile(filename))
    except (ImportError, RuntimeError, ValueError) as exc:
        raise DataNotFoundError(
            f"'{filename}' ships with the gtsam wheel but was not found there ({exc}); "
            "install gtsam 4.3 (pip install 'gtsam>=4.3a0,<4.4')"
        ) from None


def _gtsam_available(filename: str) -> bool:
    try:
        return gtsam_data_file(filename).is_file()
    except DataNotFoundError:
        return False


def _plaza(number: int) -> None:
    filename = f"Plaza{number}_.mat"

    def loader(data_dir: Path | None, seed: int | None) -> Log:
        from slamkit.datasets.cmu import load_cmu

        return load_cmu(gtsam_data_file(filename), name=f"plaza{number}")

    register(
        DatasetInfo(
            name=f"plaza{number}",
            kind="real",
            description=f"CMU range-only Plaza{number} (Djugash et al.): odometry + UWB ranges",
            size={
                1: "9658 poses, 3529 ranges, 4 beacons, 1933 s",
                2: "4091 poses, 1816 ranges, 4 beacons, 410 s",
            }[number],
            source=f"gtsam wheel: gtsam/Data/{filename}",
            loader=loader,
            is_available=lambda _d: _gtsam_available(filename),
        )
    )


_plaza(1)
_plaza(2)


def _victoria_gtsam(data_dir: Path | None, seed: int | None) -> Log:
    from slamkit.datasets.victoria_gtsam import load_victoria_gtsam

    return load_victoria_gtsam()


register(
    DatasetInfo(
        name="victoria-park-gtsam",
        kind="real",
        description="Victoria Park as GTSAM ships it: odometry + bearing-range to trees, ids given",
        size="6969 poses, 3640 bearing-range, 151 landmarks, no truth",
        source="gtsam wheel: gtsam/Data/victoria_park.txt",
        loader=_victoria_gtsam,
        is_available=lambda _d: _gtsam_available("victoria_park.txt"),
    )
)

from slamkit.datasets import acfr as _acfr  # noqa: E402,F401  (registers victoria-park, carpark)
from slamkit.datasets import home as _home  # noqa: E402,F401  (registers sim-home)
from slamkit.datasets import worlds as _worlds  # noqa: E402,F401  (registers sim-*)
