"""Registration of the built-in datasets: here those that ship in the gtsam wheel (``plaza1``,
``plaza2``, ``victoria-park-gtsam``, ``goats15``, ``goats16``); the ACFR recordings register in
:mod:`slamkit.datasets.acfr`, the simulated worlds in :mod:`slamkit.datasets.worlds` and
:mod:`slamkit.datasets.home`. The registry imports these modules on its first query
(:data:`slamkit.datasets.registry.BUILTIN_MODULES`); every loader imports its reader when it
runs."""

from __future__ import annotations

from pathlib import Path

from slamkit.datasets.registry import DatasetInfo, gtsam_data_file, register
from slamkit.errors import DataNotFoundError
from slamkit.types import Log


def _gtsam_available(filename: str) -> bool:
    try:
        return gtsam_data_file(filename).is_file()
    except DataNotFoundError:
        return False


def _plaza(number: int) -> None:
    filename = f"Plaza{number}_.mat"

    def loader(data_dir: Path | None, seed: int | None) -> Log:
        from slamkit.datasets.cmu import load_cmu
        from slamkit.datasets.plaza_calibration import plaza_noise, with_plaza_settings

        name = f"plaza{number}"
        log = load_cmu(gtsam_data_file(filename), name=name, noise=plaza_noise(name))
        return with_plaza_settings(log)

    register(
        DatasetInfo(
            name=f"plaza{number}",
            kind="real",
            description=(
                f"CMU range-only Plaza{number} (Djugash et al.): odometry + UWB ranges; noise "
                f"model calibrated on Plaza{3 - number}"
            ),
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

def _goats(number: int) -> None:
    from slamkit.datasets.goats import GOATS_FILES, load_goats

    filename = GOATS_FILES[number]

    def loader(data_dir: Path | None, seed: int | None) -> Log:
        return load_goats(gtsam_data_file(filename), number)

    register(
        DatasetInfo(
            name=f"goats{number}",
            kind="real",
            description=(
                f"GOATS run {number} (PyFG, Papalia et al.): AUV odometry + ranges to acoustic "
                "beacons; truth: the beacon positions only (map error after a rigid fit)"
            ),
            size={
                15: "473 poses, 786 ranges, 3 beacons, no pose truth",
                16: "201 poses, 572 ranges, 4 beacons, no pose truth",
            }[number],
            source=f"gtsam wheel: gtsam/Data/{filename}",
            loader=loader,
            is_available=lambda _d: _gtsam_available(filename),
        )
    )


_goats(15)
_goats(16)
