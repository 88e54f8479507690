"""The one progress bar: frame counting (renders), fractions (robot runs), dead streams."""

from __future__ import annotations

import io

from mobipulator.cli.robot import TextProgressBar
from mobipulator.hardware.driver import RunProgress
from mobipulator.progress import ProgressBar


def test_robot_run_progress_draws_in_place_on_the_shared_bar() -> None:
    out = io.StringIO()
    bar = TextProgressBar(out, width=10)
    bar(RunProgress(0.5, 1, 4, "carry", 1.0, 2.0))
    bar(RunProgress(0.5, 1, 4, "carry", 1.0, 2.0))  # unchanged: not redrawn
    bar(RunProgress(1.0, 3, 4, "carry", 2.0, 2.0))
    bar.close()
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n")
    assert "[#####.....]  50% segment 2/4 carry" in text and "[##########] 100%" in text


def test_a_closed_stream_turns_the_bar_off() -> None:
    out = io.StringIO()
    out.close()
    with ProgressBar(3, "x", stream=out) as bar:
        bar.update()
        bar.show(0.5, "half")
    assert bar.enabled is False
