"""The camera commands end to end: track (image, video, device), markers print, calibrate."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from camera_support import EXAMPLE_LAYOUT, example_layout, pose_errors, require_camera_stack

from mobipulator.cli import main
from mobipulator.perception.camera import overhead_camera
from mobipulator.perception.render import SyntheticCamera, random_state
from mobipulator.state import State

DESK = np.array([1.2, 0.8])


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[State]]:
    """A rendered frame (PNG) and a 4-frame video (MP4, 10 fps) with their truth."""
    require_camera_stack()
    import cv2

    layout = example_layout()
    assert layout.camera is not None
    synth = SyntheticCamera(layout, overhead_camera(layout.camera, DESK / 2, 1.0, tilt=0.2))
    rng = np.random.default_rng(21)
    d = tmp_path_factory.mktemp("camera-cli")
    states = [random_state(rng, DESK, layout.scene.sheet_size) for _ in range(4)]
    images = [synth.render(s, rng) for s in states]
    cv2.imwrite(str(d / "frame.png"), images[0])
    writer = cv2.VideoWriter(str(d / "run.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (1280, 960))
    for img in images:
        writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    writer.release()
    return d / "frame.png", d / "run.mp4", states


def test_track_image_json(frames, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png, _video, states = frames
    overlay = tmp_path / "overlay.png"
    code = main(
        ["track", str(png), "--layout", str(EXAMPLE_LAYOUT), "--json", "--overlay", str(overlay)]
    )
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= {"robot", "sheet", "markers", "reprojection_px", "time"}
    assert data["time"] is None and data["reason"] is None
    assert pose_errors(np.array(data["robot"]), states[0].T_desk_robot)[0] < 2.0
    assert pose_errors(np.array(data["sheet"]), states[0].T_desk_sheet)[0] < 1.0
    assert all(len(m["corners_px"]) == 4 for m in data["markers"])
    import cv2

    drawn = cv2.imread(str(overlay))
    assert drawn is not None and drawn.shape == (960, 1280, 3)
    # the overlay adds colour (tag, robot and sheet outlines) to a grey frame
    assert np.count_nonzero(np.ptp(drawn.astype(int), axis=2) > 60) > 1000


def test_track_video_json_lines(frames, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _png, video, states = frames
    out = tmp_path / "poses.jsonl"
    overlay = tmp_path / "tracked.mp4"
    code = main(
        [
            "track",
            str(video),
            "--layout",
            str(EXAMPLE_LAYOUT),
            "-o",
            str(out),
            "--overlay",
            str(overlay),
        ]
    )
    assert code == 0
    assert "4 frames: robot measured in 4, sheet in 4" in capsys.readouterr().err
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["time"] for r in rows] == pytest.approx([0.0, 0.1, 0.2, 0.3], abs=1e-3)
    for row, state in zip(rows, states, strict=True):
        # MP4 compression costs some accuracy
        assert pose_errors(np.array(row["sheet"]), state.T_desk_sheet)[0] < 2.0
        assert pose_errors(np.array(row["robot"]), state.T_desk_robot)[0] < 3.0
    import cv2

    cap = cv2.VideoCapture(str(overlay))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    cap.release()


def test_track_text_and_missing_poses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    require_camera_stack()
    import cv2

    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((960, 1280), 200, dtype=np.uint8))
    assert main(["track", str(blank), "--layout", str(EXAMPLE_LAYOUT)]) == 1
    out = capsys.readouterr().out
    assert "robot: not measured" in out and "0 of 6 desk tags seen" in out


@pytest.mark.parametrize(
    ("make", "argv_tail", "message"),
    [
        (lambda d: d / "missing.png", [], "input = "),
        (lambda d: _write(d / "text.png", b"not an image"), [], "expected an image file (PNG"),
        (lambda d: _write(d / "broken.mp4", b"\x00" * 64), [], "a video file OpenCV can read"),
        (None, ["--device", "97"], "'/dev/video97': expected a camera device that opens"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], make, argv_tail, message
) -> None:
    require_camera_stack()
    argv = ["track", *([str(make(tmp_path))] if make else []), *argv_tail]
    assert main([*argv, "--layout", str(EXAMPLE_LAYOUT)]) == 2
    err = capfd.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_bad_layout_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "layout.toml"
    bad.write_text(EXAMPLE_LAYOUT.read_text().replace("size = 0.06", "size = -0.06", 1))
    assert main(["track", "x.png", "--layout", str(bad)]) == 2
    assert "markers.desk[0].size = -0.06" in capsys.readouterr().err


def test_markers_print_pdf_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    require_camera_stack()
    pdf = tmp_path / "tags.pdf"
    assert main(["markers", "print", "-o", str(pdf), "--layout", str(EXAMPLE_LAYOUT)]) == 0
    assert pdf.read_bytes().startswith(b"%PDF")
    png = tmp_path / "tags.png"
    assert (
        main(["markers", "print", "-o", str(png), "--layout", str(EXAMPLE_LAYOUT), "--dpi", "300"])
        == 0
    )
    from PIL import Image

    from mobipulator.perception.detect import OpenCVDetector
    from mobipulator.perception.markers import A4_MM

    layout = example_layout()
    sizes = {t.id: t.size for t in layout.all_tags()}
    pages = sorted(tmp_path.glob("tags*.png"))
    assert [p.name for p in pages] == ["tags-2.png", "tags.png"]
    found_ids = []
    for page in pages:
        img = Image.open(page)
        dpi = img.info["dpi"][0]
        assert dpi == pytest.approx(300, abs=0.5)
        assert img.size == pytest.approx((A4_MM[0] / 25.4 * 300, A4_MM[1] / 25.4 * 300), abs=2)
        found = OpenCVDetector("tag36h11").detect(np.asarray(img.convert("L")))
        found_ids += [d.id for d in found]
        # true size: each black square measures its layout size at the file's resolution
        for d in found:
            sides = np.linalg.norm(d.corners_px - np.roll(d.corners_px, -1, axis=0), axis=1)
            assert np.mean(sides) / dpi * 25.4 == pytest.approx(sizes[d.id] * 1000, abs=0.3)
    assert sorted(found_ids) == sorted(sizes)
    assert (
        main(
            ["markers", "print", "-o", str(tmp_path / "tags.svg"), "--layout", str(EXAMPLE_LAYOUT)]
        )
        == 2
    )


def test_calibrate_from_synthetic_charuco_photos(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    require_camera_stack()
    import cv2

    from mobipulator.perception.calibrate import CharucoBoardSpec
    from mobipulator.perception.layout import CameraIntrinsics, load_layout
    from mobipulator.perception.render import RenderOptions, render_plane

    spec = CharucoBoardSpec((7, 5), 0.04, 0.03, "DICT_5X5_100")
    board = spec.image(px_per_square=120, margin_squares=0.5)
    size_m = (8 * 0.04, 6 * 0.04)  # 7 x 5 squares and half a square of margin each side
    truth = CameraIntrinsics(
        (640, 480),
        np.array([[520.0, 0.0, 322.0], [0.0, 520.0, 236.0], [0.0, 0.0, 1.0]]),
        np.array([-0.15, 0.05, 0.0, 0.0, 0.0]),
    )
    rng = np.random.default_rng(3)
    opts = RenderOptions(blur_sigma_px=0.8, noise_sigma=2.0, gradient=0.1)
    paths = []
    views = [
        (0.45, 0.5, 0.0),
        (0.45, 0.5, 1.2),
        (0.5, 0.45, 2.5),
        (0.4, 0.3, -2.0),
        (0.55, 0.6, 0.6),
        (0.42, 0.2, 3.9),
    ]
    for k, (h, tilt, az) in enumerate(views):
        target = np.array(size_m) / 2 + rng.uniform(-0.02, 0.02, 2)
        cam = overhead_camera(truth, target, h, tilt=tilt, azimuth=az, roll=rng.uniform(-0.3, 0.3))
        img = render_plane(board, size_m, cam, rng, opts)
        p = tmp_path / f"charuco-{k}.png"
        cv2.imwrite(str(p), img)
        paths.append(str(p))
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 90, dtype=np.uint8))
    layout_copy = tmp_path / "camera.toml"
    layout_copy.write_text(EXAMPLE_LAYOUT.read_text())
    code = main(["camera", "calibrate", *paths, str(blank), "-o", str(layout_copy)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "calibrated from 6 of 7 images" in out and "skipped" in out
    cam = load_layout(layout_copy).camera
    assert cam is not None and cam.size == (640, 480)
    assert cam.focal_px == pytest.approx(520.0, rel=0.01)
    assert cam.matrix[0, 2] == pytest.approx(322.0, abs=3.0)
    assert cam.distortion[0] == pytest.approx(-0.15, abs=0.03)
    # the rest of the layout is kept
    assert len(load_layout(layout_copy).desk) == 6
    # too few photos of the board
    assert main(["camera", "calibrate", str(blank), "-o", str(tmp_path / "c.toml")]) == 2
    assert math.isfinite(cam.focal_px)
