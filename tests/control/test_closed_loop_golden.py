"""The closed loop's roles and grouped options: a seeded run is the same to the last bit whether
its options are given by their flat names in another process or as nested groups here; every
flat option name still reads, writes and is checked as before.

closed_loop_fingerprint.py also compares this code with another revision (docs/layout.md,
"Changing the closed loop without changing its behaviour").
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import pytest
from closed_loop_fingerprint import CASES, fingerprint
from control_support import GAIN, OFFSET, mismatched_world, scenario

from mobipulator.control.executor import (
    CorrectionOptions,
    ExecutorOptions,
    ReplanOptions,
    TrackingOptions,
    run_closed_loop,
)
from mobipulator.control.options import FLAT_NAMES, GROUPS
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.control.tracking import TrackingGains
from mobipulator.errors import InvalidValueError

HERE = Path(__file__).resolve().parent

#: Every option ExecutorOptions had as a flat field before it was grouped (its public names).
FLAT_BEFORE = (
    "control_step_s plan_budget_s replan_budget_s max_replans replan_progress_m "
    "max_total_replans radius_growth radius_scale_max speed_fraction plan_margin_m "
    "tube_position_m tube_angle_rad safety_sigmas uncertainty_bound_m uncertainty_bound_rad "
    "camera_timeout_s settle_s finish_tolerance max_corrections correction_radius_m "
    "correction_angle_rad correction_speed min_move_s correction_moves slip_check predict_slip "
    "slip_tolerance hand_side_tolerance hand_max_slide_m hand_max_turn_rad correction_room_m "
    "skid_std_fraction correction_gain_max warm_start max_rejoins_in_a_row max_time_s "
    "identify_servos identification gate_frames gate honest_finish finish_sigmas finish_frames "
    "finish_waits retreat recover_start tracking estimator planner budget_kind wall_cap_s "
    "planner_name"
).split()


def test_flat_options_in_another_process_match_nested_groups_here(tmp_path: Path) -> None:
    """closed_loop_fingerprint's case "mismatch-four-wheel-warm" (flat names: four-wheel
    corrections, warm replans, a narrow tube) run in a fresh process, against the same run
    here with the options built as nested groups."""
    name = "mismatch-four-wheel-warm"
    out = tmp_path / "flat.json"
    env = {**os.environ, "PYTHONPATH": str(HERE.parents[1] / "src")}
    # The other process runs while this one does (two cores: half the wall time).
    other = subprocess.Popen(
        [sys.executable, str(HERE / "closed_loop_fingerprint.py"), str(out), name], env=env
    )
    nested = ExecutorOptions(
        corrector=CorrectionOptions(correction_moves="four-wheel"),
        replanner=ReplanOptions(warm_start=True),
        tracker=TrackingOptions(tube_position_m=0.0025),
    )
    sc = scenario("a5-open")
    world = mismatched_world(sc, GAIN, OFFSET)
    here = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), nested)
    assert other.wait(timeout=300) == 0
    flat = json.loads(out.read_text())[name]
    assert json.loads(json.dumps(fingerprint(here))) == flat
    assert flat["result"]["status"] == "exact"
    assert {e["kind"] for e in flat["result"]["events"]} >= {"plan", "correction", "done"}
    assert any("four-wheel" in e["detail"] for e in flat["result"]["events"])
    assert name in CASES


#: Options added since the grouping (each in one group, with a flat name too).
ADDED_SINCE = (
    "first_sight_s",
    "still_waits",
    "still_wait_s",
    "still_share",
)


def test_every_flat_name_belongs_to_one_group() -> None:
    expected = set(FLAT_BEFORE) - {"control_step_s", "settle_s"} | set(ADDED_SINCE)
    assert sorted(FLAT_NAMES) == sorted(expected)
    pairs = list(FLAT_NAMES.values())
    assert len(set(pairs)) == len(pairs)
    for group, attr in pairs:
        assert attr in {f.name for f in fields(GROUPS[group])}


def test_flat_names_construct_read_and_replace() -> None:
    o = ExecutorOptions(max_replans=3, tube_position_m=0.01, tracking=TrackingGains(kx=2.0))
    assert o.replanner.max_replans == 3 and o.max_replans == 3
    assert o.tracker.tube_position_m == 0.01 and o.tracker.gains.kx == 2.0
    assert o.tracking is o.tracker.gains
    assert o == ExecutorOptions(
        replanner=ReplanOptions(max_replans=3),
        tracker=TrackingOptions(tube_position_m=0.01, gains=TrackingGains(kx=2.0)),
    )
    r = replace(o, warm_start=True, control_step_s=0.01)
    assert r.replanner.warm_start and r.replanner.max_replans == 3 and r.control_step_s == 0.01
    assert r.tracker == o.tracker and o.warm_start is False  # the original is unchanged
    # A flat name over a given group changes that field only.
    g = ExecutorOptions(replanner=ReplanOptions(max_replans=5), warm_start=True)
    assert (g.max_replans, g.warm_start) == (5, True)
    for name in FLAT_BEFORE:
        assert getattr(ExecutorOptions(), name) == getattr(ExecutorOptions(), name)
    assert pickle.loads(pickle.dumps(o)) == o


def test_wrong_names_and_values_are_refused_naming_the_flat_option() -> None:
    with pytest.raises(TypeError, match="max_replan"):
        ExecutorOptions(max_replan=3)
    with pytest.raises(AttributeError, match="nope"):
        ExecutorOptions().nope  # noqa: B018
    for name, bad in (
        ("settle_s", -1.0),
        ("max_replans", -1),
        ("correction_speed", 0.0),
        ("finish_frames", 1.5),
        ("uncertainty_bound_m", float("nan")),
        ("plan_budget_s", 4000.0),
        ("max_time_s", 0.0),
    ):
        with pytest.raises(InvalidValueError, match=name):
            ExecutorOptions(**{name: bad})
    with pytest.raises(InvalidValueError, match="replanner"):
        ExecutorOptions(replanner=TrackingOptions())  # type: ignore[arg-type]
