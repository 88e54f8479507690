"""The core install never imports OpenCV; without it a camera command says what to install."""

from __future__ import annotations

import subprocess
import sys

from camera_support import EXAMPLE_LAYOUT

NO_CV2 = "import sys; sys.modules['cv2'] = None; sys.modules['pupil_apriltags'] = None; "


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )


def test_importing_the_package_and_the_cli_loads_no_opencv() -> None:
    p = _run(
        "import sys, mobipulator.perception, mobipulator.cli; "
        "mobipulator.cli.build_parser(); "
        f"mobipulator.perception.load_layout({str(EXAMPLE_LAYOUT)!r}); "
        "print('cv2' in sys.modules, 'pupil_apriltags' in sys.modules)"
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["False", "False"]


def test_missing_opencv_is_one_clear_line() -> None:
    p = _run(
        NO_CV2 + "from mobipulator.cli import main; "
        f"sys.exit(main(['track', 'frame.png', '--layout', {str(EXAMPLE_LAYOUT)!r}]))"
    )
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'mobipulator[camera]'" in lines[0], p.stderr
