"""write_visuals, ``mobipulator view`` and ``mobipulator demo``: the files, the paths printed."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from PIL import Image
from viz_support import PLANS, ROOT

from mobipulator.cli import main
from mobipulator.errors import InvalidValueError
from mobipulator.viz import write_visuals
from mobipulator.viz.outputs import animation_suffix


def _printed_paths(text: str) -> dict[str, str]:
    return dict(re.findall(r"^(trajectory|timeline|animation|replay): (.+)$", text, re.M))


def test_write_visuals_writes_four_files(tmp_path, obstacle_result):
    files = write_visuals(obstacle_result, tmp_path / "out", fps=10, length=1.0, progress=False)
    assert set(files) == {"trajectory", "timeline", "animation", "replay"}
    assert [p.name for p in files.values()] == [
        "trajectory.png",
        "timeline.png",
        "animation.gif",
        "replay.html",
    ]
    for kind in ("trajectory", "timeline"):
        with Image.open(files[kind]) as im:
            assert im.format == "PNG"
            assert np.asarray(im.convert("L"), dtype=float).std() > 20
    with Image.open(files["animation"]) as im:
        assert im.format == "GIF" and im.n_frames == 10
    assert "mobipulatorReplay" in files["replay"].read_text()


def test_write_visuals_leaves_out_what_is_not_asked(tmp_path, carry_result):
    files = write_visuals(carry_result, tmp_path, gif=False, html=False)
    assert set(files) == {"trajectory", "timeline"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["timeline.png", "trajectory.png"]
    with pytest.raises(InvalidValueError):
        write_visuals(carry_result, tmp_path, animation_format="avi")


def test_a_plan_without_segments_still_gives_every_file(tmp_path, carry_result, recwarn):
    from mobipulator.sim import simulate

    r = simulate(carry_result.scenario, carry_result.plan.with_segments([]))
    files = write_visuals(r, tmp_path, fps=4, length=1.0, progress=False)
    assert set(files) == {"trajectory", "timeline", "animation", "replay"}
    with Image.open(files["animation"]) as im:
        assert im.n_frames == 4
    assert not [w for w in recwarn if "legend" in str(w.message)]


def test_auto_format_follows_ffmpeg(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    assert animation_suffix("auto") == ".gif"
    fake = tmp_path / "ffmpeg"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    assert animation_suffix("auto") == ".mp4"
    assert animation_suffix("gif") == ".gif"


def test_view_command_writes_and_prints_the_paths(tmp_path, capsys):
    out = tmp_path / "v"
    code = main(
        [
            "view",
            str(ROOT / "scenarios" / "a4-carry.toml"),
            str(PLANS / "carry-and-turn.json"),
            "-o",
            str(out),
            "--fps",
            "8",
            "--length",
            "1",
            "--size",
            "200x150",
        ]
    )
    captured = capsys.readouterr()
    assert code == 0
    paths = _printed_paths(captured.out)
    assert set(paths) == {"trajectory", "timeline", "animation", "replay"}
    for p in paths.values():
        assert (out / p.split("/")[-1]).exists()
    with Image.open(out / "animation.gif") as im:
        assert im.n_frames == 8 and im.size == (200, 150)
    assert "100%" in captured.err  # the progress bar


def test_view_command_exit_status(tmp_path, capsys):
    bad_plan = tmp_path / "bad.json"
    bad_plan.write_text(json.dumps({"format": "mobipulator-plan", "version": 9}))
    assert main(["view", "default", str(bad_plan), "-o", str(tmp_path / "x")]) == 2
    assert "version" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["view", "default", str(PLANS / "sweep.json"), "--size", "big"])
    assert exc.value.code == 2
    assert "WIDTHxHEIGHT" in capsys.readouterr().err


def test_view_command_reports_a_violation_with_status_1(tmp_path, capsys):
    # the box of conftest.obstacle_scenario, as a file
    text = (ROOT / "scenarios" / "a4-carry.toml").read_text()
    box = "[[0.40, 0.50], [0.46, 0.50], [0.46, 0.56], [0.40, 0.56]]"
    text += f'\n[[obstacles]]\nname = "box"\npolygon = {box}\n'
    sc = tmp_path / "box.toml"
    sc.write_text(text)
    out = tmp_path / "o"
    code = main(
        [
            "view",
            str(sc),
            str(PLANS / "carry-and-turn.json"),
            "-o",
            str(out),
            "--quiet",
            "--no-animation",
        ]
    )
    captured = capsys.readouterr()
    assert code == 1
    assert "sheet_clear_of_obstacles" in captured.out
    assert set(_printed_paths(captured.out)) == {"trajectory", "timeline", "replay"}
    assert captured.err == ""  # --quiet


def test_demo_prints_every_picture(tmp_path, capsys):
    out = tmp_path / "demo"
    code = main(["demo", "-o", str(out)])
    captured = capsys.readouterr()
    assert code in (0, 1)
    paths = _printed_paths(captured.out)
    assert set(paths) == {"trajectory", "timeline", "animation", "replay"}
    for p in paths.values():
        assert (out / p.split("/")[-1]).stat().st_size > 1000
