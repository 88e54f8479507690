"""Benchmark: tracking accuracy and speed; the sheet by its tags and by its outline, side by side.

Run: .venv/bin/python benchmarks/camera.py [--frames N] [--write FILE.md]

Seeded synthetic frames (mobipulator.perception.render) of examples/camera.toml: 1280 x 960, a
1.2 x 0.8 m wood-grain desk with four light objects on it, f = 800 px with k1 = -0.05, the robot
(50 mm tag, 5 cm up) standing on an A4 sheet anywhere on the desk (its plate covers part of the
sheet's outline). Set-ups: the camera 1 m up looking straight down, and 1 m up tilted by 0.3 rad;
"moderate" is blur sigma 1 px, noise 4 grey levels, a 30 % lighting gradient; "heavy" is blur
sigma 1.5 px and a 3 px motion streak, "very heavy" blur sigma 2 px and a 4 px streak (where the
sheet's 40 mm tags stop being read).

Every scene (robot and sheet poses, desk, camera, noise seed) is rendered twice: the sheet with
the layout's four 40 mm tags, and the same sheet without tags, half of the pages printed (every
other frame a letter of text lines or a drawing). The tag rows track the first (four detectors);
"tags + outline" tracks it with ``[scene] sheet_outline = true``; the outline rows track the
second with a layout without sheet tags: with no prior (each frame on its own: heading modulo a
half turn, errors taken so), and with a prior 2 mm and 0.5 deg off the truth, as the previous
frame of a video or the closed loop's estimate would give (the heading then fully known). A
last table tracks a light desk (grey 236 under a 240 page: no contrast), where the outline
must give no sheet. One core (OpenCV and the AprilTag library limited to one thread), one
tracker per row and set-up as for a fixed camera's video. Errors are against the rendered
truth: 95th percentile of position [mm] and angle [deg] over the frames where the pose was
reported; "wrong" counts poses reported more than 3 mm or 1 deg off. Time is the median of
track() per frame (the whole frame: desk, robot and sheet; not rendering): CPU time of this
process and wall time; frames/s is from the CPU time.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mobipulator import __version__, se2
from mobipulator.perception.camera import overhead_camera
from mobipulator.perception.detect import AprilTagDetector, Detector, OpenCVDetector
from mobipulator.perception.layout import load_layout
from mobipulator.perception.render import RenderOptions, SyntheticCamera, random_state
from mobipulator.perception.tracker import Tracker
from mobipulator.state import State

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "examples" / "camera.toml"
DESK = np.array([1.2, 0.8])
WRONG_MM, WRONG_DEG = 3.0, 1.0
SCENE = {"wood_grain": 12.0, "desk_objects": 4}

SETUPS = [
    ("1 m, straight down", 1.0, 0.0),
    ("1 m, tilted 0.3 rad", 1.0, 0.3),
]
CONDITIONS = [
    ("moderate", {"blur_sigma_px": 1.0, "noise_sigma": 4.0, "gradient": 0.3}),
    (
        "heavy",
        {
            "blur_sigma_px": 1.5,
            "noise_sigma": 4.0,
            "gradient": 0.3,
            "motion_blur_px": 3.0,
            "motion_blur_angle": 0.7,
        },
    ),
    (
        "very heavy",
        {
            "blur_sigma_px": 2.0,
            "noise_sigma": 4.0,
            "gradient": 0.3,
            "motion_blur_px": 4.0,
            "motion_blur_angle": 0.7,
        },
    ),
]
#: The untagged page of frame i: PRINTS[i % 4] (half of the pages printed).
PRINTS = ("none", "text", "none", "drawing")


def detectors() -> list[tuple[str, Callable[[str], Detector]]]:
    """Name and maker (a fresh detector per set-up: the OpenCV ones adapt to the tag size)."""
    return [
        ("OpenCV aruco + edge refit (default)", lambda f: OpenCVDetector(f, "edges")),
        ("OpenCV aruco, contour", lambda f: OpenCVDetector(f, "contour")),
        ("OpenCV aruco, subpix", lambda f: OpenCVDetector(f, "subpix")),
        ("pupil-apriltags, decimate 2", lambda f: AprilTagDetector(f, decimate=2.0, threads=1)),
    ]


@dataclass
class Row:
    """One method over the frames of one set-up and condition."""

    robot: list[tuple[float, float]]
    sheet: list[tuple[float, float]]
    cpu: list[float]
    wall: list[float]
    wrong: int = 0


def errors(
    measured: np.ndarray | None, truth: np.ndarray, half_turn: bool = False
) -> tuple[float, float] | None:
    if measured is None:
        return None
    d = measured - truth
    a = float(se2.wrap_angle(d[2]))
    if half_turn:
        a = (a + math.pi / 2) % math.pi - math.pi / 2
    return 1000.0 * float(np.hypot(d[0], d[1])), math.degrees(abs(a))


def p95(rows: list[tuple[float, float]], k: int) -> str:
    if not rows:
        return "-"
    return f"{np.percentile([r[k] for r in rows], 95):.2f}"


def run(
    tracker: Tracker,
    frames: list[tuple[State, np.ndarray]],
    prior: Callable[[State], np.ndarray | None] | None = None,
) -> Row:
    row = Row([], [], [], [])
    for state, img in frames:
        given = None if prior is None else prior(state)
        tracker.previous_sheet = None  # unrelated frames: no previous frame
        t, c0 = time.perf_counter(), time.process_time()
        r = tracker.track(img, sheet_prior=given)
        row.cpu.append(time.process_time() - c0)
        row.wall.append(time.perf_counter() - t)
        er = errors(r.robot, state.T_desk_robot)
        es = errors(r.sheet, state.T_desk_sheet, half_turn=r.sheet_symmetry == "half-turn")
        if er is not None:
            row.robot.append(er)
        if es is not None:
            row.sheet.append(es)
            row.wrong += es[0] > WRONG_MM or es[1] > WRONG_DEG
    return row


def line(setup: str, cond: str, sheet: str, name: str, row: Row, n: int) -> str:
    cpu_ms = 1000.0 * statistics.median(row.cpu)
    ms = 1000.0 * statistics.median(row.wall)
    return (
        f"| {setup} | {cond} | {sheet} | {name} | {len(row.robot)}/{n} | {len(row.sheet)}/{n} | "
        f"{row.wrong} | {p95(row.robot, 0)} | {p95(row.robot, 1)} | {p95(row.sheet, 0)} | "
        f"{p95(row.sheet, 1)} | {cpu_ms:.1f} | {ms:.1f} | {1000.0 / max(cpu_ms, 1e-3):.1f} |"
    )


def near_truth(state: State) -> np.ndarray:
    """A prior 2 mm and 0.5 deg off the true sheet (a previous frame, an estimate)."""
    return np.asarray(state.T_desk_sheet) + np.array([0.0014, -0.0014, math.radians(0.5)])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per set-up and condition")
    ap.add_argument("--write", metavar="FILE.md", help="also write the table as Markdown")
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    tagged = load_layout(LAYOUT)
    assert tagged.camera is not None
    plain = replace(tagged, sheet=())
    both = replace(tagged, sheet_outline=True)
    lines = ["# Benchmark: overhead-camera tracking, the sheet by its tags and by its outline", ""]
    lines.append(
        f"Command: `python benchmarks/camera.py --frames {args.frames} "
        "--write benchmarks/results-camera.md`"
    )
    header = [
        "| set-up | images | sheet | method | robot found | sheet found | wrong | robot p95 mm | "
        "robot p95 deg | sheet p95 mm | sheet p95 deg | CPU ms/frame | wall ms/frame | "
        "frames/s (CPU) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        "",
        "Goals, 95th percentile. Issue 9 (tags): sheet 1 mm / 0.3 deg, robot 2 mm / 0.5 deg, "
        ">= 15 frames/s on one core. Issue 20 (outline): 0.5 mm / 0.2 deg at moderate blur, "
        "1 mm / 0.4 deg at heavy blur with the sheet found in every frame, >= 60 frames/s for "
        "the whole frame, no wrong pose. Outline without a prior: heading error modulo a half "
        "turn (the reported candidate is the one in (-pi/2, pi/2]).",
        "",
        *header,
    ]
    render_times = []
    light_frames: list[tuple[State, np.ndarray]] = []
    for s, (setup, height, tilt) in enumerate(SETUPS):
        camera = overhead_camera(tagged.camera, DESK / 2, height, tilt=tilt)
        base = RenderOptions(**SCENE, texture_seed=s)  # type: ignore[arg-type]
        painted_tags = SyntheticCamera(tagged, camera, base)
        painted_pages = {
            k: SyntheticCamera(plain, camera, replace(base, sheet_print=k))
            for k in sorted(set(PRINTS))
        }
        for c, (cond, blur) in enumerate(CONDITIONS):
            opts = replace(base, **blur)  # type: ignore[arg-type]
            synth_tags = painted_tags.degraded(opts)
            synth_pages = {
                k: p.degraded(replace(opts, sheet_print=k)) for k, p in painted_pages.items()
            }
            rng = np.random.default_rng(1000 * s + c)
            with_tags, pages = [], []
            for i in range(args.frames):
                state = random_state(rng, DESK, tagged.scene.sheet_size)
                seed = int(rng.integers(2**31))
                t = time.perf_counter()
                with_tags.append((state, synth_tags.render(state, np.random.default_rng(seed))))
                render_times.append(time.perf_counter() - t)
                page = synth_pages[PRINTS[i % len(PRINTS)]]
                pages.append((state, page.render(state, np.random.default_rng(seed))))
            if c == 0:
                dull = replace(opts, desk_gray=236.0)
                synth_light = SyntheticCamera(plain, camera, dull)
                light_frames += [
                    (st, synth_light.render(st, np.random.default_rng(k)))
                    for k, (st, _) in enumerate(pages)
                ]
            n = args.frames
            for name, make in detectors():
                tracker = Tracker(tagged)
                tracker.detector = make(tagged.family)
                row = run(tracker, with_tags)
                lines.append(line(setup, cond, "4 tags", name, row, n))
                print(lines[-1], file=sys.stderr, flush=True)
            row = run(Tracker(both), with_tags)
            lines.append(line(setup, cond, "4 tags", "tags + outline (default detector)", row, n))
            print(lines[-1], file=sys.stderr, flush=True)
            for name, prior in (
                ("outline, no prior", None),
                ("outline, prior 2 mm / 0.5 deg off", near_truth),
            ):
                row = run(Tracker(plain), pages, prior)
                lines.append(line(setup, cond, "no tags, half printed", name, row, n))
                print(lines[-1], file=sys.stderr, flush=True)
    lines += [
        "",
        "A light desk (grey 236, the page 240; moderate blur; both set-ups): the outline must "
        "give no sheet.",
        "",
        *header,
    ]
    for name, prior in (("outline, no prior", None), ("outline, prior at the truth", _truth)):
        row = run(Tracker(plain), light_frames, prior)
        lines.append(
            line("both", "moderate", "light desk", name, row, len(light_frames)).replace(
                "| both |", "| both set-ups |"
            )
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


def _truth(state: State) -> np.ndarray:
    return np.asarray(state.T_desk_sheet, dtype=float)


if __name__ == "__main__":
    sys.exit(main())
