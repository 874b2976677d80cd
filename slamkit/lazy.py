"""Heavy modules imported at their first use instead of with the module that names them.

``from slamkit.lazy import chi2`` reads like ``from scipy.stats import chi2`` and behaves like it
at every call (``chi2.ppf(p, dof)`` is scipy's), but :mod:`scipy.stats` — about a third of a
second to import, longer than a FastSLAM run on a small simulation — is imported only when an
attribute is first looked up, so a command that never gates on χ² (``slamkit --help``,
``slamkit run fastslam1`` with known ids) never pays for it.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["LazyImport", "PluginModules", "chi2", "import_object", "stats"]


class LazyImport:
    """``module`` (or its attribute ``attribute``), imported when an attribute of it is first
    looked up; every lookup after that goes to the imported object."""

    def __init__(self, module: str, attribute: str | None = None) -> None:
        self._module = module
        self._attribute = attribute
        self._target: Any = None

    def _resolve(self) -> Any:
        if self._target is None:
            target: Any = importlib.import_module(self._module)
            if self._attribute is not None:
                target = getattr(target, self._attribute)
            self._target = target
        return self._target

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):  # own attributes not yet set (copy, pickle): not the target's
            raise AttributeError(name)
        return getattr(self._resolve(), name)

    def __repr__(self) -> str:
        where = self._module + (f".{self._attribute}" if self._attribute else "")
        state = "imported" if self._target is not None else "not imported yet"
        return f"<lazy {where}, {state}>"


def import_object(target: str) -> Any:
    """The object at ``"module:qualname"`` (``qualname`` may be dotted: ``"m:Class.attr"``)."""
    module, _, qualname = target.partition(":")
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


class PluginModules:
    """The modules that fill a registry with its built-in entries, imported by name on the
    registry's first query (so the registry itself depends on none of them)."""

    def __init__(self, modules: tuple[str, ...]) -> None:
        self.modules = modules
        self._loaded = False

    def load(self) -> None:
        """Import the modules, once."""
        if not self._loaded:
            self._loaded = True  # before the imports: their registrations come back here
            for module in self.modules:
                importlib.import_module(module)


#: :mod:`scipy.stats`, imported at first use
stats: Any = LazyImport("scipy.stats")
#: :data:`scipy.stats.chi2`, imported at first use
chi2: Any = LazyImport("scipy.stats", "chi2")
