"""The camera, markers, board, calibration and campaign commands: each bad input of issue 24's
classes ends in exit 2 and one line naming what was wrong, before any work, with every existing
file left as it was (tests/front_door_census.py runs the whole census as subprocesses).
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from support import ROOT, one_error_line, run_cli, skip_or_fail

LAYOUT_TEXT = (ROOT / "examples" / "camera.toml").read_text()
NO_CAMERA = LAYOUT_TEXT[LAYOUT_TEXT.index("[markers]") :]
SCENARIO = ROOT / "scenarios" / "a4-carry.toml"


@pytest.fixture(autouse=True)
def _camera_stack() -> None:
    import importlib.util

    for m in ("cv2", "pupil_apriltags", "pyarrow", "tomlkit"):
        if importlib.util.find_spec(m) is None:
            skip_or_fail(f"missing {m} (pip install -e '.[test]')")


def _png(width: int, height: int, rows: int | None = None) -> bytes:
    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    n = height if rows is None else rows
    raw = zlib.compress(b"".join(b"\0" + bytes(width) for _ in range(n)))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", raw) + chunk(b"IEND", b"")


def _spec(extra: str = "", runs: int = 1) -> str:
    return f'name = "c"\nscenarios = ["{SCENARIO}"]\nruns = {runs}\nmode = ["ideal"]\n{extra}\n'


def _files(**files: str | bytes) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        for name, data in files.items():
            p = d / name.replace("__", ".")
            if isinstance(data, bytes):
                p.write_bytes(data)
            else:
                p.write_text(data)

    return make


def _fifo(name: str) -> Callable[[Path], None]:
    return lambda d: os.mkfifo(d / name)


# (id, files to make, argv ({d} is the folder), the command's name, text the line must hold)
CASES: list[tuple[str, Callable[[Path], None], list[str], str, str]] = [
    (
        "apriltag on a 100 x 2 image (was SIGSEGV)",
        _files(layout__toml=NO_CAMERA, im__png=_png(100, 2)),
        ["track", "{d}/im.png", "--layout", "{d}/layout.toml", "--detector", "apriltag"],
        "track",
        "at least 16 x 16 pixels (it is 100 x 2)",
    ),
    (
        "a 68-byte PNG claiming 60000 x 60000",
        _files(layout__toml=LAYOUT_TEXT, im__png=_png(60000, 60000, rows=0)),
        ["track", "{d}/im.png", "--layout", "{d}/layout.toml"],
        "track",
        "at most 50 megapixels (it is 60000 x 60000)",
    ),
    (
        "a truncated PNG, no libpng noise",
        _files(layout__toml=LAYOUT_TEXT, im__png=_png(64, 64)[:70]),
        ["track", "{d}/im.png", "--layout", "{d}/layout.toml"],
        "track",
        "damaged or truncated",
    ),
    (
        'family = ["tag36h11"]',
        _files(
            layout__toml=LAYOUT_TEXT.replace('"tag36h11"', '["tag36h11"]'), im__png=_png(64, 64)
        ),
        ["track", "{d}/im.png", "--layout", "{d}/layout.toml"],
        "track",
        "markers.family = ['tag36h11']: expected one of",
    ),
    (
        "fx = 1e-300",
        _files(layout__toml=LAYOUT_TEXT.replace("[[800.0,", "[[1e-300,"), im__png=_png(64, 64)),
        ["track", "{d}/im.png", "--layout", "{d}/layout.toml", "--json"],
        "track",
        "camera.matrix",
    ),
    (
        "a FIFO as the layout",
        _fifo("layout.toml"),
        ["track", "{d}/x.png", "--layout", "{d}/layout.toml"],
        "track",
        "this is a FIFO",
    ),
    (
        "--device 2147483648",
        _files(layout__toml=LAYOUT_TEXT),
        ["track", "--device", "2147483648", "--layout", "{d}/layout.toml"],
        "track",
        "expected a device number 0..255",
    ),
    (
        "--overlay notes.txt for a video",
        _files(layout__toml=LAYOUT_TEXT, run__mp4=b"\0" * 64),
        ["track", "{d}/run.mp4", "--layout", "{d}/layout.toml", "--overlay", "{d}/n.txt"],
        "track",
        "a video file OpenCV can read",
    ),
    (
        "markers print --dpi 2400",
        _files(layout__toml=LAYOUT_TEXT),
        ["markers", "print", "-o", "{d}/t.png", "--layout", "{d}/layout.toml", "--dpi", "2400"],
        "markers print",
        "(50, 1000] dots per inch",
    ),
    (
        "camera board 40x40 with DICT_4X4_50",
        _files(),
        ["camera", "board", "-o", "{d}/b.png", "--squares", "40x40", "--dictionary", "DICT_4X4_50"],
        "camera",
        "at most 50 markers with DICT_4X4_50 (this one needs 800",
    ),
    (
        "camera calibrate -o a PNG",
        _files(o__png=_png(20, 20), a__png=_png(64, 64)),
        ["camera", "calibrate", "{d}/a.png", "-o", "{d}/o.png"],
        "camera",
        "this is a binary file",
    ),
    (
        "camera calibrate -o notes (not TOML)",
        _files(o__txt="my notes, not TOML\n", a__png=_png(64, 64)),
        ["camera", "calibrate", "{d}/a.png", "-o", "{d}/o.txt"],
        "camera",
        "valid TOML",
    ),
    (
        "campaign runs = 10000000",
        _files(s__toml=_spec(runs=10_000_000)),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
        "campaign",
        "runs = 10000000: expected an integer 1..1000000",
    ),
    (
        'campaign planner = ["search"]',
        _files(s__toml=_spec('planner = ["search"]')),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
        "campaign",
        "planner = ['search']: expected one of",
    ),
    (
        "vary size = 1000000000",
        _files(
            s__toml=_spec('[vary]\n"margins.desk" = { uniform = [0.0, 0.01], size = 1000000000 }')
        ),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
        "campaign",
        "size = 1000000000: expected an integer 1..1000",
    ),
    (
        "--workers 99999999999999999999",
        _files(s__toml=_spec()),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--workers", "99999999999999999999"],
        "campaign",
        "(4 per CPU of this machine)",
    ),
    (
        "--time-limit 0",
        _files(s__toml=_spec()),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--time-limit", "0"],
        "campaign",
        "--time-limit: '0': expected seconds in (0, 86400]",
    ),
    (
        "time_limit = -1",
        _files(s__toml=_spec("time_limit = -1")),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
        "campaign",
        "time_limit = -1: expected a number of seconds > 0 and <= 86400",
    ),
    (
        "--dask nonsense://x",
        _files(s__toml=_spec()),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--dask", "nonsense://x"],
        "campaign",
        "--dask = 'nonsense://x': expected local, or a scheduler address",
    ),
    (
        "--dask tcp://127.0.0.1:1",
        _files(s__toml=_spec()),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--dask", "tcp://127.0.0.1:1"],
        "campaign",
        "a running Dask scheduler at 127.0.0.1:1",
    ),
    (
        "-o a PNG named .csv",
        _files(s__toml=_spec(), r__csv=_png(20, 20)),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv", "--serial", "-q"],
        "campaign",
        "the first line is not UTF-8 text",
    ),
    (
        "report of a FIFO",
        _fifo("r.csv"),
        ["campaign", "report", "{d}/r.csv", "-o", "{d}/rep"],
        "campaign",
        "this is a FIFO",
    ),
    (
        "a FIFO as the spec",
        _fifo("s.toml"),
        ["campaign", "{d}/s.toml", "-o", "{d}/r.csv"],
        "campaign",
        "this is a FIFO",
    ),
    (
        "physics.step = 1e-9",
        _files(s__toml=SCENARIO.read_text() + '\n[physics]\nmodel = "friction"\nstep = 1e-9\n'),
        ["validate", "{d}/s.toml"],
        "validate",
        "physics.step = 1e-09: expected a finite number in [1e-05, 0.1]",
    ),
    (
        "1000 obstacles",
        _files(
            s__toml=SCENARIO.read_text()
            + "".join(
                f"[[obstacles]]\npolygon = [[{x}, 0.55], [{x + 0.0001}, 0.55], [{x}, 0.5501]]\n"
                for x in np.linspace(0.02, 0.7, 1000).round(5)
            )
        ),
        ["validate", "{d}/s.toml"],
        "validate",
        "expected at most 256 obstacles",
    ),
]


@pytest.mark.parametrize(
    ("make", "argv", "command", "message"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_bad_input_is_one_line_and_touches_nothing(
    tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
    make: Callable[[Path], None],
    argv: list[str],
    command: str,
    message: str,
) -> None:
    make(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    t0 = time.monotonic()
    code, _out, err = run_cli(capfd, *(a.replace("{d}", str(tmp_path)) for a in argv))
    assert code == 2, err
    line = one_error_line(err, command)
    assert message in line, line
    assert time.monotonic() - t0 < 5.0  # refused before any work (the port probe: at once)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert after == before  # nothing written, nothing changed


def test_calibration_edits_the_layout_as_toml(tmp_path: Path) -> None:
    import tomllib

    from mobipulator.errors import InvalidValueError
    from mobipulator.perception.layout import CameraIntrinsics, load_layout, replace_camera_section

    camera = CameraIntrinsics(
        (640, 480),
        np.array([[520.0, 0.0, 322.0], [0.0, 521.0, 236.0], [0.0, 0.0, 1.0]]),
        np.array([-0.15, 0.05, 0.0, 0.0, 0.0]),
    )
    spaced = LAYOUT_TEXT.replace("[camera]", "[ camera ]")
    dotted = "camera.size = [1, 2]\n# kept comment\n" + NO_CAMERA
    for text in (LAYOUT_TEXT, spaced, dotted, NO_CAMERA, "# only a comment\n"):
        out = replace_camera_section(text, camera, "layout.toml")
        data = tomllib.loads(out)
        assert data["camera"]["matrix"][1][1] == 521.0 and data["camera"]["size"] == [640, 480]
        assert {k: v for k, v in data.items() if k != "camera"} == {
            k: v for k, v in tomllib.loads(text).items() if k != "camera"
        }
        for comment in ("# A camera layout", "# kept comment", "# only a comment"):
            assert (comment in out) == (comment in text)
        if "[markers]" in text:
            p = tmp_path / "layout.toml"
            p.write_text(out)
            assert load_layout(p).camera is not None
    for bad in ("not toml at all\n", "[lens]\nf = 1\n", NO_CAMERA.replace("id = 0", "id = 9999")):
        with pytest.raises(InvalidValueError):
            replace_camera_section(bad, camera, "layout.toml")


def test_calibration_refuses_a_fit_the_photos_do_not_determine() -> None:
    from mobipulator.errors import InvalidValueError
    from mobipulator.perception.calibrate import CharucoBoardSpec, calibrate
    from mobipulator.perception.camera import overhead_camera
    from mobipulator.perception.layout import CameraIntrinsics
    from mobipulator.perception.render import RenderOptions, render_plane

    spec = CharucoBoardSpec((7, 5), 0.04, 0.03, "DICT_5X5_100")
    board = spec.image(px_per_square=120, margin_squares=0.5)
    size_m = (8 * 0.04, 6 * 0.04)
    truth = CameraIntrinsics(
        (640, 480), np.array([[520.0, 0, 322], [0, 520.0, 236], [0, 0, 1]]), np.zeros(5)
    )
    cam = overhead_camera(truth, np.array(size_m) / 2, 0.45, tilt=0.5)
    opts = RenderOptions(blur_sigma_px=0.8, noise_sigma=2.0)
    one_view = [render_plane(board, size_m, cam, np.random.default_rng(k), opts) for k in range(3)]
    with pytest.raises(InvalidValueError) as info:
        calibrate(one_view, spec)
    assert "different angles" in info.value.accepted
    with pytest.raises(InvalidValueError) as info:
        calibrate([one_view[0]] * 3, spec)  # the same photo three times: counted once
    assert "2 duplicates" in str(info.value.value)
