"""Render what the overhead camera sees for a few robot and sheet poses, track them, print errors.

Run: python examples/camera_tracking.py  (needs the camera extra: pip install 'mobipulator[camera]')

The synthetic camera knows the truth, so the tracker's error is printed next to its poses. The
layout is examples/camera.toml: six desk tags, one on the robot's plate 5 cm up, four on an A4
sheet; the camera is 1 m above the desk's centre, tilted by 0.2 rad.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mobipulator import se2
from mobipulator.perception import SyntheticCamera, Tracker, load_layout, overhead_camera
from mobipulator.perception.render import RenderOptions, random_state

HERE = Path(__file__).resolve().parent


def main() -> None:
    layout = load_layout(HERE / "camera.toml")
    assert layout.camera is not None and layout.scene.desk_size is not None
    desk = layout.scene.desk_size
    camera = overhead_camera(layout.camera, desk / 2, height=1.0, tilt=0.2)
    synth = SyntheticCamera(layout, camera, RenderOptions(blur_sigma_px=1.0, noise_sigma=4.0))
    tracker = Tracker(layout)
    rng = np.random.default_rng(7)
    print("frame  robot error [mm, deg]   sheet error [mm, deg]   tags (desk/robot/sheet)")
    for k in range(4):
        state = random_state(rng, desk, layout.scene.sheet_size)
        result = tracker.track(synth.render(state, rng), time=0.1 * k)
        cells = []
        for measured, truth in (
            (result.robot, state.T_desk_robot),
            (result.sheet, state.T_desk_sheet),
        ):
            if measured is None:
                cells.append("not measured".ljust(22))
                continue
            d = measured - truth
            err_mm = 1000 * math.hypot(d[0], d[1])
            err_deg = math.degrees(abs(float(se2.wrap_angle(d[2]))))
            cells.append(f"{err_mm:6.2f} mm {err_deg:5.2f} deg".ljust(22))
        seen = "/".join(str(len(result.seen[r])) for r in ("desk", "robot", "sheet"))
        print(f"{k:5d}  {cells[0]}   {cells[1]}   {seen}")
        if result.reason:
            print(f"       {result.reason}")


if __name__ == "__main__":
    main()
