"""The one registry type: names, lazy targets, unavailable entries with their install hint."""

from __future__ import annotations

import pytest

from mobipulator.errors import InvalidValueError, MissingDependencyError
from mobipulator.planning.base import PLANNERS, make_planner
from mobipulator.registry import Registry


def test_lazy_target_is_imported_on_first_use_and_names_are_sorted() -> None:
    reg: Registry[object] = Registry("widget")
    reg.register("b", "fractions:Fraction", "a fraction")
    reg.register("a", 42, "the answer")
    assert reg.names() == ["a", "b"] == list(reg) and len(reg) == 2 and "a" in reg
    from fractions import Fraction

    assert reg.load("b") is Fraction and reg.load("a") == 42
    assert reg.describe() == [("a", "the answer", "available"), ("b", "a fraction", "available")]
    assert reg.summary() == "a: the answer; b: a fraction"


def test_unknown_duplicate_and_malformed_names_are_refused() -> None:
    reg: Registry[object] = Registry("widget")
    reg.register("a", 1)
    with pytest.raises(InvalidValueError, match=r"widget.*'nope'.*one of \['a'\]"):
        reg.load("nope")
    with pytest.raises(InvalidValueError, match="not registered yet"):
        reg.register("a", 2)
    reg.register("a", 2, replace=True)
    assert reg.load("a") == 2
    for bad in ("", " a", 3):
        with pytest.raises(InvalidValueError, match="widget name"):
            reg.register(bad, 1)  # type: ignore[arg-type]
    with pytest.raises(InvalidValueError, match="module:attribute"):
        reg.register("c", "no_colon_here")
    reg.unregister("a")
    assert "a" not in reg


def test_missing_extra_is_listed_unavailable_with_the_install_hint() -> None:
    reg: Registry[object] = Registry("solver")
    reg.register(
        "fancy",
        "not_a_module_here:Thing",
        "needs a wheel",
        requires=("not_a_module_here",),
        extra="fancy",
    )
    assert not reg.available("fancy")
    assert reg.describe() == [
        ("fancy", "needs a wheel", "unavailable: pip install 'mobipulator[fancy]'")
    ]
    with pytest.raises(
        MissingDependencyError,
        match=r"solver 'fancy' needs not_a_module_here: "
        r"pip install 'mobipulator\[fancy\]'",
    ):
        reg.load("fancy")


def test_planner_registry_serves_make_planner() -> None:
    assert {"search", "seed"} <= set(PLANNERS)
    assert type(make_planner("seed")).__name__ == "SeedPolicy"
    with pytest.raises(InvalidValueError, match=r"planner.*one of \["):
        make_planner("nope")
