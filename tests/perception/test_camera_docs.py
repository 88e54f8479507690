"""docs/camera.md's synthetic-camera example runs as written (from the repository root)."""

from __future__ import annotations

import os
import re

from camera_support import ROOT, require_camera_stack


def test_synthetic_camera_example_runs() -> None:
    require_camera_stack()
    text = (ROOT / "docs" / "camera.md").read_text(encoding="utf-8")
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if "render(" in b]
    assert len(blocks) == 1
    namespace: dict[str, object] = {}
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        exec(compile(blocks[0], "docs/camera.md", "exec"), namespace)
    finally:
        os.chdir(cwd)
    image = namespace["image"]
    assert image.shape == (960, 1280) and image.dtype.name == "uint8"  # type: ignore[attr-defined]
