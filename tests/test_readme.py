"""The README's Python example runs and does what its comments say."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_example_runs() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no Python example"
    namespace: dict[str, object] = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[0], "README.md", "exec"), namespace)
    result = namespace["result"]
    # A straight carry at 2 rad/s on 1.27 cm wheels moves the robot at 25.4 mm/s.
    np.testing.assert_allclose(
        namespace["robot_twist"](namespace["robot"], namespace["w"]), [0.0254, 0.0, 0.0], atol=1e-12
    )
    assert result.status == "ok"  # type: ignore[attr-defined]
    assert out.getvalue().splitlines()[0] == "[0.0254 0.     0.    ]"
