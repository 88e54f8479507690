"""The console's camera view: what a frame under the drawing costs, beside the tracker's frame.

For frames of the default scenario at its start, moved a little each frame, rendered by its
overhead camera (1280 x 960, the ``render``
sensor's), it times

- the camera thread's part, :meth:`mobipulator.console.camera_view.CameraView.offer` (a
  reference kept, or the frame dropped by the 5-per-second throttle): the control loop and
  the robot's camera thread pay only this;
- the first request of a frame (served at most 5 times a second, off the event loop): the
  rectification onto the desk (:func:`mobipulator.perception.desk_view.rectify_to_desk`, 640 px)
  and the JPEG encoding;

against the peer measured on the same frames in the same run: the tracker on one frame (what
every camera frame costs anyway). Medians over the frames.

Run: ``nice -n 10 .venv/bin/python benchmarks/camera_view.py`` (about 10 s); a test runs it at
a tiny size.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="frames timed")
    args = parser.parse_args(argv)

    from mobipulator.console.camera_view import CameraView
    from mobipulator.control.rendered_camera import scenario_camera, scenario_layout
    from mobipulator.perception.desk_view import DeskRaster, encode_jpeg, rectify_to_desk
    from mobipulator.perception.render import SyntheticCamera
    from mobipulator.perception.tracker import TrackedFrame, Tracker
    from mobipulator.scenario import default_scenario
    from mobipulator.state import State

    sc = default_scenario()
    camera = scenario_camera(sc)
    layout = scenario_layout(sc).with_camera(camera.intrinsics)
    synth = SyntheticCamera(layout, camera)
    tracker = Tracker(layout)
    rng = np.random.default_rng(0)
    desk = (float(sc.world.desk_size[0]), float(sc.world.desk_size[1]))
    raster = DeskRaster.fit(desk, 640)
    track_s, offer_s, rectify_s, encode_s, sizes = [], [], [], [], []
    view = CameraView()
    for k in range(args.frames):
        # The task's start, moved a little each frame (robot and sheet together).
        robot = np.asarray(sc.robot_start, dtype=float) + rng.normal(0, [0.01, 0.01, 0.05])
        state = State(robot, sc.shape_start)
        image = synth.render(state, rng)
        t0 = time.perf_counter()
        result = tracker.track(image, float(k))
        track_s.append(time.perf_counter() - t0)
        frame = TrackedFrame(float(k), image, result, layout, 0.0)
        t0 = time.perf_counter()
        view.offer(frame)
        offer_s.append(time.perf_counter() - t0)
        if result.camera_pose is None or result.intrinsics is None:
            continue
        t0 = time.perf_counter()
        top = rectify_to_desk(image, result.intrinsics, result.camera_pose, raster)
        t1 = time.perf_counter()
        data = encode_jpeg(top)
        t2 = time.perf_counter()
        rectify_s.append(t1 - t0)
        encode_s.append(t2 - t1)
        sizes.append(len(data))
    med = statistics.median
    print(f"load average at the end: {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    print(f"{args.frames} frames of 1280 x 960, {len(rectify_s)} placed; served {raster.width} x "
          f"{raster.height} px")  # fmt: skip
    print("| what | median per frame | peer in the same run |")
    print("|---|---|---|")
    peer = f"the tracker on the frame: {1000 * med(track_s):.1f} ms"
    print(f"| camera thread: CameraView.offer | {1e6 * med(offer_s):.1f} us | {peer} |")
    if rectify_s:
        both = [a + b for a, b in zip(rectify_s, encode_s, strict=True)]
        print(
            f"| a frame's first request: rectify + JPEG | {1000 * med(both):.1f} ms "
            f"(rectify {1000 * med(rectify_s):.1f}, JPEG {1000 * med(encode_s):.1f}; "
            f"{med(sizes) / 1000:.0f} kB) | {peer} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
