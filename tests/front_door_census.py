"""Census of hostile inputs to the camera, markers, calibration and campaign commands.

    PYTHONPATH=src python tests/front_door_census.py [--only CLASS] [--out FILE.md]

Each case is one command line run as a subprocess (a 20 s deadline, 3 GiB of address space)
in a fresh folder, with the files it needs made there; it is **handled** when it ends in exit
2 with one line ``mobipulator CMD: error: ...`` on stderr (no traceback, no ``libpng``,
no RuntimeWarning) and every file it must not touch is byte for byte as before, or when it is
a case that may run (``runs``) and does so with exit 0 or 1 in time and a quiet stderr.
Anything else is **mishandled**: a signal (SIGSEGV), the deadline, MemoryError, a traceback,
several lines, a changed or torn protected file. The table printed (and written with --out)
has one row per case, then the counts per class. ``issue 24``'s note quotes the counts of this
script run against the code before and after the change.

The cases are the issue's examples and fresh samples of each class; the fuzz and signal tests
(tests/test_fuzz_camera_campaign.py, tests/test_signals.py) are the ones CI runs.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import signal
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYOUT_TEXT = (ROOT / "examples" / "camera.toml").read_text()
SCENARIO_TEXT = (ROOT / "scenarios" / "a4-carry.toml").read_text()
NO_CAMERA_LAYOUT = LAYOUT_TEXT[LAYOUT_TEXT.index("[markers]") :]
DEADLINE_S = 20.0
MEMORY_BYTES = 3 << 30


@dataclass
class Case:
    """One hostile command line.

    Attributes:
        cls: the issue's class (crash, memory, budget, traceback, files, hang, nonsense, noise).
        name: what it is.
        argv: the command line after ``mobipulator`` (``{d}`` is the case's folder), or a
            Python snippet when ``python`` is set.
        make: writes the files the case needs into the folder.
        keep: files (relative to the folder) that must be unchanged afterwards.
        runs: the case may succeed (exit 0 or 1) instead of exit 2, within the deadline.
        signal_after: send this signal after so many seconds (signal cases).
        max_s: the case must end within this many seconds (a budget).
    """

    cls: str
    name: str
    argv: list[str]
    make: Callable[[Path], None] = lambda d: None
    keep: list[str] = field(default_factory=list)
    runs: bool = False
    python: bool = False
    signal_after: tuple[int, float] | None = None
    max_s: float = DEADLINE_S


# --- files the cases need ------------------------------------------------------------------


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bytes(width: int, height: int, rows: int | None = None) -> bytes:
    """A grey 8-bit PNG of width x height zero pixels (``rows``: only that many rows of data,
    a header that claims more than the file holds). Streamed: a 32000 x 32000 PNG is 1 MB."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    comp = zlib.compressobj(9)
    row = b"\0" * (width + 1)
    parts = []
    for _ in range(height if rows is None else rows):
        parts.append(comp.compress(row))
    parts.append(comp.flush())
    idat = b"".join(parts)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + _png_chunk(b"IDAT", idat)
        + _png_chunk(b"IEND", b"")
    )


def write(name: str, data: str | bytes) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        p = d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes):
            p.write_bytes(data)
        else:
            p.write_text(data)

    return make


def both(*makers: Callable[[Path], None]) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        for m in makers:
            m(d)

    return make


def gray_png(name: str, w: int, h: int, value: int = 128) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        import cv2
        import numpy as np

        _ok, data = cv2.imencode(".png", np.full((h, w), value, dtype=np.uint8))
        (d / name).write_bytes(data.tobytes())

    return make


def fifo(name: str) -> Callable[[Path], None]:
    return lambda d: os.mkfifo(d / name)


def frame(name: str = "frame.png") -> Callable[[Path], None]:
    def make(d: Path) -> None:
        import cv2

        cv2.imwrite(str(d / name), _frames(1)[0])

    return make


def video(name: str = "run.mp4", n: int = 4, size: tuple[int, int] | None = None):
    def make(d: Path) -> None:
        import cv2

        images = _frames(n)
        h, w = images[0].shape
        if size is not None:
            w, h = size
        out = cv2.VideoWriter(str(d / name), cv2.VideoWriter_fourcc(*"mp4v"), 10, (w, h))
        for img in images:
            out.write(cv2.cvtColor(cv2.resize(img, (w, h)), cv2.COLOR_GRAY2BGR))
        out.release()

    return make


_FRAMES: list = []


def _frames(n: int) -> list:
    if len(_FRAMES) < n:
        import numpy as np

        from mobipulator.perception.camera import overhead_camera
        from mobipulator.perception.layout import load_layout
        from mobipulator.perception.render import SyntheticCamera, random_state

        layout = load_layout(ROOT / "examples" / "camera.toml")
        assert layout.camera is not None
        desk = np.array([1.2, 0.8])
        synth = SyntheticCamera(layout, overhead_camera(layout.camera, desk / 2, 1.0, tilt=0.2))
        rng = np.random.default_rng(21)
        _FRAMES.clear()
        for _ in range(n):
            _FRAMES.append(synth.render(random_state(rng, desk, layout.scene.sheet_size), rng))
    return _FRAMES[:n]


def layout_with(old: str, new: str, text: str = LAYOUT_TEXT) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def many_tags_layout(count: int = 2301) -> str:
    lines = ['[markers]\nfamily = "tag36h10"\n']
    for i, (x, y) in enumerate([(0.05, 0.05), (1.15, 0.05), (1.15, 0.75), (0.05, 0.75)]):
        lines.append(f"[[markers.desk]]\nid = {i}\ncenter = [{x}, {y}]\nsize = 0.03\n")
    lines.append("[markers.robot]\nid = 4\ncenter = [0.0, 0.0]\nsize = 0.03\nheight = 0.05\n")
    for i in range(5, count):
        lines.append(f"[[markers.sheet]]\nid = {i}\ncenter = [0.0, 0.0]\nsize = 0.01\n")
    return "\n".join(lines)


def spec(extra: str = "", runs: int = 1, scenarios: str | None = None) -> str:
    sc = scenarios or f'["{ROOT}/scenarios/a4-carry.toml"]'
    return f'name = "c"\nscenarios = {sc}\nruns = {runs}\nmode = ["ideal"]\n{extra}\n'


def campaign_csv(d: Path, edit: Callable[[str], str]) -> None:
    """A real 2-run results CSV of spec.toml, then edited by hand."""
    (d / "spec.toml").write_text(spec(runs=2))
    env = dict(os.environ, PYTHONPATH=os.environ.get("PYTHONPATH", str(ROOT / "src")))
    subprocess.run(
        [
            sys.executable,
            "-m",
            "mobipulator.cli",
            "campaign",
            str(d / "spec.toml"),
            "-o",
            str(d / "r.csv"),
            "--serial",
            "-q",
        ],
        env=env,
        capture_output=True,
        timeout=120,
        check=False,
    )
    (d / "r.csv").write_text(edit((d / "r.csv").read_text()))


def charuco_photo(name: str, view: int = 0, seed: int | None = None) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        import cv2
        import numpy as np

        from mobipulator.perception.calibrate import CharucoBoardSpec
        from mobipulator.perception.camera import overhead_camera
        from mobipulator.perception.layout import CameraIntrinsics
        from mobipulator.perception.render import RenderOptions, render_plane

        board = CharucoBoardSpec((7, 5), 0.04, 0.03, "DICT_5X5_100").image(120, 0.5)
        size_m = (8 * 0.04, 6 * 0.04)
        truth = CameraIntrinsics(
            (640, 480), np.array([[520.0, 0, 322], [0, 520.0, 236], [0, 0, 1]]), np.zeros(5)
        )
        h, tilt, az = [(0.45, 0.5, 0.0), (0.45, 0.5, 1.2), (0.5, 0.45, 2.5)][view]
        cam = overhead_camera(truth, np.array(size_m) / 2, h, tilt=tilt, azimuth=az)
        rng = np.random.default_rng(view if seed is None else seed)
        opts = RenderOptions(blur_sigma_px=0.8, noise_sigma=2.0)
        img = render_plane(board, size_m, cam, rng, opts)
        cv2.imwrite(str(d / name), img)

    return make


def obstacles(n: int, v: int) -> str:
    out = [SCENARIO_TEXT]
    for i in range(n):
        cx = 0.03 + 0.74 * (i + 0.5) / n
        r = min(0.005, 0.37 / n)
        pts = [
            [
                round(cx + r * math.cos(2 * math.pi * k / v), 7),
                round(0.56 + 0.01 * math.sin(2 * math.pi * k / v), 7),
            ]
            for k in range(v)
        ]
        out.append(f"[[obstacles]]\npolygon = {pts}\n")
    return "\n".join(out)


def physics(extra: str) -> str:
    return SCENARIO_TEXT + f'\n[physics]\nmodel = "friction"\n{extra}\n'


# --- the cases ---------------------------------------------------------------------------------

L = "{d}/layout.toml"
NOCAM = write("layout.toml", NO_CAMERA_LAYOUT)
LAYOUT = write("layout.toml", LAYOUT_TEXT)


def cases() -> list[Case]:
    c: list[Case] = []
    # crash: the native detectors on tiny images
    for w, h in [(2, 100), (100, 2), (1, 1), (4, 4), (100, 1)]:
        c.append(
            Case(
                "crash",
                f"track {w}x{h} apriltag, no [camera]",
                ["track", "{d}/im.png", "--layout", L, "--detector", "apriltag"],
                both(NOCAM, gray_png("im.png", w, h)),
            )
        )
    c.append(
        Case(
            "crash",
            "track 3x3 opencv (fresh)",
            ["track", "{d}/im.png", "--layout", L],
            both(NOCAM, gray_png("im.png", 3, 3)),
        )
    )
    c.append(
        Case(
            "crash",
            "track a video of 8x8 frames, apriltag (fresh)",
            ["track", "{d}/v.mp4", "--layout", L, "--detector", "apriltag"],
            both(NOCAM, video("v.mp4", 2, (8, 8))),
        )
    )
    # memory or time
    c.append(
        Case(
            "memory",
            "campaign runs = 10000000",
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
            write("s.toml", spec(runs=10_000_000)),
        )
    )
    c.append(
        Case(
            "memory",
            "simulate --physics friction with step = 1e-9",
            [
                "simulate",
                "{d}/s.toml",
                str(ROOT / "plans" / "parallel-park.json"),
                "--physics",
                "friction",
            ],
            write("s.toml", physics("step = 1e-9")),
        )
    )
    c.append(
        Case(
            "memory",
            "PNG header 60000x60000 (68 bytes)",
            ["track", "{d}/big.png", "--layout", L],
            both(LAYOUT, write("big.png", png_bytes(60000, 60000, rows=0))),
        )
    )
    c.append(
        Case(
            "memory",
            "real 32000x32000 PNG",
            ["track", "{d}/big.png", "--layout", L],
            both(LAYOUT, write("big.png", png_bytes(32000, 32000))),
        )
    )
    c.append(
        Case(
            "memory",
            "run --camera render on a 100 x 100 m desk",
            ["run", "{d}/s.toml", "--camera", "render"],
            write("s.toml", SCENARIO_TEXT.replace("size = [0.80, 0.60]", "size = [100.0, 100.0]")),
        )
    )
    c.append(
        Case(
            "memory",
            "markers print --dpi 2400",
            ["markers", "print", "-o", "{d}/t.png", "--layout", L, "--dpi", "2400"],
            LAYOUT,
        )
    )
    c.append(
        Case(
            "memory",
            "ExecutorOptions(control_step_s=1e-9)",
            [
                "from mobipulator.control.executor import ExecutorOptions\n"
                "ExecutorOptions(control_step_s=1e-9)"
            ],
            python=True,
        )
    )
    c.append(
        Case(
            "memory",
            "vary size = 1000000000",
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
            write(
                "s.toml",
                spec(
                    '[vary]\n"physics.mu_sheet_desk" = { uniform = [0.2, 0.4], size = 1000000000 }'
                ),
            ),
        )
    )
    c.append(
        Case(
            "memory",
            "camera board 40x40 at 1000 px a square (fresh)",
            [
                "camera",
                "board",
                "-o",
                "{d}/b.png",
                "--squares",
                "40x40",
                "--dictionary",
                "DICT_6X6_1000",
                "--px-per-square",
                "1000",
            ],
        )
    )
    c.append(
        Case(
            "memory",
            "layout camera.size 100000x100000 (fresh)",
            ["track", "{d}/frame.png", "--layout", L],
            both(
                frame(),
                write("layout.toml", layout_with("size = [1280, 960]", "size = [100000, 100000]")),
            ),
        )
    )
    c.append(
        Case(
            "memory",
            "campaign 1000 runs x 1000 scenarios (fresh)",
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
            write(
                "s.toml",
                spec(
                    runs=1000,
                    scenarios="["
                    + ", ".join(f'"{ROOT}/scenarios/a4-carry.toml"' for _ in range(1001))
                    + "]",
                ),
            ),
        )
    )
    # budgets
    c.append(
        Case(
            "budget",
            "validate 100 obstacles of 4096 vertices",
            ["validate", "{d}/s.toml"],
            write("s.toml", obstacles(100, 4096)),
            max_s=5.0,
        )
    )
    c.append(
        Case(
            "budget",
            "plan --time-budget 2, 100 x 4096 vertices",
            ["plan", "{d}/s.toml", "--time-budget", "2", "-o", "{d}/p.json"],
            write("s.toml", obstacles(100, 4096)),
            max_s=5.0,
        )
    )
    c.append(
        Case(
            "budget",
            "plan --time-budget 1, 20000 tiny obstacles",
            ["plan", "{d}/s.toml", "--time-budget", "1", "-o", "{d}/p.json"],
            write("s.toml", obstacles(20000, 3)),
            max_s=4.0,
        )
    )
    c.append(
        Case(
            "budget",
            "validate a 50 MB scenario",
            ["validate", "{d}/s.toml"],
            write("s.toml", SCENARIO_TEXT + ("# " + "x" * 98 + "\n") * 500_000),
            max_s=5.0,
        )
    )
    c.append(
        Case(
            "budget",
            "plan --time-budget 0.5, 1000 triangles (fresh)",
            ["plan", "{d}/s.toml", "--time-budget", "0.5", "-o", "{d}/p.json"],
            write("s.toml", obstacles(1000, 3)),
            runs=True,
            max_s=4.0,
        )
    )
    c.append(
        Case(
            "budget",
            "validate 5 obstacles of 1000 vertices (fresh)",
            ["validate", "{d}/s.toml"],
            write("s.toml", obstacles(5, 1000)),
            max_s=5.0,
        )
    )
    c.append(
        Case(
            "budget",
            "plan --time-budget 0.5, 256 triangles (fresh, accepted)",
            ["plan", "{d}/s.toml", "--time-budget", "0.5", "-o", "{d}/p.json"],
            write("s.toml", obstacles(256, 3)),
            runs=True,
            max_s=4.0,
        )
    )
    c.append(
        Case(
            "budget",
            "validate 16 obstacles of 256 vertices (fresh, accepted)",
            ["validate", "{d}/s.toml"],
            write("s.toml", obstacles(16, 256)),
            runs=True,
            max_s=4.0,
        )
    )
    # tracebacks
    c.append(
        Case(
            "traceback",
            'layout family = ["tag36h11"]',
            ["track", "{d}/frame.png", "--layout", L],
            both(
                frame(),
                write("layout.toml", layout_with('family = "tag36h11"', 'family = ["tag36h11"]')),
            ),
        )
    )
    c.append(
        Case(
            "traceback",
            "track --device 2147483648",
            ["track", "--device", "2147483648", "--layout", L],
            LAYOUT,
        )
    )
    c.append(
        Case(
            "traceback",
            "camera board --squares 40x40 --dictionary DICT_4X4_50",
            [
                "camera",
                "board",
                "-o",
                "{d}/b.png",
                "--squares",
                "40x40",
                "--dictionary",
                "DICT_4X4_50",
            ],
        )
    )
    c.append(
        Case(
            "traceback",
            'campaign planner = ["search"]',
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "-q"],
            write("s.toml", spec('planner = ["search"]')),
        )
    )
    c.append(
        Case(
            "traceback",
            "campaign --workers 99999999999999999999",
            [
                "campaign",
                "{d}/s.toml",
                "-o",
                "{d}/r.csv",
                "-q",
                "--workers",
                "99999999999999999999",
            ],
            write("s.toml", spec()),
        )
    )
    c.append(
        Case(
            "traceback",
            "campaign --dask nonsense",
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "-q", "--dask", "nonsense"],
            write("s.toml", spec()),
        )
    )
    c.append(
        Case(
            "traceback",
            "campaign -o a PNG named .csv",
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "-q", "--serial"],
            both(write("s.toml", spec()), gray_png("r.csv", 20, 20)),
            keep=["r.csv"],
        )
    )
    c.append(
        Case(
            "traceback",
            "campaign report of a PNG named .csv",
            ["campaign", "report", "{d}/r.csv", "-o", "{d}/rep"],
            gray_png("r.csv", 20, 20),
        )
    )
    c.append(
        Case(
            "traceback",
            "campaign report of a Parquet file of something else",
            ["campaign", "report", "{d}/r.parquet", "-o", "{d}/rep"],
            lambda d: __import__("pyarrow.parquet").parquet.write_table(
                __import__("pyarrow").table({"a": [1, 2]}), d / "r.parquet"
            ),
        )
    )
    c.append(
        Case(
            "traceback",
            "resumed CSV with run = abc",
            ["campaign", "{d}/spec.toml", "-o", "{d}/r.csv", "-q", "--serial"],
            lambda d: campaign_csv(d, lambda t: t.replace('",0,0,"', '",0,abc,"', 1)),
            keep=["r.csv"],
        )
    )
    c.append(
        Case(
            "traceback",
            "fx = 1e-300 with --overlay",
            ["track", "{d}/frame.png", "--layout", L, "--overlay", "{d}/o.png"],
            both(
                frame(),
                write("layout.toml", layout_with("[[800.0, 0.0, 640.0]", "[[1e-300, 0.0, 640.0]")),
            ),
        )
    )
    c.append(
        Case(
            "traceback",
            "distortion 1e300 --json",
            ["track", "{d}/frame.png", "--layout", L, "--json"],
            both(
                frame(),
                write(
                    "layout.toml",
                    layout_with("[-0.05, 0.01, 0.0, 0.0, 0.0]", "[1e300, 0.01, 0.0, 0.0, 0.0]"),
                ),
            ),
        )
    )
    c.append(
        Case(
            "traceback",
            "desk tag at 1e200 --json",
            ["track", "{d}/frame.png", "--layout", L, "--json"],
            both(
                frame(),
                write(
                    "layout.toml", layout_with("center = [1.15, 0.05]", "center = [1e200, 0.05]")
                ),
            ),
        )
    )
    c.append(
        Case(
            "traceback",
            "layout family = 5 (fresh)",
            ["markers", "print", "-o", "{d}/t.pdf", "--layout", L],
            write("layout.toml", layout_with('family = "tag36h11"', "family = 5")),
        )
    )
    c.append(
        Case(
            "traceback",
            'campaign mode = [["ideal"]] (fresh)',
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "-q"],
            write("s.toml", spec().replace('mode = ["ideal"]', 'mode = [["ideal"]]')),
        )
    )
    c.append(
        Case(
            "traceback",
            "campaign report of a UTF-16 CSV (fresh)",
            ["campaign", "report", "{d}/r.csv", "-o", "{d}/rep"],
            write("r.csv", "scenario,run\nx,1\n".encode("utf-16")),
        )
    )
    c.append(
        Case(
            "traceback",
            "camera calibrate --squares 10x10 --dictionary tag16h5 (fresh)",
            [
                "camera",
                "calibrate",
                "{d}/a.png",
                "-o",
                "{d}/c.toml",
                "--squares",
                "10x10",
                "--dictionary",
                "tag16h5",
            ],
            gray_png("a.png", 64, 64),
        )
    )
    c.append(
        Case(
            "traceback",
            "camera board --dictionary DICT_99X99_1 (fresh)",
            [
                "camera",
                "board",
                "-o",
                "{d}/b.png",
                "--squares",
                "3x3",
                "--px-per-square",
                "20",
                "--dictionary",
                "DICT_99X99_1",
            ],
        )
    )
    # files destroyed
    c.append(
        Case(
            "files",
            "track VIDEO -o existing.jsonl --overlay notes.txt",
            [
                "track",
                "{d}/v.mp4",
                "--layout",
                L,
                "-o",
                "{d}/old.jsonl",
                "--overlay",
                "{d}/notes.txt",
            ],
            both(
                LAYOUT, video("v.mp4", 2), write("old.jsonl", "{}\n"), write("notes.txt", "notes\n")
            ),
            keep=["old.jsonl", "notes.txt"],
        )
    )
    c.append(
        Case(
            "files",
            "track IMAGE -o keep.json --overlay o.mp4",
            [
                "track",
                "{d}/frame.png",
                "--layout",
                L,
                "-o",
                "{d}/keep.json",
                "--overlay",
                "{d}/o.mp4",
            ],
            both(LAYOUT, frame(), write("keep.json", "{}\n")),
            keep=["keep.json"],
        )
    )
    c.append(
        Case(
            "files",
            "camera calibrate -o a PNG",
            ["camera", "calibrate", "{d}/a.png", "{d}/b.png", "{d}/c.png", "-o", "{d}/o.png"],
            both(
                charuco_photo("a.png", 0),
                charuco_photo("b.png", 1),
                charuco_photo("c.png", 2),
                gray_png("o.png", 20, 20),
            ),
            keep=["o.png"],
        )
    )
    c.append(
        Case(
            "files",
            "camera calibrate -o a non-UTF-8 file",
            ["camera", "calibrate", "{d}/a.png", "{d}/b.png", "{d}/c.png", "-o", "{d}/o.toml"],
            both(
                charuco_photo("a.png", 0),
                charuco_photo("b.png", 1),
                charuco_photo("c.png", 2),
                write("o.toml", b"caf\xe9 = 1\n"),
            ),
            keep=["o.toml"],
        )
    )
    c.append(
        Case(
            "files",
            "camera calibrate -o a text file",
            ["camera", "calibrate", "{d}/a.png", "{d}/b.png", "{d}/c.png", "-o", "{d}/o.txt"],
            both(
                charuco_photo("a.png", 0),
                charuco_photo("b.png", 1),
                charuco_photo("c.png", 2),
                write("o.txt", "my notes, not TOML\n"),
            ),
            keep=["o.txt"],
        )
    )
    # laid out as valid TOML: must be edited (exit 0) and still load
    for label, text in [
        ("[ camera ]", LAYOUT_TEXT.replace("[camera]", "[ camera ]")),
        (
            "dotted camera.size",
            LAYOUT_TEXT.replace(
                "[camera]                                   # optional; without "
                "matrix the focal length is estimated\nsize = [1280, 960]\n"
                "matrix = [[800.0, 0.0, 640.0], [0.0, 800.0, 480.0], [0.0, 0.0, "
                "1.0]]\ndistortion = [-0.05, 0.01, 0.0, 0.0, 0.0]  # OpenCV order "
                "k1 k2 p1 p2 k3\n",
                "camera.size = [1280, 960]\ncamera.matrix = [[800.0, 0.0, 640.0], "
                "[0.0, 800.0, 480.0], [0.0, 0.0, 1.0]]\n",
            ),
        ),
    ]:
        c.append(
            Case(
                "files",
                f"camera calibrate -o a layout written with {label}",
                [
                    "camera",
                    "calibrate",
                    "{d}/a.png",
                    "{d}/b.png",
                    "{d}/c.png",
                    "{d}/d.png",
                    "{d}/e.png",
                    "-o",
                    "{d}/layout.toml",
                ],
                both(
                    *(charuco_photo(f"{k}.png", i % 3) for i, k in enumerate("abcde")),
                    write("layout.toml", text),
                ),
                runs=True,
            )
        )
    c.append(
        Case(
            "files",
            "camera board -o existing.png, bad --squares (fresh)",
            [
                "camera",
                "board",
                "-o",
                "{d}/b.png",
                "--squares",
                "40x40",
                "--dictionary",
                "DICT_4X4_50",
            ],
            gray_png("b.png", 20, 20),
            keep=["b.png"],
        )
    )
    c.append(
        Case(
            "files",
            "track VIDEO -o existing.jsonl with a bad layout (fresh)",
            [
                "track",
                "{d}/v.mp4",
                "--layout",
                L,
                "-o",
                "{d}/old.jsonl",
                "--overlay",
                "{d}/old.mp4",
            ],
            both(
                write("layout.toml", "[markers]\n"),
                video("v.mp4", 2),
                write("old.jsonl", "{}\n"),
                write("old.mp4", "x"),
            ),
            keep=["old.jsonl", "old.mp4"],
        )
    )
    # signals half-way
    c.append(
        Case(
            "files",
            "SIGTERM during markers print -o existing.pdf (2,301 tags)",
            ["markers", "print", "-o", "{d}/old.pdf", "--layout", L],
            both(write("layout.toml", many_tags_layout()), write("old.pdf", "%PDF old")),
            keep=["old.pdf"],
            signal_after=(signal.SIGTERM, 4.0),
        )
    )
    c.append(
        Case(
            "files",
            "SIGINT during markers print -o existing.pdf (2,301 tags)",
            ["markers", "print", "-o", "{d}/old.pdf", "--layout", L],
            both(write("layout.toml", many_tags_layout()), write("old.pdf", "%PDF old")),
            keep=["old.pdf"],
            signal_after=(signal.SIGINT, 4.0),
        )
    )
    c.append(
        Case(
            "files",
            "SIGTERM during camera board -o existing.png",
            ["camera", "board", "-o", "{d}/old.png", "--squares", "7x5", "--px-per-square", "1000"],
            write("old.png", "old"),
            keep=["old.png"],
            signal_after=(signal.SIGTERM, 1.5),
        )
    )
    c.append(
        Case(
            "files",
            "SIGTERM during track --overlay existing.mp4",
            [
                "track",
                "{d}/v.mp4",
                "--layout",
                L,
                "--overlay",
                "{d}/old.mp4",
                "-o",
                "{d}/old.jsonl",
            ],
            both(LAYOUT, video("v.mp4", 40), write("old.mp4", "old"), write("old.jsonl", "old\n")),
            keep=["old.mp4", "old.jsonl"],
            signal_after=(signal.SIGTERM, 2.5),
        )
    )
    # hangs: a FIFO with no writer
    for what, argv, name in [
        ("scenario (validate)", ["validate", "{d}/f"], "f"),
        ("plan (simulate)", ["simulate", str(ROOT / "scenarios" / "a4-carry.toml"), "{d}/f"], "f"),
        ("spec (campaign)", ["campaign", "{d}/f", "-o", "{d}/r.csv", "-q"], "f"),
        (
            "layout (track --layout)",
            ["track", str(ROOT / "examples" / "servo-measurements.csv"), "--layout", "{d}/f"],
            "f",
        ),
        (
            "CSV (calibrate --from-csv)",
            ["calibrate", "--from-csv", "{d}/f", "-o", "{d}/c.toml"],
            "f",
        ),
        (
            "image (camera calibrate, fresh)",
            ["camera", "calibrate", "{d}/f.png", "-o", "{d}/c.toml"],
            "f.png",
        ),
        (
            "results (campaign report, fresh)",
            ["campaign", "report", "{d}/f.csv", "-o", "{d}/r"],
            "f.csv",
        ),
        (
            "layout (markers print, fresh)",
            ["markers", "print", "-o", "{d}/t.pdf", "--layout", "{d}/f"],
            "f",
        ),
    ]:
        c.append(Case("hang", f"FIFO as the {what}", argv, fifo(name)))
    c.append(Case("hang", "/dev/zero as the scenario (fresh)", ["validate", "/dev/zero"]))
    # accepted nonsense
    c.append(
        Case(
            "nonsense",
            "camera calibrate of the same photo three times",
            ["camera", "calibrate", "{d}/a.png", "{d}/a.png", "{d}/a.png", "-o", "{d}/c.toml"],
            charuco_photo("a.png", 0),
        )
    )
    c.append(
        Case(
            "nonsense",
            "same photo under three names (fresh)",
            ["camera", "calibrate", "{d}/a.png", "{d}/b.png", "{d}/c.png", "-o", "{d}/c.toml"],
            both(charuco_photo("a.png", 0), charuco_photo("b.png", 0), charuco_photo("c.png", 0)),
        )
    )
    c.append(
        Case(
            "nonsense",
            "one view three times, each with its own noise (fresh)",
            ["camera", "calibrate", "{d}/a.png", "{d}/b.png", "{d}/c.png", "-o", "{d}/c.toml"],
            both(
                charuco_photo("a.png", 0, 1),
                charuco_photo("b.png", 0, 2),
                charuco_photo("c.png", 0, 3),
            ),
        )
    )
    c.append(
        Case(
            "nonsense",
            "resumed rows with mode = bogus",
            ["campaign", "{d}/spec.toml", "-o", "{d}/r.csv", "-q", "--serial"],
            lambda d: campaign_csv(d, lambda t: t.replace(',"ideal",', ',"bogus",', 1)),
            keep=["r.csv"],
        )
    )
    c.append(
        Case(
            "nonsense",
            "resumed rows with run = 999999",
            ["campaign", "{d}/spec.toml", "-o", "{d}/r.csv", "-q", "--serial"],
            lambda d: campaign_csv(d, lambda t: t.replace('",0,1,"', '",0,999999,"', 1)),
            keep=["r.csv"],
        )
    )
    c.append(
        Case(
            "nonsense",
            "resumed rows with scenario_index = 7 (fresh)",
            ["campaign", "{d}/spec.toml", "-o", "{d}/r.csv", "-q", "--serial"],
            lambda d: campaign_csv(d, lambda t: t.replace('",0,1,"', '",7,1,"', 1)),
            keep=["r.csv"],
        )
    )
    c.append(
        Case(
            "nonsense",
            "--dask local --workers 1000",
            [
                "campaign",
                "{d}/s.toml",
                "-o",
                "{d}/r.csv",
                "-q",
                "--dask",
                "local",
                "--workers",
                "1000",
            ],
            write("s.toml", spec()),
        )
    )
    c.append(
        Case(
            "nonsense",
            "--dask tcp://127.0.0.1:1 (fails fast)",
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "-q", "--dask", "tcp://127.0.0.1:1"],
            write("s.toml", spec()),
            max_s=4.0,
        )
    )
    c.append(
        Case(
            "nonsense",
            "--workers 500 for a pool (fresh)",
            ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "-q", "--workers", "500"],
            write("s.toml", spec()),
        )
    )
    c.append(
        Case(
            "nonsense",
            "physics robot_mass = 1e9 (fresh)",
            ["validate", "{d}/s.toml"],
            write("s.toml", physics("robot_mass = 1e9")),
        )
    )
    # noise on stderr
    c.append(
        Case(
            "noise",
            "track a truncated PNG (libpng error)",
            ["track", "{d}/t.png", "--layout", L],
            both(LAYOUT, lambda d: (d / "t.png").write_bytes(png_bytes(640, 480)[:90])),
        )
    )
    c.append(
        Case(
            "noise",
            "simulate --physics friction with mu = 1e300",
            [
                "simulate",
                "{d}/s.toml",
                str(ROOT / "plans" / "parallel-park.json"),
                "--physics",
                "friction",
            ],
            write("s.toml", physics("mu_wheel_desk = 1e300")),
        )
    )
    c.append(
        Case(
            "noise",
            "camera calibrate a truncated JPEG (fresh)",
            ["camera", "calibrate", "{d}/t.jpg", "-o", "{d}/c.toml"],
            lambda d: (d / "t.jpg").write_bytes(b"\xff\xd8\xff\xe0" + b"\0" * 60),
        )
    )
    return c


# --- running -------------------------------------------------------------------------------


#: A Python API case: the project's error as the command line would print it, exit 2.
PY_WRAPPER = """
import sys
from mobipulator.errors import MobipulatorError
try:
    exec({code!r})
except MobipulatorError as exc:
    print(f"mobipulator api: error: {{exc}}", file=sys.stderr)
    sys.exit(2)
"""


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BYTES, MEMORY_BYTES))
    os.setsid()


def run_case(case: Case) -> tuple[bool, str, float]:
    """(handled, why, seconds)."""
    with tempfile.TemporaryDirectory(prefix="census-") as tmp:
        d = Path(tmp)
        case.make(d)
        before = {k: (d / k).read_bytes() for k in case.keep if (d / k).exists()}
        argv = [a.replace("{d}", str(d)) for a in case.argv]
        cmd = (
            [sys.executable, "-c", PY_WRAPPER.format(code=argv[0])]
            if case.python
            else [sys.executable, "-m", "mobipulator.cli", *argv]
        )
        t0 = time.monotonic()
        early = False
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            preexec_fn=_limit,
            cwd=d,
        )
        try:
            if case.signal_after is not None:
                sig, after = case.signal_after
                try:
                    proc.wait(timeout=after)
                    early = True  # ended before the signal: the case was not tried
                except subprocess.TimeoutExpired:
                    proc.send_signal(sig)
            _out, err_b = proc.communicate(timeout=DEADLINE_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            return False, "hung past the deadline", time.monotonic() - t0
        dt = time.monotonic() - t0
        err = err_b.decode(errors="replace")
        code = proc.returncode
        changed = [
            k for k, v in before.items() if not (d / k).exists() or (d / k).read_bytes() != v
        ]
        torn = _torn(d, case) if case.signal_after else ""
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        noisy = any(w in err for w in ("Traceback", "libpng", "RuntimeWarning", "Warning:"))
        if early:
            return False, f"exit {code} before the signal was sent (not tried: too fast)", dt
        if code < 0:
            return False, f"killed by signal {-code}", dt
        if changed:
            return False, f"exit {code}; changed {changed}", dt
        if torn:
            return False, f"exit {code}; {torn}", dt
        if dt > case.max_s:
            return False, f"exit {code} after {dt:.1f} s (budget {case.max_s:g} s)", dt
        if case.signal_after and code == 130 and not noisy and len(lines) <= 2:
            return True, "130, old file intact", dt
        if code == 2 and len(lines) == 1 and " error: " in lines[0] and not noisy:
            return True, lines[0][:150], dt
        if case.runs and code in (0, 1) and not noisy:
            if "layout" in case.name:
                return (
                    _loads(d / "layout.toml"),
                    "ran; layout loads"
                    if _loads(d / "layout.toml")
                    else "ran; layout no longer loads",
                    dt,
                )
            return True, f"ran, exit {code}", dt
        last = lines[-1][:150] if lines else ""
        return False, f"exit {code}, {len(lines)} stderr lines: {last}", dt


def _loads(p: Path) -> bool:
    from mobipulator.perception.layout import load_layout

    try:
        load_layout(p)
    except Exception:
        return False
    return True


def _torn(d: Path, case: Case) -> str:
    leftovers = [p.name for p in d.iterdir() if ".tmp" in p.name]
    return f"temporary files left: {leftovers}" if leftovers else ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="run only this class")
    ap.add_argument("--out", type=Path, help="also write the table (Markdown) here")
    args = ap.parse_args()
    rows = []
    counts: dict[str, list[int]] = {}
    for case in cases():
        if args.only and case.cls != args.only:
            continue
        ok, why, dt = run_case(case)
        counts.setdefault(case.cls, [0, 0])
        counts[case.cls][0] += 1
        counts[case.cls][1] += ok
        row = (
            f"| {case.cls} | {case.name} | {'handled' if ok else 'MISHANDLED'} | {dt:.1f} | {why} |"
        )
        print(row, flush=True)
        rows.append(row)
    total = [sum(v[0] for v in counts.values()), sum(v[1] for v in counts.values())]
    summary = ["", "| class | tried | handled |", "|---|---|---|"]
    summary += [f"| {k} | {v[0]} | {v[1]} |" for k, v in counts.items()]
    summary.append(f"| all | {total[0]} | {total[1]} |")
    print("\n".join(summary))
    if args.out:
        head = ["| class | case | result | s | answer |", "|---|---|---|---|---|"]
        args.out.write_text("\n".join(head + rows + summary) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
