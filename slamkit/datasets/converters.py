"""Converters from recorded sources to a Log, by name: what ``slamkit convert SOURCE PATH...``
runs. Each takes the input path(s) and keyword options and returns a :class:`~slamkit.types.Log`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from slamkit.datasets.cmu import load_cmu
from slamkit.types import Log

__all__ = ["CONVERTERS", "Converter"]


@dataclass(frozen=True)
class Converter:
    """``run(paths, name) -> Log``; ``inputs`` names the files expected, in order."""

    name: str
    description: str
    inputs: tuple[str, ...]
    run: Callable[[list[Path], str | None], Log]


CONVERTERS: dict[str, Converter] = {
    "cmu": Converter(
        "cmu",
        "Djugash-layout .mat (CMU Plaza, Gesling1-3, UAH WiFi with DR_PROC)",
        ("FILE.mat",),
        lambda paths, name: load_cmu(paths[0], name=name),
    ),
}
