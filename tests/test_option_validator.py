"""The one option validator (mobipulator.errors.check_numbers / check_counts) and its users."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from mobipulator.control.executor import ExecutorOptions
from mobipulator.control.tracking import TrackingGains
from mobipulator.errors import InvalidValueError, check_counts, check_numbers
from mobipulator.planning.metrics import CostWeights
from mobipulator.planning.search import SearchOptions
from mobipulator.planning.seed_policy import SeedPolicyOptions


@dataclass
class Opts:
    a: object = 1.0
    b: object = 0


@pytest.mark.parametrize("bad", [-1e-9, float("nan"), float("inf"), True, "1", None])
def test_non_finite_negative_or_not_a_number_is_refused(bad: object) -> None:
    with pytest.raises(InvalidValueError) as info:
        check_numbers(Opts(a=bad), ("a", "b"), prefix="x.", note=" (SI units)")
    assert info.value.field == "x.a" and "a finite number >= 0 (SI units)" in str(info.value)
    with pytest.raises(InvalidValueError, match="a finite number > 0"):
        check_numbers(Opts(), ("a", "b"), positive=True)  # b = 0 is not > 0
    check_numbers(Opts(), ("a", "b"))  # 1.0 and 0 are >= 0


def test_counts() -> None:
    check_counts(Opts(b=3), ("b",), low=3)
    for bad in (2, 3.0, True):
        with pytest.raises(InvalidValueError, match=r"seed\.b.*an integer >= 3"):
            check_counts(Opts(b=bad), ("b",), low=3, prefix="seed.")


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: ExecutorOptions(settle_s=-1.0), "settle_s"),
        (lambda: ExecutorOptions(max_replans=-1), "max_replans"),
        (lambda: TrackingGains(kx=float("nan")), "tracking.kx"),
        (lambda: CostWeights(switch=-2.0), "weights.switch"),
        (lambda: SearchOptions(extra_expansions=True), "extra_expansions"),
        (lambda: SeedPolicyOptions(cusp_cost=-0.5), "seed.cusp_cost"),
    ],
)
def test_the_options_dataclasses_use_it(make: object, field: str) -> None:
    with pytest.raises(InvalidValueError) as info:
        make()  # type: ignore[operator]
    assert info.value.field == field
