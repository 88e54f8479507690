"""The camera commands: ``track``, ``markers print``, ``camera calibrate``, ``camera board``.

    mobipulator track frame.png --layout camera.toml --json
    mobipulator track run.mp4 --layout camera.toml -o poses.jsonl --overlay tracked.mp4
    mobipulator track --device 0 --layout camera.toml
    mobipulator markers print -o tags.pdf --layout camera.toml
    mobipulator camera calibrate charuco/*.png -o camera.toml
    mobipulator camera board -o board.png

Exit status: 0 success; 1 a single image gave no robot or no sheet pose (or a stream gave none
at all); 2 bad input (a missing or unreadable file or device, a malformed layout), one line.
"""

from __future__ import annotations

import argparse
import math
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import IO, Any

from mobipulator.atomic import (
    atomic_path,
    atomic_text_stream,
    atomic_write_text,
    check_output_file,
    clear_stop,
    finite_json,
    json_text,
)
from mobipulator.cli.common import EXIT_OK, EXIT_PROBLEM, number_arg
from mobipulator.errors import InvalidValueError
from mobipulator.inputs import read_text

#: Most photos of one ``camera calibrate`` (they are read one at a time).
MAX_CALIBRATION_PHOTOS = 500


#: Largest --max-frames (a day at 1000 frames a second).
MAX_FRAMES = 86_400_000
#: Highest --dpi of ``markers print``: an A4 page at 1000 dpi is 97 megapixels (390 MB while
#: it is drawn); the PDF is resolution-free.
MAX_DPI = 1000.0


def _squares(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected COLSxROWS, e.g. 7x5") from None
    if cols < 3 or rows < 3 or cols > 40 or rows > 40:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 3..40 squares each way")
    return cols, rows


def _device(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a device number (0 for /dev/video0)"
        ) from None
    from mobipulator.perception.sources import MAX_DEVICE

    if not 0 <= n <= MAX_DEVICE:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a device number 0..{MAX_DEVICE}")
    return n


def _frames(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= n <= MAX_FRAMES:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 1..{MAX_FRAMES} frames")
    return n


def _sheet_prior(text: str) -> list[float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected X,Y,THETA, three finite numbers (m, m, rad)"
        )
    return values


def register(sub: Any) -> None:
    p = sub.add_parser(
        "track",
        help="robot and sheet poses from an image, a video or a camera (JSON)",
        description="Detect the layout's tags and report the robot's and the sheet's poses in "
        "the desk frame (m, rad). An image gives one JSON object (--json; text otherwise); a "
        "video or a device gives one JSON object per frame (JSON Lines) on stdout or in -o.",
    )
    p.add_argument("input", nargs="?", help="an image or video file (or use --device)")
    p.add_argument("--device", type=_device, metavar="N", help="V4L2 camera /dev/videoN")
    p.add_argument("--layout", required=True, help="the camera layout file (docs/camera.md)")
    p.add_argument("--json", action="store_true", help="print the JSON object of an image")
    p.add_argument("-o", "--output", type=Path, help="write the JSON (Lines) to this file")
    p.add_argument("--overlay", type=Path, help="draw the findings: an image, or a video (.mp4)")
    p.add_argument(
        "--detector",
        choices=("opencv", "apriltag"),
        default="opencv",
        help="tag detector: OpenCV ArucoDetector (default) or pupil-apriltags",
    )
    p.add_argument("--max-frames", type=_frames, metavar="N", help="stop after N frames")
    p.add_argument(
        "--sheet-prior",
        type=_sheet_prior,
        metavar="X,Y,THETA",
        help="where the sheet about is (m, m, rad): of the outline's symmetric headings the "
        "nearest is reported (a stream: for its first frame, then the previous frame's)",
    )
    p.set_defaults(handler=cmd_track)

    m = sub.add_parser("markers", help="printable tags of a camera layout")
    msub = m.add_subparsers(dest="markers_command", metavar="ACTION")
    msub.required = True
    pr = msub.add_parser(
        "print",
        help="true-size PDF or PNG of every tag in the layout, with ids and a scale bar",
    )
    pr.add_argument("-o", "--output", type=Path, required=True, help="tags.pdf or tags.png")
    pr.add_argument("--layout", required=True, help="the camera layout file")
    pr.add_argument(
        "--dpi",
        type=number_arg(f"a resolution in (50, {MAX_DPI:g}] dots per inch", 50.0, MAX_DPI),
        default=600.0,
        help="PNG resolution (default 600)",
    )
    pr.set_defaults(handler=cmd_markers_print)

    c = sub.add_parser("camera", help="camera calibration from ChArUco photos")
    csub = c.add_subparsers(dest="camera_command", metavar="ACTION")
    csub.required = True
    cal = csub.add_parser(
        "calibrate",
        help="intrinsics from ChArUco board photos; writes the layout's [camera] table",
        description="Fit the camera matrix and distortion to photos of a ChArUco board. If -o "
        "is an existing layout file its [camera] table is replaced (the rest is kept); "
        "otherwise a file with just the [camera] table is written.",
    )
    cal.add_argument("images", nargs="+", help="photos of the board (PNG, JPEG, ...)")
    cal.add_argument("-o", "--output", type=Path, required=True, help="the layout file")
    cal.add_argument("--fit-k3", action="store_true", help="also fit k3 (many photos only)")
    _board_options(cal)
    cal.set_defaults(handler=cmd_camera_calibrate)
    board = csub.add_parser("board", help="write a ChArUco board image to print (PNG)")
    board.add_argument("-o", "--output", type=Path, required=True, help="board.png")
    board.add_argument(
        "--px-per-square",
        type=number_arg("pixels in (10, 1000]", 10.0, 1000.0),
        default=200.0,
        help="image pixels per square (default 200)",
    )
    _board_options(board)
    board.set_defaults(handler=cmd_camera_board)


def _board_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("ChArUco board")
    g.add_argument("--squares", type=_squares, default=(7, 5), help="COLSxROWS (default 7x5)")
    g.add_argument(
        "--square",
        type=number_arg("a side in (0, 1] m", 0.0, 1.0),
        default=0.04,
        help="square side as printed, m (default 0.04)",
    )
    g.add_argument(
        "--marker",
        type=number_arg("a side in (0, 1] m", 0.0, 1.0),
        default=0.03,
        help="marker side as printed, m (default 0.03)",
    )
    g.add_argument("--dictionary", default="DICT_5X5_100", help="ArUco dictionary (DICT_5X5_100)")


# --- track ---------------------------------------------------------------------------------------


def cmd_track(args: argparse.Namespace) -> int:
    from mobipulator.perception.layout import load_layout
    from mobipulator.perception.sources import open_source
    from mobipulator.perception.tracker import Tracker, TrackOptions

    if (args.input is None) == (args.device is None):
        raise InvalidValueError("input", args.input, "an image or video file, or --device N")
    layout = load_layout(args.layout)
    tracker = Tracker(layout, TrackOptions(detector=args.detector))
    source = open_source(args.input, args.device)
    try:
        if not source.is_stream:
            return _track_image(args, layout, tracker, source)
        return _track_stream(args, layout, tracker, source)
    finally:
        source.close()


def _check_outputs(args: argparse.Namespace, stream: bool) -> None:
    """Refuse, before the first frame is tracked, an output that cannot be written."""
    if args.output is not None:
        check_output_file(args.output, "-o")
    if args.overlay is not None:
        suffixes = (".mp4", ".avi") if stream else (".png", ".jpg", ".jpeg")
        if args.overlay.suffix.lower() not in suffixes:
            what = "a video path (.mp4 or .avi) for a video" if stream else "an image path "
            what += "" if stream else "(.png, .jpg) for an image"
            raise InvalidValueError("--overlay", str(args.overlay), what)
        check_output_file(args.overlay, "--overlay")
        if args.output is not None and args.output.absolute() == args.overlay.absolute():
            raise InvalidValueError("--overlay", str(args.overlay), "a file other than -o")


def _track_image(args: argparse.Namespace, layout: Any, tracker: Any, source: Any) -> int:
    _check_outputs(args, stream=False)
    frame = next(iter(source))
    result = tracker.track(frame.image, frame.time, sheet_prior=_prior_arg(args))
    data = finite_json(result.to_dict())
    overlay = None
    if args.overlay is not None:
        from mobipulator.perception.overlay import draw_overlay

        overlay = draw_overlay(frame.image, result, layout)
    if args.output is not None:
        _write_text(args.output, json_text(data) + "\n", "-o")
    if overlay is not None:
        _write_overlay_image(args.overlay, overlay)
    if args.json:
        print(json_text(data, indent=2))
    else:
        print(_summary(data))
    return EXIT_OK if result.robot is not None and result.sheet is not None else EXIT_PROBLEM


def _prior_arg(args: argparse.Namespace) -> Any:
    if args.sheet_prior is None:
        return None
    import numpy as np

    return np.array(args.sheet_prior, dtype=float)


def _summary(data: dict[str, Any]) -> str:
    def pose(p: list[float] | None) -> str:
        if p is None:
            return "not measured"
        return f"x {p[0]:.4f} m  y {p[1]:.4f} m  theta {p[2]:.4f} rad"

    reproj = data["reprojection_px"]
    lines = [
        f"robot: {pose(data['robot'])}",
        f"sheet: {pose(data['sheet'])}"
        + (
            f" (by its {data['sheet_source']}; heading known modulo a {data['sheet_symmetry']})"
            if data.get("sheet_symmetry") not in (None, "none")
            else ""
        ),
        f"tags seen: desk {data['seen'].get('desk', [])}, robot {data['seen'].get('robot', [])}, "
        f"sheet {data['seen'].get('sheet', [])}; "
        f"reprojection {'-' if reproj is None else f'{reproj:.2f} px'}",
    ]
    if "focal_px_estimated" in data:
        lines.append(
            f"focal length estimated from the desk tags: {data['focal_px_estimated']:.1f} px "
            "(the layout has no [camera] matrix)"
        )
    if data["reason"]:
        lines.append(f"note: {data['reason']}")
    return "\n".join(lines)


def _track_stream(args: argparse.Namespace, layout: Any, tracker: Any, source: Any) -> int:
    from mobipulator.perception.overlay import draw_overlay

    _check_outputs(args, stream=True)
    frames = robots = sheets = 0
    # Both outputs are new temporary files, renamed over -o and --overlay only when the
    # stream ends (a live camera's end is Ctrl-C). An error (exit 2) or an interruption of a
    # video file removes them: an old file of the same name is never truncated.
    with ExitStack() as stack:
        out: IO[str] = sys.stdout
        if args.output is not None:
            out = stack.enter_context(atomic_text_stream(args.output))
        writer = None
        if args.overlay is not None:
            tmp = stack.enter_context(atomic_path(args.overlay))
            writer = _video_writer(tmp, args.overlay, source.fps, source.size)
            stack.callback(writer.release)
        try:
            prior = _prior_arg(args)
            for frame in source:
                result = tracker.track(frame.image, frame.time, sheet_prior=prior)
                prior = None  # then the tracker's own: the previous frame's sheet
                out.write(json_text(result.to_dict()) + "\n")
                out.flush()
                frames += 1
                robots += result.robot is not None
                sheets += result.sheet is not None
                if writer is not None:
                    writer.write(draw_overlay(frame.image, result, layout))
                if args.max_frames is not None and frames >= args.max_frames:
                    break
        except KeyboardInterrupt:
            # A live camera runs until Ctrl-C: finish the files cleanly. A video file stopped
            # half-way (Ctrl-C, SIGTERM) is an interruption like any other command's: the
            # temporary files are removed, old files of the same names are left as they were.
            if args.device is None:
                raise
            clear_stop()  # handled: the stream's files are finished and moved into place
    print(f"{frames} frames: robot measured in {robots}, sheet in {sheets}", file=sys.stderr)
    return EXIT_OK if frames and (robots or sheets) else EXIT_PROBLEM


def _write_text(path: Path, text: str, flag: str) -> None:
    """Write a whole file atomically (mobipulator.atomic): all of it or the old one intact."""
    check_output_file(path, flag)
    try:
        atomic_write_text(path, text)
    except OSError as exc:
        raise InvalidValueError(flag, str(path), f"a writable file path ({exc.strerror})") from None


def _write_overlay_image(path: Path, image: Any) -> None:
    """The overlay image, written atomically (a temporary file with the same suffix)."""
    from mobipulator.perception import opencv

    cv2 = opencv()
    with atomic_path(path) as tmp:
        try:
            ok = cv2.imwrite(str(tmp), image)
        except cv2.error:
            ok = False
        if not ok:
            raise InvalidValueError("--overlay", str(path), "a writable image path")


def _video_writer(tmp: Path, path: Path, fps: float, size: tuple[int, int]) -> Any:
    """An OpenCV video writer into ``tmp`` (the temporary file of ``path``)."""
    from mobipulator.perception import opencv, quiet_native_stderr

    cv2 = opencv()
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix.lower() == ".mp4" else "MJPG"))
    with quiet_native_stderr():
        writer = cv2.VideoWriter(str(tmp), fourcc, fps, size)
    if not writer.isOpened():
        raise InvalidValueError("--overlay", str(path), "a writable video path")
    return writer


# --- markers, calibration -------------------------------------------------------------------------


def cmd_markers_print(args: argparse.Namespace) -> int:
    from mobipulator.perception.layout import load_layout
    from mobipulator.perception.markers import write_markers

    layout = load_layout(args.layout)
    check_output_file(args.output, "-o")
    for path in write_markers(layout, args.output, dpi=int(args.dpi)):
        print(f"wrote {path}")
    return EXIT_OK


def _spec(args: argparse.Namespace) -> Any:
    from mobipulator.perception.calibrate import CharucoBoardSpec

    return CharucoBoardSpec(args.squares, args.square, args.marker, args.dictionary)


def cmd_camera_calibrate(args: argparse.Namespace) -> int:
    from mobipulator.perception.calibrate import calibrate
    from mobipulator.perception.io import load_image
    from mobipulator.perception.layout import (
        CameraIntrinsics,
        camera_toml,
        replace_camera_section,
    )

    spec = _spec(args)
    out: Path = args.output
    check_output_file(out, "-o")
    if len(args.images) > MAX_CALIBRATION_PHOTOS:
        raise InvalidValueError(
            "images", f"{len(args.images)} photos", f"at most {MAX_CALIBRATION_PHOTOS} photos"
        )
    # The layout is read (and checked) before the fit, so that a file the fit cannot be put
    # into is refused at once; it is edited as TOML, everything else in it kept.
    old = None
    if out.exists():
        old = read_text(out, "a UTF-8 TOML camera layout", kind="layout file")
        replace_camera_section(old, CameraIntrinsics.ideal((640, 480), 500.0), str(out))
    images = (load_image(p) for p in args.images)
    result = calibrate(images, spec, fit_k3=args.fit_k3)
    if old is not None:
        text = replace_camera_section(old, result.intrinsics, str(out))
    else:
        text = camera_toml(result.intrinsics)
    _write_text(out, text, "-o")
    K = result.intrinsics.matrix
    print(
        f"calibrated from {len(result.used)} of {len(args.images)} images: RMS "
        f"{result.rms_px:.3f} px, fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} cx {K[0, 2]:.1f} "
        f"cy {K[1, 2]:.1f} px; wrote [camera] to {out}"
    )
    for k in result.skipped:
        print(f"skipped {args.images[k]}: board not found (or fewer than 8 corners)")
    for k, first in result.duplicates:
        print(f"skipped {args.images[k]}: the same photo as {args.images[first]}")
    return EXIT_OK


def cmd_camera_board(args: argparse.Namespace) -> int:
    from PIL import Image

    spec = _spec(args)
    px = round(args.px_per_square)
    if args.output.suffix.lower() != ".png":
        raise InvalidValueError("-o", str(args.output), "a file name ending in .png")
    check_output_file(args.output, "-o")
    spec.check_image(px)
    img = spec.image(px_per_square=px)
    dpi = px / (spec.square / 0.0254)
    try:
        with atomic_path(args.output) as tmp:
            Image.fromarray(img).save(tmp, format="PNG", dpi=(dpi, dpi))
    except OSError as exc:
        raise InvalidValueError("-o", str(args.output), f"a writable path ({exc})") from None
    print(
        f"wrote {args.output}: {spec.squares[0]}x{spec.squares[1]} squares of "
        f"{spec.square * 1000:.0f} mm at {dpi:.0f} dpi (print at 100 %)"
    )
    return EXIT_OK
