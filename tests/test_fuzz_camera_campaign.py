"""Seeded random mutations of the camera, markers, board, calibration and campaign inputs: only
the project's errors escape, and what is accepted can be run.

Like tests/test_fuzz_inputs.py for scenarios and plans (whose mutation operator this reuses): a
layout, a campaign spec and a results table are mutated at random places with hostile values;
image files are damaged byte by byte and given headers that claim any size; the board and the
calibration get random arguments. Every call must either succeed or raise a
MobipulatorError, and the native detectors (OpenCV, pupil-apriltags) must never crash the
process (a SIGSEGV here kills the test run, which is the point).
"""

from __future__ import annotations

import copy
import importlib.util
import random
import struct
import tomllib
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobipulator.errors import MobipulatorError
from support import ROOT, skip_or_fail
from test_fuzz_inputs import HOSTILE, mutate

LAYOUT: dict[str, Any] = tomllib.loads((ROOT / "examples" / "camera.toml").read_text())
SPEC: dict[str, Any] = {
    "name": "fuzz",
    "scenarios": [str(ROOT / "scenarios" / "a4-carry.toml")],
    "runs": 3,
    "seed": 4,
    "planner": "search",
    "mode": ["ideal", "open-loop"],
    "time_budget": 5.0,
    "vary": {
        "robot.start": {"jitter": [0.002, 0.002, 0.01]},
        "physics.mu_sheet_desk": {"uniform": [0.2, 0.4]},
        "margins.desk": {"normal": [0.01, 0.001]},
    },
}


def _require(*modules: str) -> None:
    for m in modules:
        if importlib.util.find_spec(m) is None:
            skip_or_fail(f"missing {m} (pip install -e '.[test]')")


def _short(exc: Exception) -> None:
    assert "\n" not in str(exc) and len(str(exc)) < 1000, str(exc)


@pytest.mark.parametrize("seed", range(2))
def test_mutated_layouts_raise_only_project_errors(seed: int) -> None:
    _require("tomlkit")
    import tomlkit

    from mobipulator.perception.layout import (
        CameraIntrinsics,
        layout_from_dict,
        replace_camera_section,
    )
    from mobipulator.perception.markers import place
    from mobipulator.perception.render import check_texture_budget

    rng = random.Random(seed)
    camera = CameraIntrinsics.ideal((640, 480), 500.0)
    accepted = 0
    for _ in range(200):
        data = mutate(LAYOUT, rng)
        try:
            layout = layout_from_dict(data, "fuzz.toml")
        except MobipulatorError as exc:
            _short(exc)
            continue
        accepted += 1
        # what is accepted stays within the limits the native code and the drawing need
        for t in layout.all_tags():
            assert np.all(np.abs(t.center) <= 100.0) and 1e-3 <= t.size <= 10.0
        if layout.camera is not None:
            assert 1.0 <= layout.camera.focal_px <= 1e5
        for call, arg in ((place, ()), (check_texture_budget, (2500.0,))):
            try:
                call(layout, *arg)  # type: ignore[operator]
            except MobipulatorError as exc:
                _short(exc)
        # calibration into this layout: edited as TOML, the result loads again
        text = tomlkit.dumps(data)
        out = replace_camera_section(text, camera, "fuzz.toml")
        again = layout_from_dict(tomllib.loads(out), "fuzz.toml")
        assert again.camera is not None and again.camera.size == (640, 480)
        assert len(again.desk) == len(layout.desk)
    assert 0 < accepted < 200


@pytest.mark.parametrize("seed", range(2))
def test_mutated_campaign_specs_raise_only_project_errors(seed: int) -> None:
    from mobipulator.campaign.spec import MAX_ROWS, spec_from_dict

    rng = random.Random(100 + seed)
    accepted = 0
    for _ in range(150):
        data = mutate(SPEC, rng)
        if rng.random() < 0.2:  # the work a spec implies
            data["runs"] = rng.choice([10**7, 10**12, 2**70, 999_999, 1_000_001])
        try:
            spec = spec_from_dict(data, "fuzz.toml", folder=ROOT)
        except MobipulatorError as exc:
            _short(exc)
            continue
        accepted += 1
        assert spec.total_runs <= MAX_ROWS
        assert all(d.size is None or d.size <= 1000 for d in spec.vary)
    assert 0 < accepted < 150


def _results_csv(tmp: Path) -> tuple[Path, Any]:
    """A real results table of SPEC (two runs of the ideal mode, run serially)."""
    from mobipulator.campaign import run_campaign
    from mobipulator.campaign.spec import spec_from_dict

    data = copy.deepcopy(SPEC)
    data.update(runs=2, mode=["ideal"], vary={})
    spec = spec_from_dict(data, "fuzz.toml", folder=ROOT)
    path = tmp / "results.csv"
    run_campaign(spec, path, progress=False)
    return path, spec


def test_mutated_results_tables_raise_only_project_errors(tmp_path: Path) -> None:
    _require("pyarrow")
    from mobipulator.campaign.table import ResultsWriter, load

    path, spec = _results_csv(tmp_path)
    lines = path.read_text().splitlines()
    rng = random.Random(7)
    cells = ["abc", "", "-1", "999999", "1e308", "nan", '"bogus"', '"ideal"', "0", "1.5", "\x00"]
    refused = 0
    for k in range(60):
        rows = [line.split(",") for line in lines]
        for _ in range(rng.randint(1, 3)):
            r = rng.randrange(len(rows))
            c = rng.randrange(len(rows[r]))
            rows[r][c] = rng.choice(cells)
        if rng.random() < 0.1:
            rows = rows[: rng.randrange(1, len(rows) + 1)]
        f = tmp_path / f"m{k}.csv"
        f.write_text("\n".join(",".join(r) for r in rows) + "\n")
        try:
            load(f)
            ResultsWriter(f, spec)  # resuming it: every row must be one of the spec's tasks
        except MobipulatorError as exc:
            _short(exc)
            refused += 1
    for junk in (b"\x89PNG\r\n\x1a\n" + bytes(200), "caf\xe9".encode("latin-1"), b""):
        f = tmp_path / "junk.csv"
        f.write_bytes(junk)
        with pytest.raises(MobipulatorError):
            load(f)
    assert refused > 10


def _png(width: int, height: int, data: bytes | None = None) -> bytes:
    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    raw = data if data is not None else b"".join(b"\0" + bytes(width) for _ in range(height))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


def test_damaged_images_never_reach_the_native_code_unchecked() -> None:
    _require("cv2", "pupil_apriltags")
    import cv2

    from mobipulator.perception.detect import AprilTagDetector, OpenCVDetector
    from mobipulator.perception.io import MAX_IMAGE_PIXELS, MIN_IMAGE_SIDE, decode_image

    rng = random.Random(11)
    nrng = np.random.default_rng(11)
    detectors = [AprilTagDetector("tag36h11"), OpenCVDetector("tag36h11")]
    ok, good = cv2.imencode(".png", nrng.integers(0, 255, (48, 64), dtype=np.uint8))
    assert ok
    samples: list[bytes] = [good.tobytes()]
    for w, h in [(1, 1), (2, 100), (100, 2), (4, 4), (15, 16), (16, 16), (60000, 60000)]:
        samples.append(_png(w, h, b"" if w * h > 10**6 else None))
    for _ in range(60):
        b = bytearray(good.tobytes())
        op = rng.random()
        if op < 0.4:
            for _ in range(rng.randint(1, 8)):
                b[rng.randrange(len(b))] = rng.randrange(256)
        elif op < 0.7:
            b = b[: rng.randrange(len(b))]
        else:  # a header that claims another size
            b[16:24] = struct.pack(">II", rng.choice([0, 1, 3, 17, 2**31 - 1]), rng.randrange(70))
        samples.append(bytes(b))
    decoded = 0
    for data in samples:
        try:
            img = decode_image(data, "image", "fuzz.png")
        except MobipulatorError as exc:
            _short(exc)
            continue
        decoded += 1
        h, w = img.shape
        assert img.dtype == np.uint8 and min(h, w) >= MIN_IMAGE_SIDE
        assert w * h <= MAX_IMAGE_PIXELS
        for det in detectors:
            det.detect(img)
    assert 0 < decoded < len(samples)
    # arrays of any shape and type straight to the detectors: refused, or detected
    for shape in [(1, 1), (2, 100), (100, 1), (4, 4), (3, 40, 40), (40,), (0, 0), (20, 20)]:
        for dtype in (np.uint8, np.float64, np.int32):
            arr = np.zeros(shape, dtype=dtype)
            for det in detectors:
                try:
                    found = det.detect(arr)
                except MobipulatorError as exc:
                    _short(exc)
                    continue
                assert found == [] and arr.ndim == 2 and min(arr.shape) >= MIN_IMAGE_SIDE


def test_random_board_and_calibration_arguments_raise_only_project_errors() -> None:
    _require("cv2")
    from mobipulator.perception.calibrate import CharucoBoardSpec, calibrate
    from mobipulator.perception.io import MAX_IMAGE_PIXELS
    from mobipulator.perception.layout import FAMILIES

    rng = random.Random(5)
    names = [*sorted(FAMILIES), "DICT_99X99_1", "", *HOSTILE[:6]]
    made = 0
    for _ in range(200):
        squares = (rng.choice([1, 2, 3, 5, 7, 12, 40, 41]), rng.choice([2, 3, 5, 9, 40, 100]))
        square = rng.choice([0.01, 0.04, 1.0, 0.0, -1.0])
        marker = rng.choice([0.005, 0.03, 0.04, 2.0])
        px = rng.choice([10, 20, 40, 60, 100, 1000])
        try:
            spec = CharucoBoardSpec(squares, square, marker, rng.choice(names))
            spec.check_image(px)
        except MobipulatorError as exc:
            _short(exc)
            continue
        cols, rows = spec.squares
        assert spec.markers <= FAMILIES[spec.dictionary].count
        assert (cols + 1) * px * (rows + 1) * px <= MAX_IMAGE_PIXELS
        if (cols + 1) * (rows + 1) * px * px <= 400_000:
            img = spec.image(px)
            assert img.shape == ((rows + 1) * px, (cols + 1) * px)
            made += 1
    assert made > 0
    spec = CharucoBoardSpec()
    gray = np.full((48, 64), 90, dtype=np.uint8)
    for images in (
        [],
        [gray],
        [gray, gray, gray],
        [gray, np.zeros((2, 100), dtype=np.uint8)],
        [gray, np.full((64, 48), 90, dtype=np.uint8)],
        [np.zeros((48, 64, 3), dtype=np.float64)] * 3,
    ):
        with pytest.raises(MobipulatorError) as info:
            calibrate(iter(images), spec)
        _short(info.value)
