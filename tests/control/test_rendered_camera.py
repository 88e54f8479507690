"""The whole chain: frames rendered from the true state, tracked by the real tracker."""

from __future__ import annotations

import numpy as np
from control_support import GAIN, OFFSET, mismatched_world, scenario

from mobipulator import se2
from mobipulator.sensing import SensingConfig
from support import require_module


def test_rendered_frames_measure_the_true_poses() -> None:
    require_module("cv2")
    from mobipulator.control.rendered_camera import (
        RenderedCamera,
        scenario_camera,
        scenario_layout,
    )

    sc = scenario("a4-corner")
    world = mismatched_world(sc, GAIN, OFFSET)
    cam = RenderedCamera(
        world, SensingConfig(rate_hz=10, latency_s=0.1), scenario_layout(sc), scenario_camera(sc)
    )
    states = {}
    frames = []
    for _ in range(25):  # 0.5 s: frames taken at 0, 0.1, ..., 0.4 s, delivered 0.1 s later
        states[round(world.time, 6)] = world.state
        frames += cam.poll()
        world.step([1.0, -0.5, 2.0, 2.5], 0.02)
    assert cam.frames_taken == 5
    assert len(frames) == 4  # the last one is still on its way
    for m in frames:
        s = states[round(m.time, 6)]  # the world when the frame was taken
        assert m.robot is not None and m.sheet is not None
        dp, da = se2.distance(m.robot, s.T_desk_robot)
        assert float(dp) < 0.002 and float(da) < np.radians(0.5)
        dp, da = se2.distance(m.sheet, s.T_desk_sheet)
        assert float(dp) < 0.001 and float(da) < np.radians(0.3)
