"""Range checks of estimator options, shared by every config's ``__post_init__``.

A config names the bound of each numeric option once (``{"particles": "count", ...}``);
:func:`check_bounds` refuses a value outside it, and any float option that is NaN, with an
:class:`~slamkit.errors.EstimatorError` naming the config, the option and the value, before a
run starts. Without it a negative count or a NaN probability reached numpy or GTSAM and came
back as a traceback, or was silently accepted (an EKF ``gate`` of −1 gave a NaN χ² threshold,
so every measurement passed). ``None`` (an option left unset) is never checked.

:func:`declared_bounds` reads the bounds a config declares back (``slamkit methods NAME`` prints
them), by making its default instance and recording what its checks name.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping
from contextvars import ContextVar
from typing import Any, Literal

from slamkit.errors import EstimatorError, SlamkitError

__all__ = [
    "SEED_LIMIT",
    "Bound",
    "bound_text",
    "check_bounds",
    "check_seed",
    "declared_bounds",
    "draw_seed",
]

Bound = Literal["count", "count0", "positive", "nonnegative", "fraction", "probability"]

#: the test each bound makes (NaN fails every one) and how its message reads
_BOUNDS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "count": (lambda v: v >= 1, "an integer ≥ 1"),
    "count0": (lambda v: v >= 0, "an integer ≥ 0"),
    "positive": (lambda v: v > 0, "> 0"),
    "nonnegative": (lambda v: v >= 0, "≥ 0"),
    "fraction": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "probability": (lambda v: 0 < v < 1, "in (0, 1)"),
}


#: while :func:`declared_bounds` runs: the (config, bounds) of every :func:`check_bounds` call
_RECORDED: ContextVar[list[tuple[Any, Mapping[str, Bound]]] | None] = ContextVar(
    "slamkit_declared_bounds", default=None
)


def check_bounds(config: Any, bounds: Mapping[str, Bound]) -> None:
    """Raise :class:`EstimatorError` if an option of ``config`` named in ``bounds`` lies outside
    its bound, or any float option of the dataclass ``config`` is NaN."""
    recorded = _RECORDED.get()
    if recorded is not None:
        recorded.append((config, bounds))
    name = type(config).__name__
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, float) and math.isnan(value):
            raise EstimatorError(f"{name}: {f.name} is NaN")
    for option, bound in bounds.items():
        value = getattr(config, option)
        if value is None:
            continue
        ok, what = _BOUNDS[bound]
        integral = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        if (bound.startswith("count") and not integral) or not ok(value):
            raise EstimatorError(f"{name}: {option} must be {what}, got {value!r}")


def bound_text(bound: Bound) -> str:
    """How a bound reads: ``"an integer ≥ 1"``, ``"> 0"``, ``"in [0, 1]"``, ..."""
    return _BOUNDS[bound][1]


def declared_bounds(config_type: type) -> dict[str, Bound]:
    """The bound of each option the dataclass ``config_type`` checks with :func:`check_bounds`
    (its default instance is made to find them: every config's defaults are valid).

    Raises
    ------
    SlamkitError
        If the default instance cannot be made (a config without defaults for every field).
    """
    recorded: list[tuple[Any, Mapping[str, Bound]]] = []
    token = _RECORDED.set(recorded)
    try:
        instance = config_type()
    except TypeError as exc:
        raise SlamkitError(f"{config_type.__name__}: no default instance ({exc})") from None
    finally:
        _RECORDED.reset(token)
    out: dict[str, Bound] = {}
    for config, bounds in recorded:
        if config is instance:  # not a nested config's checks
            out.update(bounds)
    return out


#: Seeds are integers in ``[0, SEED_LIMIT)``: what a NumPy ``int64`` holds (an Estimate's file
#: stores its seed so) and JSON writes exactly.
SEED_LIMIT = 2**63


def check_seed(seed: int | None, where: str, error: type[SlamkitError] = SlamkitError) -> None:
    """Refuse a seed that is not an integer in ``[0, SEED_LIMIT)`` with ``error`` naming
    ``where`` (a negative one made ``numpy.random.default_rng`` raise a bare ``ValueError`` deep
    in a run, a huge one failed when the estimate was saved); ``None`` (no seed) passes."""
    if seed is None:
        return
    if not isinstance(seed, numbers.Integral) or isinstance(seed, bool):
        raise error(f"{where}: seed must be an integer, got {seed!r}")
    if seed < 0:
        raise error(f"{where}: seed must be non-negative, got {seed}")
    if seed >= SEED_LIMIT:
        raise error(f"{where}: seed must be below 2**63, got {seed}")


def draw_seed() -> int:
    """A fresh seed from the operating system's entropy (``SeedSequence().entropy``) reduced
    below :data:`SEED_LIMIT`, for a run given none: recorded, it repeats the run."""
    import numpy as np

    entropy = np.random.SeedSequence().entropy  # an int when none was given
    assert isinstance(entropy, int)
    return entropy % SEED_LIMIT
