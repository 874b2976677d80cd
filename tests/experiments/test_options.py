"""A method's options as ``slamkit methods NAME`` reads them: the docstring entries, the declared
bounds, the one-line meanings."""

from __future__ import annotations

import dataclasses
import typing

import pytest

from slamkit.errors import EstimatorError
from slamkit.experiments.methods import get_method, list_methods
from slamkit.experiments.options import describe_options, docstring_entries, one_line
from slamkit.validation import declared_bounds

#: the built-in methods (other tests register their own, without docstrings)
BUILTIN = [m for m in list_methods() if m.run.__module__ == "slamkit.experiments.builtin"]

#: methods whose config docstring, in a module this test does not own, still lacks entries
UNDOCUMENTED: dict[str, str] = {}


def test_docstring_entries_read_every_header_form():
    doc = """Options.

    a, b : float
        Shared by two
        names.
    c : {"x", "y"}
    d
        Without a type.
    e_* : what every e option is
        (see :class:`Other`).
    f, g,
    h : the three at once.
    """
    entries = docstring_entries(doc)
    assert entries["a"] == entries["b"] == "Shared by two names."
    assert entries["c"] == ""  # a type and no description: nothing to say
    assert entries["d"] == "Without a type."
    assert entries["e_*"] == "what every e option is (see :class:`Other`)."
    assert entries["f"] == entries["g"] == entries["h"] == "the three at once."
    assert "Options." not in entries


def test_one_line_is_the_first_sentence_with_the_markup_read_out():
    text = "The ``x`` of :func:`~a.b.f` (e.g. 0.5; see eq. 3. Not here). Second sentence."
    assert one_line(text) == "The x of f() (e.g. 0.5; see eq. 3. Not here)."
    assert one_line(":class:`~slamkit.types.Log` rows") == "Log rows"


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            m.name,
            marks=pytest.mark.xfail(strict=True, reason=UNDOCUMENTED[m.name])
            if m.name in UNDOCUMENTED
            else (),
        )
        for m in BUILTIN
    ],
)
def test_every_option_of_the_method_has_a_meaning(name):
    options = describe_options(get_method(name).config_type)
    missing = [o.name for o in options if not o.meaning]
    assert not missing, f"{name}: no docstring entry for {', '.join(missing)}"


def test_an_option_takes_the_nearest_entry_and_a_glob_only_where_none_names_it():
    """FastSLAM's config documents ``assoc_descriptor_sigma`` itself, over the shared base's
    entry; ``beacon_*`` options take the base class's own entries, not the glob."""
    docs = {o.name: o.meaning for o in describe_options(get_method("fastslam1").config_type)}
    assert "each particle keeps every landmark's mean descriptor" in docs["assoc_descriptor_sigma"]
    assert docs["beacon_particles"] == "Particles per beacon start-up filter."
    assert docs["variant"].startswith("The pose proposal")  # the variant's own config


#: the methods that start range-only beacons (:mod:`slamkit.filtering.beacon_pf`)
BEACON_METHODS = [
    "ekf",
    "fastslam1",
    "fastslam2",
    "ro-fastslam",
    "ufastslam",
    "iufastslam",
    "hfslam",
]


@pytest.mark.parametrize("name", BEACON_METHODS)
def test_every_filter_starting_beacons_has_the_one_set_of_beacon_options(name):
    """The beacon options of every method that starts beacons from ranges are those of
    :class:`~slamkit.filtering.beacon_pf.BeaconInitOptions`: the same names, defaults and
    meanings (``slamkit methods NAME``), none of its own."""
    from slamkit.filtering.beacon_pf import BeaconInitOptions

    config = get_method(name).config_type
    assert issubclass(config, BeaconInitOptions)
    base = {f.name: f.default for f in dataclasses.fields(BeaconInitOptions)}
    own = {f.name: f.default for f in dataclasses.fields(config) if f.name.startswith("beacon_")}
    shared = {o.name: o.meaning for o in describe_options(BeaconInitOptions)}
    shown = {o.name: o.meaning for o in describe_options(config) if o.name in base}
    assert {k: own[k] for k in base} == base
    assert shown == shared and all(shown.values())
    if name != "ro-fastslam":  # its own beacon_init and beacon_points choose its per-particle rings
        assert set(own) == set(base)


_OUTSIDE = {
    "count": 0,
    "count0": -1,
    "positive": 0.0,
    "nonnegative": -1.0,
    "fraction": 1.5,
    "probability": 1.0,
    "unit": 1.5,
    "sigma": 1e308,  # its square overflows
    "sigma0": -1.0,
    "seed": 2**63,
}


@pytest.mark.parametrize("name", [m.name for m in BUILTIN])
def test_every_declared_bound_is_the_one_the_config_enforces(name):
    """Equivalence: the bound ``methods NAME`` prints for an option is the one making the config
    with a value just outside it refuses."""
    config = get_method(name).config_type
    bounds = declared_bounds(config)
    hints = typing.get_type_hints(config)
    for option, bound in bounds.items():
        default = next(f for f in dataclasses.fields(config) if f.name == option).default
        value: object = _OUTSIDE[bound]
        if isinstance(default, int) and not isinstance(default, bool):
            value = int(value)  # type: ignore[call-overload]
        if "tuple" in str(hints[option]):  # a tuple option: one element outside
            value = (1.0, value)
        with pytest.raises(EstimatorError, match=option):
            config(**{option: value})
    shown = {o.name: o.bound for o in describe_options(config)}
    assert {k for k, v in shown.items() if v} == set(bounds)


def test_declared_bounds_are_those_checked_on_the_config_itself():
    """Hf SLAM's checks cover its UFastSLAM base's options and its own cuckoo search ones; a
    config without checks declares none."""
    bounds = declared_bounds(get_method("hfslam").config_type)
    assert bounds["cso_pa"] == "fraction" and bounds["particles"] == "count"
    assert declared_bounds(get_method("dead-reckoning").config_type) == {}
