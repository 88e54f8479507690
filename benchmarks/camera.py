"""Benchmark: tracking accuracy and speed, OpenCV's ArucoDetector against pupil-apriltags.

Run: .venv/bin/python benchmarks/camera.py [--frames N] [--write FILE.md]

Seeded synthetic frames (mobipulator.perception.render) of examples/camera.toml: 1280 x 960, a
1.2 x 0.8 m desk, f = 800 px with k1 = -0.05, the robot (50 mm tag, 5 cm up) standing on an A4
sheet (four 40 mm tags) anywhere on the desk. Set-ups: the camera 1 m up looking straight down,
and 1 m up tilted by 0.3 rad; "moderate" is blur sigma 1 px, noise 4 grey levels, a 30 %
lighting gradient; "heavy" is blur sigma 1.5 px and a 3 px motion streak, "very heavy" blur
sigma 2 px and a 4 px streak (where the sheet's 40 mm tags stop being read). Every detector tracks
the same frames in the same run, on one core (OpenCV and the AprilTag library limited to one
thread), one tracker per detector and set-up as for a fixed camera's video. Errors are against
the rendered truth: 95th percentile of position [mm] and angle [deg] over the frames where the
pose was reported. Time is the median of track() per frame (detection and geometry, not
rendering): CPU time of this process (what one core costs, whatever else the machine runs) and
wall time; frames/s is from the CPU time.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mobipulator import __version__, se2
from mobipulator.perception.camera import overhead_camera
from mobipulator.perception.detect import AprilTagDetector, Detector, OpenCVDetector
from mobipulator.perception.layout import load_layout
from mobipulator.perception.render import RenderOptions, SyntheticCamera, random_state
from mobipulator.perception.tracker import Tracker

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "examples" / "camera.toml"
DESK = np.array([1.2, 0.8])

SETUPS = [
    ("1 m, straight down", 1.0, 0.0),
    ("1 m, tilted 0.3 rad", 1.0, 0.3),
]
CONDITIONS = [
    ("moderate", RenderOptions(blur_sigma_px=1.0, noise_sigma=4.0, gradient=0.3)),
    (
        "heavy",
        RenderOptions(
            blur_sigma_px=1.5,
            noise_sigma=4.0,
            gradient=0.3,
            motion_blur_px=3.0,
            motion_blur_angle=0.7,
        ),
    ),
    (
        "very heavy",
        RenderOptions(
            blur_sigma_px=2.0,
            noise_sigma=4.0,
            gradient=0.3,
            motion_blur_px=4.0,
            motion_blur_angle=0.7,
        ),
    ),
]


def detectors() -> list[tuple[str, Callable[[str], Detector]]]:
    """Name and maker (a fresh detector per set-up: the OpenCV ones adapt to the tag size)."""
    return [
        ("OpenCV aruco + edge refit (default)", lambda f: OpenCVDetector(f, "edges")),
        ("OpenCV aruco, contour", lambda f: OpenCVDetector(f, "contour")),
        ("OpenCV aruco, subpix", lambda f: OpenCVDetector(f, "subpix")),
        ("pupil-apriltags, decimate 2", lambda f: AprilTagDetector(f, decimate=2.0, threads=1)),
    ]


def errors(measured: np.ndarray | None, truth: np.ndarray) -> tuple[float, float] | None:
    if measured is None:
        return None
    d = measured - truth
    return 1000.0 * float(np.hypot(d[0], d[1])), float(np.degrees(abs(se2.wrap_angle(d[2]))))


def p95(rows: list[tuple[float, float]], k: int) -> str:
    if not rows:
        return "-"
    return f"{np.percentile([r[k] for r in rows], 95):.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per set-up and condition")
    ap.add_argument("--write", metavar="FILE.md", help="also write the table as Markdown")
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    layout = load_layout(LAYOUT)
    assert layout.camera is not None
    lines = ["# Benchmark: overhead-camera tracking, OpenCV against pupil-apriltags", ""]
    lines.append(
        f"Command: `python benchmarks/camera.py --frames {args.frames} "
        "--write benchmarks/results-camera.md`"
    )
    lines += [
        "",
        "Goals (issue 9, 95th percentile): sheet 1 mm / 0.3 deg, robot 2 mm / 0.5 deg, "
        ">= 15 frames/s on one core.",
        "",
        "| set-up | images | detector | robot found | sheet found | robot p95 mm | "
        "robot p95 deg | sheet p95 mm | sheet p95 deg | CPU ms/frame | wall ms/frame | "
        "frames/s (CPU) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    render_times = []
    for s, (setup, height, tilt) in enumerate(SETUPS):
        camera = overhead_camera(layout.camera, DESK / 2, height, tilt=tilt)
        for c, (cond, opts) in enumerate(CONDITIONS):
            synth = SyntheticCamera(layout, camera, opts)
            rng = np.random.default_rng(1000 * s + c)
            frames = []
            for _ in range(args.frames):
                state = random_state(rng, DESK, layout.scene.sheet_size)
                t = time.perf_counter()
                frames.append((state, synth.render(state, rng)))
                render_times.append(time.perf_counter() - t)
            for name, make in detectors():
                tracker = Tracker(layout)
                tracker.detector = make(layout.family)
                robot, sheet, times, cpu = [], [], [], []
                for state, img in frames:
                    t, c0 = time.perf_counter(), time.process_time()
                    r = tracker.track(img)
                    cpu.append(time.process_time() - c0)
                    times.append(time.perf_counter() - t)
                    er = errors(r.robot, state.T_desk_robot)
                    es = errors(r.sheet, state.T_desk_sheet)
                    if er is not None:
                        robot.append(er)
                    if es is not None:
                        sheet.append(es)
                ms = 1000.0 * statistics.median(times)
                cpu_ms = 1000.0 * statistics.median(cpu)
                n = len(frames)
                lines.append(
                    f"| {setup} | {cond} | {name} | {len(robot)}/{n} | {len(sheet)}/{n} | "
                    f"{p95(robot, 0)} | {p95(robot, 1)} | {p95(sheet, 0)} | {p95(sheet, 1)} | "
                    f"{cpu_ms:.1f} | {ms:.1f} | {1000.0 / max(cpu_ms, 1e-3):.1f} |"
                )
                print(lines[-1], file=sys.stderr, flush=True)
    lines += [
        "",
        f"Rendering (not in the times above): median {1000 * statistics.median(render_times):.0f}"
        " ms a frame.",
        f"mobipulator {__version__}, Python {platform.python_version()}, numpy {np.__version__}, "
        f"OpenCV {cv2.__version__}, {platform.machine()} {platform.system()}; "
        f"{args.frames} seeded frames per set-up and condition.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        Path(args.write).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
