"""A method's options as ``slamkit methods NAME`` prints them: name, type, default, bound, meaning.

The type and default come from the config dataclass's fields, the bound from what its
``__post_init__`` declares to :func:`~slamkit.validation.check_bounds`
(:func:`~slamkit.validation.declared_bounds`), and the meaning from the numpydoc docstrings of the
config and of the dataclasses it derives from, the nearest first. An entry is a line ``names`` or
``names : type`` at the docstring's margin (``names`` a comma-separated list, continued on the
next line after a trailing comma; ``prefix_*`` stands for every option so named that no entry
names) followed by its indented description. Where the text after the colon is a description
rather than a type (``beacon_* : range-only beacon initialisation``), it starts the meaning. An
entry whose meaning is only ``see :class:`Other``` takes ``Other``'s entry for the option.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import importlib
import inspect
import re
import typing
from dataclasses import dataclass
from typing import Any

from slamkit.validation import bound_text, declared_bounds

__all__ = ["OptionDoc", "describe_options", "docstring_entries", "one_line"]


@dataclass(frozen=True)
class OptionDoc:
    """One option of a method's config."""

    name: str
    type: str
    default: str
    #: how the bound reads (``"> 0"``, ``"in [0, 1]"``), or ``""`` where the config declares none
    bound: str
    #: the first sentence of the docstring's description, on one line (``""``: undocumented)
    meaning: str


_NAME = r"[A-Za-z_][A-Za-z0-9_]*\*?"
_HEADER = re.compile(
    rf"^(?P<names>{_NAME}(?:\s*,\s*{_NAME})*)(?P<more>\s*,)?(?:\s+:\s*(?P<rest>.*))?$"
)
#: words of a numpydoc type: ``float or None``, ``tuple of float, optional``, ``(float, float)``
_TYPE_WORDS = {
    "int",
    "float",
    "bool",
    "str",
    "none",
    "or",
    "optional",
    "tuple",
    "of",
    "list",
    "path",
    "dict",
    "mapping",
    "sequence",
    "array",
    "ndarray",
    "callable",
}


def _is_type(text: str) -> bool:
    text = text.strip()
    if not text:
        return True
    if text.startswith("{") and text.endswith("}"):
        return True
    words = [w for w in re.split(r"[\s,()\[\]|.]+", text.lower()) if w]
    return all(w in _TYPE_WORDS for w in words)


def docstring_entries(doc: str | None) -> dict[str, str]:
    """The ``name → description`` entries of a numpydoc parameter list in ``doc`` (every name of a
    ``a, b : type`` header gets the shared description; a glob such as ``beacon_*`` is kept as a
    key). Descriptions are joined to one line, their markup left as written."""
    lines = inspect.cleandoc(doc or "").splitlines()
    entries: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i]
        match = _HEADER.match(line.strip()) if line[:1].strip() else None
        if match is None:
            i += 1
            continue
        names = [n.strip() for n in match["names"].split(",")]
        rest = match["rest"]
        while match is not None and match["more"] and i + 1 < len(lines):  # "a, b,\nc : type"
            i += 1
            match = _HEADER.match(lines[i].strip())
            if match is None:
                break
            names += [n.strip() for n in match["names"].split(",")]
            rest = match["rest"]
        i += 1
        body: list[str] = []
        while i < len(lines) and (not lines[i].strip() or lines[i][:1].isspace()):
            if not lines[i].strip() and (i + 1 >= len(lines) or not lines[i + 1][:1].isspace()):
                break  # a blank line before the next entry or paragraph
            body.append(lines[i].strip())
            i += 1
        text = " ".join(b for b in body if b)
        if rest and not _is_type(rest):
            text = f"{rest.strip()} {text}".strip()
        for name in names:
            entries.setdefault(name, text)
    return entries


_ABBREVIATIONS = ("e.g", "i.e", "eq", "eqs", "Alg", "cf", "vs", "al", "approx", "resp", "Fig")


def one_line(text: str) -> str:
    """``text``'s first sentence with its reST markup read out (``:func:`~a.b``` → ``b()``,
    ````x```` → ``x``)."""
    text = re.sub(
        r":(?:class|mod|attr|data|meth|obj|exc):`~?([^`]+)`",
        lambda m: m[1].rsplit(".", 1)[-1] if m[0].find("~") >= 0 else m[1],
        text,
    )
    text = re.sub(
        r":func:`~?([^`]+)`",
        lambda m: (m[1].rsplit(".", 1)[-1] if "~" in m[0] else m[1]) + "()",
        text,
    )
    text = text.replace("``", "")
    text = re.sub(r"\s+", " ", text).strip()
    depth = 0
    for i, char in enumerate(text):
        depth += {"(": 1, ")": -1}.get(char, 0)
        if char == "." and depth <= 0 and text[i + 1 : i + 2] == " ":
            before = text[:i]
            if not before.endswith(_ABBREVIATIONS) and not re.search(r"\b[A-Za-z]$", before):
                return before + "."
    return text


def _resolve_class(name: str, module: str) -> type | None:
    """The class ``name`` refers to in a docstring of ``module`` (dotted, or a name there)."""
    modname, _, attr = name.lstrip("~").rpartition(".")
    try:
        target = getattr(importlib.import_module(modname or module), attr, None)
    except ImportError:
        return None
    return target if isinstance(target, type) else None


_SEE = re.compile(r"^see :class:`(~?[\w.]+)`\.?$")


def _meaning(option: str, config_type: type, depth: int = 0) -> str:
    """The description of ``option`` in the docstrings of ``config_type``'s MRO: an entry naming
    it, nearest class first; else the nearest glob matching it."""
    classes = [c for c in config_type.__mro__ if c is not object]
    parsed = [(c, docstring_entries(c.__doc__)) for c in classes]
    found = next(((c, e[option]) for c, e in parsed if e.get(option)), None)
    if found is None:
        found = next(
            (
                (c, text)
                for c, e in parsed
                for key, text in e.items()
                if "*" in key and text and fnmatch.fnmatchcase(option, key)
            ),
            None,
        )
    if found is None:
        return ""
    owner, text = found
    see = _SEE.match(text.strip())
    if see is not None and depth < 3:
        other = _resolve_class(see[1], owner.__module__)
        if other is not None:
            return _meaning(option, other, depth + 1) or text
    return text


def _type_text(hint: Any) -> str:
    """A field's type as the command line reads it: ``{a, b}`` for a Literal, ``X or None``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return "{" + ", ".join(str(a) for a in args) + "}"
    if type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return " or ".join(_type_text(a) for a in rest) + " or None"
    if origin is tuple:
        inner = ", ".join("..." if a is Ellipsis else _type_text(a) for a in args)
        return f"tuple[{inner}]"
    return getattr(hint, "__name__", str(hint).replace("typing.", ""))


def _default_text(f: dataclasses.Field[Any]) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, tuple) and all(isinstance(v, float) for v in value):
        return ",".join(f"{v:.6g}" for v in value)
    return str(value)


def describe_options(config_type: type) -> list[OptionDoc]:
    """Every option (field) of the dataclass ``config_type``, in field order."""
    hints = typing.get_type_hints(config_type)
    bounds = declared_bounds(config_type)
    return [
        OptionDoc(
            name=f.name,
            type=_type_text(hints[f.name]),
            default=_default_text(f),
            bound=bound_text(bounds[f.name]) if f.name in bounds else "",
            meaning=one_line(_meaning(f.name, config_type)),
        )
        for f in dataclasses.fields(config_type)
    ]
