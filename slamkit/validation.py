"""Range checks of estimator options, shared by every config's ``__post_init__``, and the checks
a run makes before it allocates or stores anything (seeds, memory).

A config names the bound of each numeric option once (``{"particles": "count", ...}``);
:func:`check_bounds` refuses a value outside it (for a tuple option, any element outside it),
and any float option, or float in a tuple option, that is NaN or infinite, with an
:class:`~slamkit.errors.EstimatorError` naming the config, the option and the value, before a
run starts. Without it a negative count or a NaN probability reached numpy or GTSAM and came
back as a traceback, or was silently accepted (an EKF ``gate`` of −1 gave a NaN χ² threshold,
so every measurement passed; a negative σ was squared into a valid variance). ``None`` (an
option left unset) is never checked.

The ``sigma`` bound is for a standard deviation or a multiplier of one: its square (a variance)
and the square's inverse (an information weight) are what the estimators use, so both must be
finite floats; ``1e-150 ≤ σ ≤ 1e150`` keeps them so with room for the products they enter
(``σ = 1e308`` overflowed to an infinite variance, ``σ = 1e-200`` to a zero one).

:func:`declared_bounds` reads the bounds a config declares back (``slamkit methods NAME`` prints
them), by making its default instance and recording what its checks name.

:func:`check_seed` bounds a seed to what a run can store (an Estimate keeps it as int64), and
:func:`check_memory` refuses a run whose arrays would not fit in the machine's available memory
before they are allocated (:func:`available_memory`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Callable, Mapping
from contextvars import ContextVar
from pathlib import Path
from typing import Any, Literal

from slamkit.errors import EstimatorError, SlamkitError

__all__ = [
    "SEED_LIMIT",
    "SEED_MAX",
    "SIGMA_MAX",
    "SIGMA_MIN",
    "Bound",
    "available_memory",
    "bound_text",
    "check_bounds",
    "check_memory",
    "check_seed",
    "check_value",
    "declared_bounds",
    "draw_seed",
]

Bound = Literal[
    "count",
    "count0",
    "positive",
    "nonnegative",
    "fraction",
    "probability",
    "unit",
    "sigma",
    "sigma0",
    "seed",
]

#: the range of a ``sigma`` bound: σ² and 1/σ² finite, with room for the products they enter
SIGMA_MIN = 1e-150
SIGMA_MAX = 1e150
#: the largest seed: an Estimate stores its seed as a 64-bit signed integer
SEED_MAX = 2**63 - 1
#: one above the largest seed: a drawn seed is reduced modulo it
SEED_LIMIT = SEED_MAX + 1


def _sigma(v: Any) -> bool:
    return bool(SIGMA_MIN <= v <= SIGMA_MAX)


#: the test each bound makes (NaN fails every one) and how its message reads
_BOUNDS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "count": (lambda v: v >= 1, "an integer ≥ 1"),
    "count0": (lambda v: v >= 0, "an integer ≥ 0"),
    "positive": (lambda v: v > 0, "> 0"),
    "nonnegative": (lambda v: v >= 0, "≥ 0"),
    "fraction": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "probability": (lambda v: 0 < v < 1, "in (0, 1)"),
    "unit": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "sigma": (_sigma, "in [1e-150, 1e150]"),
    "sigma0": (lambda v: v == 0 or _sigma(v), "0 or in [1e-150, 1e150]"),
    "seed": (lambda v: 0 <= v <= SEED_MAX, "an integer in [0, 2⁶³ − 1]"),
}
#: bounds whose values must be integers
_INTEGRAL = ("count", "count0", "seed")
#: why a bound is what it is, added to its refusal
_WHY = {
    "sigma": " (a σ or σ multiplier: σ² and 1/σ² must be finite)",
    "sigma0": " (a σ: σ² must be finite, 1/σ² too unless σ is 0)",
    "seed": " (it is stored as a 64-bit integer)",
}


#: while :func:`declared_bounds` runs: the (config, bounds) of every :func:`check_bounds` call
_RECORDED: ContextVar[list[tuple[Any, Mapping[str, Bound]]] | None] = ContextVar(
    "slamkit_declared_bounds", default=None
)


def _floats(value: Any) -> list[float]:
    """The floats of an option: itself, or the elements of a tuple."""
    items = value if isinstance(value, tuple) else (value,)
    return [v for v in items if isinstance(v, float)]


def check_value(value: Any, bound: Bound) -> str | None:
    """Why ``value`` (a number, or a tuple of numbers checked element by element) lies outside
    ``bound`` (``"must be > 0"``), or None when it is inside; NaN and ±inf are outside every
    bound."""
    ok, what = _BOUNDS[bound]
    for v in value if isinstance(value, tuple) else (value,):
        integral = isinstance(v, numbers.Integral) and not isinstance(v, bool)
        real = integral or (isinstance(v, numbers.Real) and not isinstance(v, bool))
        finite = integral or (real and math.isfinite(v))  # (an int may be too large for a float)
        if not finite or (bound in _INTEGRAL and not integral) or not ok(v):
            return f"must be {what}{_WHY.get(bound, '')}"
    return None


def check_bounds(config: Any, bounds: Mapping[str, Bound]) -> None:
    """Raise :class:`EstimatorError` if an option of ``config`` named in ``bounds`` lies outside
    its bound, or any float option of the dataclass ``config`` (or float in a tuple option) is
    NaN or infinite."""
    recorded = _RECORDED.get()
    if recorded is not None:
        recorded.append((config, bounds))
    name = type(config).__name__
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        for v in _floats(value):
            if math.isnan(v):
                raise EstimatorError(f"{name}: {f.name} is NaN")
            if math.isinf(v):
                raise EstimatorError(f"{name}: {f.name} must be finite, got {value!r}")
    for option, bound in bounds.items():
        value = getattr(config, option)
        if value is None:
            continue
        why = check_value(value, bound)
        if why is not None:
            raise EstimatorError(f"{name}: {option} {why}, got {value!r}")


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


def check_seed(seed: int | None, where: str, error: type[SlamkitError] = SlamkitError) -> None:
    """Refuse a seed that is not an integer in ``[0, 2⁶³ − 1]`` (``numpy.random.default_rng``
    raises a bare ``ValueError`` on a negative one deep in a run, and a larger one ran and then
    failed to be stored with the Estimate) with ``error`` naming ``where``; ``None`` (no seed)
    passes."""
    if seed is None:
        return
    why = check_value(seed, "seed")
    if why is not None:
        raise error(f"{where}: seed {why}, got {seed!r}")


def draw_seed() -> int:
    """A fresh seed from the operating system's entropy (``SeedSequence().entropy``) reduced
    below :data:`SEED_LIMIT`, for a run given none: recorded, it repeats the run."""
    import numpy as np

    entropy = np.random.SeedSequence().entropy  # an int when none was given
    assert isinstance(entropy, int)
    return entropy % SEED_LIMIT


def available_memory() -> tuple[int, str] | None:
    """The memory [bytes] a new allocation can take without swapping, and what that figure is:
    ``MemAvailable`` of ``/proc/meminfo`` (Linux, ``"available"``), else the free physical pages
    (``os.sysconf('SC_AVPHYS_PAGES')``, ``"free"``), else all of them (``SC_PHYS_PAGES``,
    ``"of physical memory"``); None where none of these exists."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024, "available"
    except (OSError, ValueError, IndexError):
        pass
    for key, what in (("SC_AVPHYS_PAGES", "free"), ("SC_PHYS_PAGES", "of physical memory")):
        try:
            pages, size = os.sysconf(key), os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, OSError, ValueError):
            continue
        if pages > 0 and size > 0:
            return pages * size, what
    return None


def _gib(nbytes: float) -> str:
    gib = float(min(nbytes, 1e300)) / 2.0**30  # (an estimate may be an int too large to divide)
    return f"{gib:,.0f} GiB" if 1000 <= gib < 1e9 else f"{gib:.3g} GiB"


def check_memory(
    nbytes: float, what: str, hint: str = "", error: type[SlamkitError] = EstimatorError
) -> None:
    """Refuse, with ``error``, to allocate about ``nbytes`` for ``what`` (``"FastSLAM with 10⁹
    particles × 8 landmark slots"``) when that exceeds the machine's available memory
    (:func:`available_memory`; no check where it is unknown). One line with both figures and
    ``hint`` (what to lower), before the allocation: numpy would otherwise raise a bare
    ``MemoryError``, or the system kill the process as it fills the arrays."""
    free = available_memory()
    if free is None or nbytes <= free[0]:
        return
    raise error(
        f"{what}: about {_gib(nbytes)} of memory, more than the {_gib(free[0])} {free[1]} on "
        "this machine" + (f" ({hint})" if hint else "")
    )
