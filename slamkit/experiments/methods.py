"""The method registry: every estimator as ``run(log, rng, config) -> Estimate``.

A method is a name, a family (``baseline``, ``filter``, ``smoother``, ``topological``), a config
dataclass whose fields are its options (the command line sets them with ``--set key=value``, and a
few common ones by their own flags, e.g. ``--particles``), and the function that runs it. Methods
never touch global random state: all randomness comes from the ``numpy.random.Generator`` passed in.

A method may name its config by where it is (``"module:Class"``) and defer the estimator's import
to its ``run``: the built-in methods do (:mod:`slamkit.experiments.builtin`), so listing them, or
running one, imports no other estimator's module (GTSAM, numba and their kernels load only for
the methods that use them).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from slamkit.errors import SlamkitError
from slamkit.lazy import PluginModules, import_object
from slamkit.validation import check_seed, draw_seed

if TYPE_CHECKING:
    import numpy as np

    from slamkit.types import Estimate, Log

__all__ = [
    "MethodInfo",
    "dataset_settings",
    "get_method",
    "list_methods",
    "make_config",
    "register_method",
    "run_method",
]

Family = Literal["baseline", "filter", "smoother", "topological"]


@dataclass(frozen=True)
class MethodInfo:
    """A registered estimator.

    ``config`` is the config dataclass, or where it is as ``"module:Class"``, imported at the
    first use of :attr:`config_type`.
    """

    name: str
    family: Family
    description: str
    config: type | str
    run: Callable[[Log, np.random.Generator, Any], Estimate]
    applies: Callable[[Log], bool] = lambda log: True
    #: whether a run draws random numbers; a function of the Log and the config where that
    #: depends on them (the EKF draws only to start range-only beacons, SAM only for a random
    #: start or the global strategy's draws)
    stochastic: bool | Callable[[Log, Any], bool] = False
    #: the ``association`` option to use when a Log has rows without landmark ids (None: the
    #: method has no such option)
    unknown_association: str | None = None

    @property
    def config_type(self) -> type:
        """The config dataclass (imported here when :attr:`config` names where it is)."""
        if not isinstance(self.config, str):
            return self.config
        target = import_object(self.config)
        if not (isinstance(target, type) and dataclasses.is_dataclass(target)):
            raise TypeError(f"method {self.name!r}: config {self.config!r} is not a dataclass")
        return target

    def is_stochastic(self, log: Log | None = None, config: Any = None) -> bool:
        """Whether runs on ``log`` with ``config`` (default: the default config) differ by seed
        (without a Log: whether they can)."""
        if callable(self.stochastic):
            if log is None:
                return True
            return bool(self.stochastic(log, self.config_type() if config is None else config))
        return self.stochastic


_METHODS: dict[str, MethodInfo] = {}


def register_method(info: MethodInfo) -> MethodInfo:
    """Add a method to the registry (its name must be new). A config given as a class must be a
    dataclass; one given as ``"module:Class"`` is checked when first imported."""
    _BUILTIN.load()
    if info.name in _METHODS:
        raise ValueError(f"method {info.name!r} is already registered")
    if not isinstance(info.config, str) and not dataclasses.is_dataclass(info.config):
        raise TypeError(f"method {info.name!r}: config_type must be a dataclass")
    _METHODS[info.name] = info
    return info


#: the module that registers the built-in methods, imported by name on the registry's first
#: query (a plugin: the registry itself depends on none of the estimators)
BUILTIN_MODULES = ("slamkit.experiments.builtin",)
_BUILTIN = PluginModules(BUILTIN_MODULES)


def list_methods() -> list[MethodInfo]:
    _BUILTIN.load()
    order = {"baseline": 0, "filter": 1, "smoother": 2, "topological": 3}
    return sorted(_METHODS.values(), key=lambda m: (order[m.family], m.name))


def get_method(name: str) -> MethodInfo:
    _BUILTIN.load()
    try:
        return _METHODS[name]
    except KeyError:
        known = ", ".join(sorted(_METHODS))
        raise SlamkitError(f"unknown method {name!r}; known methods: {known}") from None


def _coerce(name: str, text: Any, annotation: Any) -> Any:
    """Convert a command-line string to the type of a config field."""
    if not isinstance(text, str):
        return text
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Literal:
        if text not in [str(a) for a in args]:
            raise SlamkitError(f"option {name}: {text!r} is not one of {', '.join(map(str, args))}")
        return next(a for a in args if str(a) == text)
    if type(None) in args:  # Optional[X]
        if text.lower() in ("none", ""):
            return None
        annotation = next(a for a in args if a is not type(None))
    if typing.get_origin(annotation) is tuple:  # "0.1,0.02" (--set control_sigmas=0.1,0.02)
        kind = typing.get_args(annotation)[0]
        try:
            return tuple(kind(v) for v in text.split(","))
        except ValueError:
            raise SlamkitError(
                f"option {name}: cannot read {text!r} as comma-separated {kind.__name__} values"
            ) from None
    try:
        if annotation is bool:
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if annotation in (int, float, str):
            return annotation(text)
    except ValueError:
        raise SlamkitError(
            f"option {name}: cannot read {text!r} as {annotation.__name__}"
        ) from None
    return text


def make_config(info: MethodInfo, options: Mapping[str, Any] | None = None) -> Any:
    """The method's config with ``options`` (strings from the command line, or values) applied."""
    options = dict(options or {})
    hints = typing.get_type_hints(info.config_type)
    fields = {f.name for f in dataclasses.fields(info.config_type)}
    unknown = sorted(set(options) - fields)
    if unknown:
        raise SlamkitError(
            f"method {info.name!r} has no option {', '.join(unknown)}; "
            f"its options: {', '.join(sorted(fields)) or 'none'}"
        )
    values = {k: _coerce(k, v, hints[k]) for k, v in options.items()}
    return info.config_type(**values)


def run_method(
    name: str, log: Log, seed: int | None = None, options: Mapping[str, Any] | None = None
) -> Estimate:
    """Run a registered method on ``log`` with a fresh ``default_rng(seed)``.

    Without a seed one is drawn (:func:`~slamkit.validation.draw_seed`): the estimate records
    the seed its generator had, so running again with it repeats the run bit for bit. The
    estimate also records which data it came from (:func:`slamkit.provenance.estimate_provenance`).
    """
    from slamkit.provenance import estimate_provenance

    check_seed(seed, f"method {name!r}")
    info = get_method(name)
    if not info.applies(log):
        raise SlamkitError(f"method {name!r} does not apply to dataset {log.name!r}")
    import numpy as np

    config = make_config(info, options)
    if seed is None:
        seed = draw_seed()
    est = info.run(log, np.random.default_rng(seed), config)
    return dataclasses.replace(
        est,
        seed=seed if est.seed is None else est.seed,
        provenance=estimate_provenance(est, log),
    )


def dataset_settings(log: Log, method: str) -> dict[str, Any]:
    """The dataset's own settings for ``method`` (``log.meta["method_defaults"]``): a bare
    ``KEY`` for every method that has the option, ``METHOD.KEY`` for that method alone (and
    over a bare ``KEY``), each kept only where the method's config has the option."""
    fields = {f.name for f in dataclasses.fields(get_method(method).config_type)}
    given = dict(log.meta.get("method_defaults") or {})
    out = {k: v for k, v in given.items() if "." not in k and k in fields}
    for key, value in given.items():
        who, dot, opt = key.rpartition(".")
        if dot and who == method and opt in fields:
            out[opt] = value
    return out


def unknown_association_options(
    log: Log, methods: Sequence[str], options: Mapping[str, Mapping[str, Any]]
) -> tuple[dict[str, dict[str, Any]], dict[str, str]]:
    """``options`` with the dataset's settings for each method filled in where the caller set
    none (:func:`dataset_settings`: ``log.meta["method_defaults"]``, e.g. Victoria's sensor span
    and its smoothers' graph, Plaza's particle filters' settings), and each method's
    :attr:`MethodInfo.unknown_association` where ``log`` has measurements without a landmark id
    (Victoria Park, the Car Park) and the caller set no ``association``: the known-id default
    would refuse such a Log (the filters) or leave those rows out (the smoothers). Returns the
    options and ``{method: association chosen}``."""
    out = {m: dict(options.get(m, {})) for m in methods}
    chosen: dict[str, str] = {}
    unknown = bool((log.measurements.landmark_id < 0).any())
    for m in methods:
        a = get_method(m).unknown_association
        if unknown and a is not None and "association" not in out[m]:
            out[m]["association"] = chosen[m] = a
        if unknown and a is None:
            continue  # a method that cannot associate takes none of the dataset's settings
        for key, value in dataset_settings(log, m).items():
            out[m].setdefault(key, value)
    return {m: o for m, o in out.items() if o}, chosen


def smoother_graph_options(log: Log) -> dict[str, Any]:
    """The settings of ``log.meta["method_defaults"]`` that shape SAM's graph, on data without
    landmark ids (where ``run`` and ``compare`` give them, see
    :func:`unknown_association_options`), less the association's: for a solve on ids a front end
    found (``slamkit noise-fit --ids``), so it fits the graph the runs are made on."""
    if not (log.measurements.landmark_id < 0).any():
        return {}
    fields = {f.name for f in dataclasses.fields(get_method("sam").config_type)}
    given = dict(log.meta.get("method_defaults") or {})
    return {k: v for k, v in given.items() if k in fields and not k.startswith("assoc_")}


def describe_associations(
    log: Log,
    chosen: Mapping[str, str],
    options: Mapping[str, Mapping[str, Any]] | None = None,
    filled: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """One line saying which association each method was given and which of the dataset's
    settings for its methods were filled in (``unknown_association_options``: ``options`` what the
    caller set, ``filled`` what it returned; without them every setting of the dataset is named)."""
    by: dict[str, list[str]] = {}
    for m, a in chosen.items():
        by.setdefault(a, []).append(m)
    n = int((log.measurements.landmark_id < 0).sum())
    parts = ["association " + "; ".join(f"{a} for {', '.join(ms)}" for a, ms in by.items())]
    given = dict(log.meta.get("method_defaults") or {})
    if options is not None and filled is not None:  # only those some method took

        def took(key: str) -> bool:
            who, dot, opt = key.rpartition(".")
            return any(
                opt in o and opt not in options.get(m, {}) and (not dot or m == who)
                for m, o in filled.items()
            )

        given = {k: v for k, v in given.items() if took(k)}
    if given:
        shown = ", ".join(
            f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in given.items()
        )
        parts.append(f"the dataset's settings {shown} where a method has them")
    said = "; ".join(parts[0 if by else 1 :])
    head = (
        f"{log.name}: {n} of {len(log.measurements)} measurements have no landmark id; "
        if n
        else f"{log.name}: "
    )
    return head + said + " (override with --set [METHOD.]association=... / KEY=...)"
