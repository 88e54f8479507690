"""benchmarks/camera.py runs (one frame per set-up) and prints its table: the four tag detectors,
tags with the outline, and the outline of an untagged sheet, in the same run."""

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
    assert "| 1 m, tilted 0.3 rad | very heavy | 4 tags | pupil-apriltags" in text
    assert text.count("OpenCV aruco + edge refit (default)") == 6
    assert text.count("| no tags, half printed | outline, no prior |") == 6
    assert text.count("| no tags, half printed | outline, prior 2 mm / 0.5 deg off |") == 6
    assert text.count("| tags + outline (default detector) |") == 6
    # every row reports a frame rate
    rows = [line for line in text.splitlines() if line.startswith("| 1 m")]
    assert len(rows) == 42 and all(float(r.rstrip(" |").split("|")[-1]) > 0 for r in rows)
    # a light desk: the outline reports no sheet, and so nothing wrong
    light = [line for line in text.splitlines() if "| light desk |" in line]
    assert len(light) == 2 and all("| 0/2 | 0 |" in line for line in light)
