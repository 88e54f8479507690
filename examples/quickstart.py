"""Quickstart: build a robot, compute twists, step the exact model, check constraints, simulate.

Run: .venv/bin/python examples/quickstart.py [OUTPUT_FOLDER]   (default out/quickstart)
Headless: writes the trajectory plot as a PNG and prints what happened.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from mobipulator import se2
from mobipulator.constraints import clearances, is_valid
from mobipulator.kinematics import robot_twist, sheet_twist_at_robot, step
from mobipulator.maneuvers import parallel_park
from mobipulator.robot import Robot
from mobipulator.scenario import default_scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import simulate
from mobipulator.viz.plot import save_trajectory_plot


def main(out: Path) -> int:
    # The seed paper's build: axles 12 cm apart, 9 cm track, 1 inch wheels.
    robot = Robot(half_length=0.06, half_width=0.045, wheel_radius=0.0127)

    # Wheel speeds w1..w4 [rad/s]: hands (front) 1, 2; feet (rear) 3, 4.
    w = np.array([1.0, 0.0, 1.0, 0.0])  # "translate-right": the sheet slides to the right
    print("robot twist over the desk (u, v, omega):", robot_twist(robot, w))
    print("sheet twist at R (VRx, VRy, Om_P):      ", sheet_twist_at_robot(robot, w))

    # The state is (T_desk_robot, T_sheet_robot); the sheet's pose on the desk follows from it.
    sc = default_scenario()
    T, S = sc.robot_start, sc.shape_start
    T1, S1 = step(robot, T, S, w, 0.5)  # exact for constant wheel speeds
    print("sheet moved from", sc.sheet_start, "to", se2.compose(T1, se2.inverse(S1)))

    # Signed clearances in metres: negative means violated, by that depth.
    c = clearances(sc.world, robot, T1, S1)
    print(f"hand 2 clearance after the step: {float(c['hand_on_sheet_2']):.4f} m")
    print("valid:", bool(is_valid(sc.world, robot, T1, S1)))

    # A schedule: carry the sheet 3 cm, then parallel park the robot 5 mm to the side.
    plan = Plan(
        robot,
        (
            Segment(np.array([0.0, 0.0, 2.0, 2.0]), 1.2, "carry"),
            *parallel_park(robot, w=2.0, T=1.0, d=-0.03),
        ),
    )
    result = simulate(sc, plan)
    print("status:", result.status, "after", round(result.end_time, 3), "s")
    print("final sheet pose:", se2.wrap_pose(result.final.T_desk_sheet))
    png = save_trajectory_plot(result, out / "trajectory.png")
    print("plot:", png)
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/quickstart")))
