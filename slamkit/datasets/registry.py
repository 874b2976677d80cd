"""The dataset registry: ``load("plaza1")`` and friends.

A dataset is a name, a description and a loader ``(data_dir, seed, **options) -> Log``. Datasets
read from files look in ``data_dir``, then in ``$SLAMKIT_DATA``; a missing file raises
:class:`~slamkit.DataNotFoundError` saying what to get and where to put it. Simulated datasets take
``seed`` (default 0) and are bit-identical for the same seed. A dataset may declare loader
options (``DatasetInfo.options``: name → what it means); ``load(name, options={...})`` and the
command line's ``--dataset-option KEY=VALUE`` pass them as strings, which the loader parses, and
an option the dataset does not declare is a :class:`~slamkit.DatasetError` naming those it does.

Wherever a dataset name is taken, a Log file is one too: a name that is not registered but is the
path of a ``.npz`` written by :meth:`Log.save <slamkit.types.Log.save>` (``slamkit convert``
writes them), or of a folder holding exactly one, loads that Log (:func:`log_file`).

The built-in datasets (:mod:`slamkit.datasets.builtin`) register on the registry's first query.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from slamkit.errors import DataNotFoundError, DatasetError
from slamkit.lazy import PluginModules
from slamkit.validation import check_seed

if TYPE_CHECKING:
    from slamkit.types import Log

__all__ = [
    "DatasetInfo",
    "check_options",
    "find_data_file",
    "get",
    "gtsam_data_file",
    "list_datasets",
    "load",
    "log_file",
    "parse_options",
    "register",
]

Loader = Callable[..., "Log"]  # (data_dir, seed, **options) -> Log


@dataclass(frozen=True)
class DatasetInfo:
    """A registered dataset.

    ``needs`` lists the files (relative to the data directory) the loader reads; an empty tuple
    means the data ships with an installed package (gtsam) or is simulated.
    ``is_available`` overrides the file check where availability is decided otherwise.
    ``options`` names the loader's options (keyword arguments taking a string) and says what each
    means; a dataset without any takes none.
    """

    name: str
    kind: Literal["real", "simulated"]
    description: str
    size: str
    source: str
    loader: Loader
    needs: tuple[str, ...] = ()
    how_to_get: str = ""
    is_available: Callable[[Path | None], bool] | None = field(default=None, compare=False)
    options: Mapping[str, str] = field(default_factory=dict, compare=False)

    def available(self, data_dir: str | Path | None = None) -> bool:
        """Whether :meth:`load` can run without raising DataNotFoundError (a ``data_dir`` that
        is not a folder raises DatasetError)."""
        root = _as_path(data_dir)
        if self.is_available is not None:
            return self.is_available(root)
        try:
            for rel in self.needs:
                find_data_file(rel, root, dataset=self.name, how_to_get=self.how_to_get)
        except DataNotFoundError:
            return False
        return True

    def load(
        self,
        data_dir: str | Path | None = None,
        seed: int | None = None,
        options: Mapping[str, str] | None = None,
    ) -> Log:
        opts = check_options(self, options)
        return self.loader(_as_path(data_dir), seed, **opts)


def check_options(info: DatasetInfo, options: Mapping[str, Any] | None) -> dict[str, str]:
    """``options`` as strings, after checking that ``info`` declares every one of them."""
    opts = {str(k): str(v) for k, v in (options or {}).items()}
    unknown = sorted(set(opts) - set(info.options))
    if unknown:
        known = ", ".join(sorted(info.options)) or "none"
        raise DatasetError(
            f"dataset {info.name!r} has no option {', '.join(map(repr, unknown))}; "
            f"its options: {known}"
        )
    return opts


def parse_options(pairs: list[str] | tuple[str, ...] | None) -> dict[str, str]:
    """``["KEY=VALUE", ...]`` (the command line's ``--dataset-option``) as a dict; a later KEY wins.

    Raises
    ------
    DatasetError
        For an item without ``=`` or with an empty key.
    """
    out: dict[str, str] = {}
    for item in pairs or ():
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise DatasetError(f"dataset option {item!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


_REGISTRY: dict[str, DatasetInfo] = {}


def _as_path(p: str | Path | None) -> Path | None:
    """``data_dir`` as a Path, or None; a folder that is not there is an error, not a silent
    fall-back on ``$SLAMKIT_DATA``."""
    if p is None:
        return None
    if not str(p) or not Path(p).is_dir():
        what = "is empty" if not str(p) else "is not a folder"
        raise DatasetError(
            f"data_dir {str(p)!r} {what} (--data-dir names the folder that holds the data files)"
        )
    return Path(p)


#: the modules that register the built-in datasets, imported by name on the registry's first
#: query (plugins: the registry itself depends on none of them)
BUILTIN_MODULES = (
    "slamkit.datasets.builtin",  # in the gtsam wheel: plaza1/2, victoria-park-gtsam, goats15/16
    "slamkit.datasets.acfr",  # victoria-park, carpark
    "slamkit.datasets.home",  # sim-home
    "slamkit.datasets.worlds",  # sim-*
)
_BUILTIN = PluginModules(BUILTIN_MODULES)


def register(info: DatasetInfo) -> DatasetInfo:
    """Add a dataset to the registry (its name must be new)."""
    _BUILTIN.load()
    if info.name in _REGISTRY:
        raise ValueError(f"dataset {info.name!r} is already registered")
    _REGISTRY[info.name] = info
    return info


def list_datasets() -> list[DatasetInfo]:
    """Every registered dataset, real ones first, then by name."""
    _BUILTIN.load()
    return sorted(_REGISTRY.values(), key=lambda d: (d.kind != "real", d.name))


def get(name: str) -> DatasetInfo:
    """The registered dataset ``name``, or the Log file at the path ``name`` (:func:`log_file`);
    :class:`DatasetError` listing the known names otherwise."""
    _BUILTIN.load()
    info = _REGISTRY.get(name)
    if info is not None:
        return info
    if _looks_like_a_path(name):
        return log_file(name)
    known = ", ".join(sorted(_REGISTRY))
    raise DatasetError(f"unknown dataset {name!r}; known datasets: {known}")


def _looks_like_a_path(name: str) -> bool:
    return Path(name).exists() or name.endswith(".npz") or os.sep in name or "/" in name


def log_file(path: str | Path) -> DatasetInfo:
    """The Log ``.npz`` at ``path``, or the one ``.npz`` in the folder ``path``, as a dataset
    (loader options: none; ``seed`` is ignored, as by every recorded dataset).

    Raises
    ------
    DatasetError
        For a path that does not exist, or a folder holding no ``.npz`` or several.
    """
    where = Path(path)
    if where.is_dir():
        found = sorted(where.glob("*.npz"))
        if len(found) != 1:
            listed = ", ".join(f.name for f in found[:5]) + (", ..." if len(found) > 5 else "")
            what = "no .npz" if not found else f"{len(found)} .npz files ({listed}): name one"
            raise DatasetError(f"dataset {str(path)!r}: the folder holds {what}")
        where = found[0]
    elif not where.is_file():
        raise DatasetError(
            f"dataset {str(path)!r}: no such file or folder (a dataset is a name from "
            "`slamkit datasets` or the path of a Log .npz)"
        )

    def loader(data_dir: Path | None, seed: int | None) -> Log:
        from slamkit.types import Log

        return Log.load(where)

    return DatasetInfo(
        name=str(path),
        kind="real",
        description="a Log file (slamkit convert, Log.save)",
        size="-",
        source=str(where),
        loader=loader,
    )


def load(
    name: str,
    data_dir: str | Path | None = None,
    seed: int | None = None,
    options: Mapping[str, str] | None = None,
) -> Log:
    """Load the registered dataset ``name`` as a :class:`~slamkit.types.Log`.

    Parameters
    ----------
    name : str
        A name from :func:`list_datasets` (``slamkit datasets`` lists them), or the path of a
        Log ``.npz`` or of a folder holding one (:func:`log_file`).
    data_dir : path, optional
        Where file-based datasets look first; then ``$SLAMKIT_DATA``.
    seed : int, optional
        Seed of a simulated run (default 0); ignored by recorded datasets.
    options : mapping, optional
        Loader options as strings (``DatasetInfo.options`` lists a dataset's), e.g.
        ``{"steering_offset": "laser"}`` for ``victoria-park``.

    Notes
    -----
    The Log's ``meta["provenance"]`` records the name, the options and the seed of a simulated
    dataset (``None`` for a recorded one), which every estimate made on it carries on
    (:mod:`slamkit.provenance`); a Log file that records one keeps its own.

    Raises
    ------
    DatasetError
        For an unknown name, a path without a Log, a ``data_dir`` that is not a folder, an option
        the dataset does not have, a value its loader rejects, or a seed outside
        :func:`~slamkit.validation.check_seed`'s bounds.
    """
    check_seed(seed, f"dataset {name!r}", DatasetError)
    _as_path(data_dir)
    info = get(name)
    log = info.load(data_dir, seed, options)
    from slamkit.provenance import loaded_as

    if isinstance(log.meta.get("provenance"), Mapping):  # a Log file says where it came from
        return log
    given = seed if seed is not None else log.meta.get("seed")  # a simulator's default seed
    used = given if info.kind == "simulated" else None
    where = loaded_as(name, check_options(info, options), used)
    return log.replace(meta={**log.meta, "provenance": where})


def find_data_file(
    relative: str,
    data_dir: str | Path | None = None,
    *,
    dataset: str = "",
    how_to_get: str = "",
) -> Path:
    """Locate ``relative`` under ``data_dir`` or ``$SLAMKIT_DATA``.

    Raises
    ------
    DataNotFoundError
        Naming every place looked in and, when given, how to obtain the file.
    DatasetError
        When ``data_dir`` is not a folder.
    """
    roots: list[Path] = []
    root = _as_path(data_dir)
    if root is not None:
        roots.append(root)
    env = os.environ.get("SLAMKIT_DATA")
    if env:
        roots.extend(Path(p) for p in env.split(os.pathsep) if p)
    for root in roots:
        candidate = root / relative
        if candidate.is_file():
            return candidate
    looked = (
        ", ".join(str(r / relative) for r in roots) or "nowhere (no data_dir, $SLAMKIT_DATA unset)"
    )
    what = f"dataset {dataset!r} needs " if dataset else ""
    hint = f" {how_to_get}" if how_to_get else ""
    raise DataNotFoundError(
        f"{what}file '{relative}'; looked in {looked}. Pass --data-dir DIR (or set SLAMKIT_DATA) "
        f"to a folder holding '{relative}'.{hint}"
    )


def gtsam_data_file(filename: str) -> Path:
    """A file shipped in the gtsam wheel's ``Data`` folder: found next to the installed package
    without importing it (GTSAM takes a fifth of a second to load, and the CMU and Victoria
    readers do not use it), else where ``gtsam.findExampleDataFile`` says.

    Raises
    ------
    DataNotFoundError
        When gtsam is missing or does not ship the file.
    """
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
