"""The frame gate (control/gating.py): one-frame jumps dropped, real moves kept one frame late,
a run of disagreeing jumps a camera fault."""

from __future__ import annotations

import numpy as np
import pytest

from mobipulator.control.gating import FrameGate, GateOptions
from mobipulator.control.sensor import Measurement
from mobipulator.errors import InvalidValueError


def _m(t: float, robot: list[float] | None, sheet: list[float] | None) -> Measurement:
    r = None if robot is None else np.array(robot)
    s = None if sheet is None else np.array(sheet)
    return Measurement(t, r, s, 5e-4, 5e-3)


def test_one_frame_jump_is_dropped_and_the_rest_of_its_frame_kept() -> None:
    gate = FrameGate()
    assert len(gate.push(_m(0.0, [0.3, 0.3, 0.0], [0.4, 0.3, 0.0])).ready) == 1
    held = gate.push(_m(0.1, [0.3, 0.3, 0.0], [0.42, 0.3, 0.0]))  # sheet 2 cm off
    assert held.ready == ()  # held back until the next frame says
    out = gate.push(_m(0.2, [0.301, 0.3, 0.0], [0.4005, 0.3, 0.0]))
    assert out.outliers == ((0.1, "sheet"),)
    assert [m.time for m in out.ready] == [0.1, 0.2]
    first = out.ready[0]
    assert first.sheet is None and first.robot is not None  # the robot pose of it is fused
    assert out.faults == () and gate.faults == 0


def test_a_real_move_is_confirmed_by_the_next_frame() -> None:
    gate = FrameGate()
    gate.push(_m(0.0, [0.3, 0.3, 0.0], None))
    assert gate.push(_m(0.1, [0.315, 0.3, 0.0], None)).ready == ()  # a 15 mm slip
    out = gate.push(_m(0.2, [0.316, 0.3, 0.0], None))
    assert out.outliers == ()
    assert [m.time for m in out.ready] == [0.1, 0.2]
    assert out.ready[0].robot is not None


def test_a_run_of_disagreeing_jumps_is_one_camera_fault() -> None:
    gate = FrameGate()
    gate.push(_m(0.0, [0.3, 0.3, 0.0], None))
    faults = []
    for k in range(1, 8):
        a = 2.4 * k  # 6 cm off (further than the robot moves in 0.7 s), each far from the last
        out = gate.push(_m(0.1 * k, [0.3 + 0.06 * np.cos(a), 0.3 + 0.06 * np.sin(a), 0.0], None))
        faults += out.faults
        assert all(m.robot is None for m in out.ready)
    assert faults == [(pytest.approx(0.3), "robot")]
    assert gate.faults == 1
    # The camera agrees with itself again: poses fused, the fault over.
    out = gate.push(_m(0.8, [0.3, 0.3, 0.0], None))
    assert out.ready[-1].robot is not None and not gate.in_fault["robot"]


def test_a_lost_pose_does_not_confirm_a_suspect() -> None:
    gate = FrameGate()
    gate.push(_m(0.0, [0.3, 0.3, 0.0], [0.4, 0.3, 0.0]))
    gate.push(_m(0.1, [0.3, 0.3, 0.0], [0.42, 0.3, 0.0]))
    out = gate.push(_m(0.2, [0.3, 0.3, 0.0], None))
    assert out.ready[0].sheet is None and out.ready[0].robot is not None


def test_options_are_checked() -> None:
    with pytest.raises(InvalidValueError, match=r"gate\.fault_after"):
        GateOptions(fault_after=1)
