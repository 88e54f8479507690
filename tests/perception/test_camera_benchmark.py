"""benchmarks/camera.py runs (one frame per set-up) and prints its table with both detectors."""

from __future__ import annotations

import subprocess
import sys

from camera_support import ROOT, require_camera_stack


def test_camera_benchmark_runs_tiny(tmp_path) -> None:
    require_camera_stack()
    out = tmp_path / "results.md"
    p = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "camera.py"),
            "--frames",
            "1",
            "--write",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert p.returncode == 0, p.stderr
    text = out.read_text()
    assert "| 1 m, tilted 0.3 rad | very heavy | pupil-apriltags" in text
    assert text.count("OpenCV aruco + edge refit (default)") == 6
    # every row reports a frame rate
    rows = [line for line in text.splitlines() if line.startswith("| 1 m")]
    assert len(rows) == 24 and all(float(r.rstrip(" |").split("|")[-1]) > 0 for r in rows)
