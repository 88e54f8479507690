"""Every bad input gets exit 2 and one line naming what was wrong, before any work is done.

The table is the answer to a careless or hostile user: malformed, binary, huge, deep and
out-of-range scenario, plan, calibration and CSV files, bad output paths and bad arguments.
Run ``python tests/test_bad_inputs.py`` to count the cases.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from mobipulator.hardware.calibration import calibration_to_toml, nominal_calibration
from support import run_cli

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_TEXT = (ROOT / "scenarios" / "a4-carry.toml").read_text()
SCENARIO = str(ROOT / "scenarios" / "a4-carry.toml")
PLAN: dict[str, Any] = json.loads((ROOT / "plans" / "parallel-park.json").read_text())
PARK = str(ROOT / "plans" / "parallel-park.json")
CALIBRATION_TEXT = calibration_to_toml(nominal_calibration())

DIGITS_400 = "1" + "0" * 400
DIGITS_5000 = "1" + "0" * 5000
DEEP = "[" * 20000 + "]" * 20000


def sub(old: str, new: str, text: str = SCENARIO_TEXT) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# (id, file content: text or bytes) -- each must be refused by `validate` with exit 2.
SCENARIO_CASES: list[tuple[str, str | bytes]] = [
    ("binary", bytes(range(256)) * 4),
    ("latin-1", SCENARIO_TEXT.encode() + b'\ndescription2 = "caf\xe9"\n'),
    ("utf-16", SCENARIO_TEXT.encode("utf-16")),
    ("empty", ""),
    ("not toml", "this is not toml\n"),
    ("400-digit half_length", sub("half_length = 0.06", f"half_length = {DIGITS_400}")),
    ("5000-digit integer", sub("half_length = 0.06", f"half_length = {DIGITS_5000}")),
    ("deep nesting", sub("start = [0.15, 0.30, 0.0]", f"start = {DEEP}")),
    ("half_length 1e308", sub("half_length = 0.06", "half_length = 1e308")),
    ("half_length 5e-324", sub("half_length = 0.06", "half_length = 5e-324")),
    ("half_length 0", sub("half_length = 0.06", "half_length = 0")),
    ("half_length -1", sub("half_length = 0.06", "half_length = -1")),
    ("half_length nan", sub("half_length = 0.06", "half_length = nan")),
    ("half_length inf", sub("half_length = 0.06", "half_length = inf")),
    ("half_length string", sub("half_length = 0.06", 'half_length = "abc"')),
    ("half_length bool", sub("half_length = 0.06", "half_length = true")),
    ("half_length list", sub("half_length = 0.06", "half_length = [0.06]")),
    ("wheel_radius 1e308", sub("wheel_radius = 0.0127", "wheel_radius = 1e308")),
    ("max_wheel_speed 1e308", sub("max_wheel_speed = 4.5", "max_wheel_speed = 1e308")),
    ("max_wheel_speed 5e-324", sub("max_wheel_speed = 4.5", "max_wheel_speed = 5e-324")),
    ("wheel_width 0", sub("wheel_width = 0.008", "wheel_width = 0.0")),
    ("unknown robot key", sub("[robot]", "[robot]\nwheelbase = 0.12")),
    ("robot not a table", sub("[robot]", "robot = 3\n[robot2]")),
    ("robot start 2 numbers", sub("start = [0.15, 0.30, 0.0]", "start = [0.15, 0.30]")),
    ("robot start huge", sub("start = [0.15, 0.30, 0.0]", "start = [1e300, 0.3, 0.0]")),
    ("robot start string", sub("start = [0.15, 0.30, 0.0]", 'start = "here"')),
    ("robot off the desk", sub("start = [0.15, 0.30, 0.0]", "start = [5.0, 5.0, 0.0]")),
    ("desk 1e308", sub("size = [0.80, 0.60]", "size = [1e308, 0.6]")),
    ("desk tiny", sub("size = [0.80, 0.60]", "size = [0.01, 0.6]")),
    ("desk negative", sub("size = [0.80, 0.60]", "size = [0.8, -0.6]")),
    ("desk missing", sub("[desk]\nsize = [0.80, 0.60]", "")),
    ("preset list", sub('preset = "A4"', 'preset = ["A4"]')),
    ("preset number", sub('preset = "A4"', "preset = 4")),
    ("preset unknown", sub('preset = "A4"', 'preset = "A3"')),
    ("preset and size", sub('preset = "A4"', 'preset = "A4"\nsize = [0.3, 0.2]')),
    ("sheet start huge", sub("start = [0.30, 0.30, 0.0]", "start = [0.3, 0.3, 1e300]")),
    ("sheet goal off desk", sub("goal = [0.50, 0.34, 0.3]", "goal = [0.79, 0.34, 0.3]")),
    ("tolerance zero", sub("tolerance = [0.005, 0.035]", "tolerance = [0.0, 0.0]")),
    ("tolerance angle 10", sub("tolerance = [0.005, 0.035]", "tolerance = [0.005, 10.0]")),
    ("margin 5 m", sub("hands = 0.005", "hands = 5.0")),
    ("margin negative", sub("hands = 0.005", "hands = -0.001")),
    ("margin string", sub("hands = 0.005", 'hands = "small"')),
    (
        "obstacle name 3",
        SCENARIO_TEXT + "[[obstacles]]\nname = 3\npolygon = [[0,0],[0.01,0],[0,0.01]]\n",
    ),
    ("obstacle 2 points", SCENARIO_TEXT + "[[obstacles]]\npolygon = [[0.7, 0.5], [0.75, 0.5]]\n"),
    (
        "obstacle crossing",
        SCENARIO_TEXT + "[[obstacles]]\npolygon = [[0.7,0.5],[0.75,0.55],[0.75,0.5],[0.7,0.55]]\n",
    ),
    ("obstacle nan", SCENARIO_TEXT + "[[obstacles]]\npolygon = [[0.7,0.5],[nan,0.5],[0.7,0.55]]\n"),
    (
        "obstacle 5000 vertices",
        SCENARIO_TEXT
        + "[[obstacles]]\npolygon = ["
        + ",".join(f"[{0.7 + 1e-6 * i}, 0.5]" for i in range(5000))
        + "]\n",
    ),
    ("obstacle unknown key", SCENARIO_TEXT + "[[obstacles]]\nshape = 1\n"),
    ("obstacles not a list", sub('name = "a4-carry"', 'name = "a4-carry"\nobstacles = 3')),
    ("planner time_budget string", SCENARIO_TEXT + '[planner]\ntime_budget = "abc"\n'),
    ("planner time_budget 1e9", SCENARIO_TEXT + "[planner]\ntime_budget = 1e9\n"),
    ("planner unknown name", SCENARIO_TEXT + '[planner]\nname = "fly"\n'),
    ("planner unknown key", SCENARIO_TEXT + "[planner]\nspeed = 3\n"),
    ("name empty", sub('name = "a4-carry"', 'name = ""')),
    ("name number", sub('name = "a4-carry"', "name = 3")),
    ("unknown top key", "colour = 1\n" + SCENARIO_TEXT),
]


def plan_with(**changes: Any) -> dict[str, Any]:
    d = json.loads(json.dumps(PLAN))
    for path, value in changes.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        if value is DELETE:
            del node[last]
        else:
            node[int(last) if last.isdigit() else last] = value
    return d


DELETE = object()

# (id, file content) -- each must be refused by `validate SCENARIO PLAN` and `simulate`.
PLAN_CASES: list[tuple[str, str | bytes]] = [
    ("binary", bytes(range(256)) * 4),
    ("latin-1", b'{"format": "caf\xe9"}'),
    ("utf-16", json.dumps(PLAN).encode("utf-16")),
    ("empty", ""),
    ("not json", "{"),
    ("top-level list", "[]"),
    (
        "5000-digit integer",
        json.dumps(PLAN).replace('"duration": 1.0', f'"duration": {DIGITS_5000}'),
    ),
    ("400-digit integer", json.dumps(PLAN).replace('"duration": 1.0', f'"duration": {DIGITS_400}')),
    ("1e400", json.dumps(PLAN).replace('"duration": 1.0', '"duration": 1e400')),
    (
        "deep nesting",
        json.dumps(PLAN).replace('"metadata"', f'"x": {DEEP}, "metadata"', 1)
        if "metadata" in PLAN
        else json.dumps(PLAN)[:-1] + f', "x": {DEEP}}}',
    ),
    ("format wrong", json.dumps(plan_with(format="plan"))),
    ("version true", json.dumps(plan_with(version=True))),
    ("version 1.0", json.dumps(plan_with(version=1.0))),
    ("version 2", json.dumps(plan_with(version=2))),
    ("robot missing", json.dumps(plan_with(robot=DELETE))),
    ("robot list", json.dumps(plan_with(robot=[1, 2]))),
    ("robot half_length missing", json.dumps(plan_with(robot__half_length=DELETE))),
    ("other half_length", json.dumps(plan_with(robot__half_length=0.08))),
    ("other wheel_width", json.dumps(plan_with(robot__wheel_width=0.02))),
    ("other wheel_radius", json.dumps(plan_with(robot__wheel_radius=0.015))),
    (
        "own speed limit 100, 50 rad/s",
        json.dumps(
            plan_with(robot__max_wheel_speed=100.0, segments__0__wheel_speeds=[50.0, 0, 50.0, 0])
        ),
    ),
    ("robot unknown key", json.dumps(plan_with(robot__colour=1))),
    ("half_length 1e308", json.dumps(plan_with(robot__half_length=1e308))),
    ("segments not a list", json.dumps(plan_with(segments={}))),
    ("segment not an object", json.dumps(plan_with(segments=[3]))),
    ("3 wheel speeds", json.dumps(plan_with(segments__0__wheel_speeds=[1, 2, 3]))),
    ("wheel speed string", json.dumps(plan_with(segments__0__wheel_speeds=["1", 0, 0, 0]))),
    ("wheel speed bool", json.dumps(plan_with(segments__0__wheel_speeds=[True, 0, 0, 0]))),
    ("wheel speed 1e300", json.dumps(plan_with(segments__0__wheel_speeds=[1e300, 0, 0, 0]))),
    ("duration negative", json.dumps(plan_with(segments__0__duration=-1))),
    ("duration 1e6", json.dumps(plan_with(segments__0__duration=1e6))),
    ("duration null", json.dumps(plan_with(segments__0__duration=None))),
    ("duration NaN", json.dumps(plan_with(segments__0__duration=1.0)).replace("1.0", "NaN", 1)),
    ("label number", json.dumps(plan_with(segments__0__label=3))),
    ("metadata list", json.dumps(plan_with(metadata=[1]))),
]

CSV_HEADER = "wheel,pulse_us,direction,angle_deg,time_s\n"
# (id, CSV content) -- `calibrate --from-csv` must refuse each.
CSV_CASES: list[tuple[str, str | bytes]] = [
    ("binary", bytes(range(256)) * 4),
    ("latin-1", (CSV_HEADER + "1,1600,forward,360,2.0\n# caf\xe9\n").encode("latin-1")),
    ("empty", ""),
    ("wrong header", "a,b,c\n1,2,3\n"),
    ("wheel 5", CSV_HEADER + "5,1600,forward,360,2.0\n"),
    ("pulse text", CSV_HEADER + "1,fast,forward,360,2.0\n"),
    ("direction unknown", CSV_HEADER + "1,1600,sideways,360,2.0\n"),
    ("time negative", CSV_HEADER + "1,1600,forward,360,-2.0\n"),
    ("too few columns", CSV_HEADER + "1,1600,forward\n"),
    ("time nan", CSV_HEADER + "1,1600,forward,360,nan\n"),
]

# (id, calibration TOML) -- `robot run PLAN --calibration FILE` must refuse each before the port.
CALIBRATION_CASES: list[tuple[str, str | bytes]] = [
    ("binary", bytes(range(256)) * 4),
    ("latin-1", CALIBRATION_TEXT.encode() + b'\n# caf\xe9\nx = "\xe9"\n'),
    ("empty", ""),
    ("not toml", "[wheel\n"),
    ("version true", CALIBRATION_TEXT.replace("version = 1", "version = true")),
    ("version 2", CALIBRATION_TEXT.replace("version = 1", "version = 2")),
    ("format wrong", CALIBRATION_TEXT.replace('"mobipulator-servo-calibration"', '"x"')),
    (
        "stop pulse text",
        CALIBRATION_TEXT.replace("stop_pulse_us = 1500.0", 'stop_pulse_us = "a"', 1),
    ),
    (
        "stop pulse 400 digits",
        CALIBRATION_TEXT.replace("stop_pulse_us = 1500.0", f"stop_pulse_us = {DIGITS_400}", 1),
    ),
    ("deep nesting", CALIBRATION_TEXT + f"\nx = {DEEP}\n"),
]


def write(tmp_path: Path, name: str, content: str | bytes) -> str:
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    return str(p)


def one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], command: str) -> str:
    code, _, err = run_cli(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2, (argv, err)
    assert len(lines) == 1 and lines[0].startswith(f"mobipulator {command}"), err
    assert "Traceback" not in err and len(lines[0]) < 800, err
    return lines[0]


@pytest.mark.parametrize(("case", "content"), SCENARIO_CASES, ids=[c for c, _ in SCENARIO_CASES])
def test_bad_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, content: str | bytes
) -> None:
    path = write(tmp_path, "bad.toml", content)
    line = one_line_exit_2(capsys, ["validate", path], "validate")
    assert path in line


@pytest.mark.parametrize(("case", "content"), PLAN_CASES, ids=[c for c, _ in PLAN_CASES])
def test_bad_plan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, content: str | bytes
) -> None:
    path = write(tmp_path, "bad.json", content)
    line = one_line_exit_2(capsys, ["validate", SCENARIO, path], "validate")
    assert path in line
    # simulate refuses it with the same message: validate accepts what simulate accepts.
    again = one_line_exit_2(capsys, ["simulate", SCENARIO, path], "simulate")
    assert again.split(": error: ")[1] == line.split(": error: ")[1]


@pytest.mark.parametrize(("case", "content"), CSV_CASES, ids=[c for c, _ in CSV_CASES])
def test_bad_measurements_csv(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, content: str | bytes
) -> None:
    path = write(tmp_path, "bad.csv", content)
    out = tmp_path / "cal.toml"
    line = one_line_exit_2(capsys, ["calibrate", "--from-csv", path, "-o", str(out)], "calibrate")
    assert path in line and not out.exists()


@pytest.mark.parametrize(
    ("case", "content"), CALIBRATION_CASES, ids=[c for c, _ in CALIBRATION_CASES]
)
def test_bad_calibration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, content: str | bytes
) -> None:
    path = write(tmp_path, "bad-cal.toml", content)
    argv = ["robot", "run", PARK, "--port", "/nonexistent/tty", "--calibration", path]
    line = one_line_exit_2(capsys, argv, "robot")
    assert path in line


def output_cases(tmp_path: Path) -> list[tuple[list[str], str]]:
    """(argv, command) pairs whose output path is bad; each must fail before any work."""
    folder = tmp_path / "folder"
    folder.mkdir()
    a_file = tmp_path / "a-file.txt"
    a_file.write_text("x")
    long_name = str(tmp_path / ("x" * 300 + ".json"))
    return [
        (["plan", SCENARIO, "-o", str(folder)], "plan"),
        (["plan", SCENARIO, "-o", "/proc/mobipulator/plan.json"], "plan"),
        (["plan", SCENARIO, "-o", long_name], "plan"),
        (["plan", SCENARIO, "-o", "/dev/full"], "plan"),
        (["plan", SCENARIO, "-o", str(a_file / "plan.json")], "plan"),
        (["view", SCENARIO, PARK, "-o", str(a_file)], "view"),
        (["view", SCENARIO, PARK, "-o", "/proc/mobipulator"], "view"),
        (["demo", "-o", str(a_file)], "demo"),
        (
            ["simulate", SCENARIO, PARK, "--plot", str(folder / "x" / ".." / ".." / "folder")],
            "simulate",
        ),
        (["simulate", SCENARIO, PARK, "--plot", "/proc/x.png"], "simulate"),
        (["calibrate", "--from-csv", "m.csv", "-o", str(folder)], "calibrate"),
        (["calibrate", "--from-csv", "m.csv", "-o", "/proc/cal.toml"], "calibrate"),
        (["calibrate", "--from-csv", "m.csv", "-o", "c.toml", "--plot", "x.txt"], "calibrate"),
        (
            ["calibrate", "--from-csv", "m.csv", "-o", "c.toml", "--plot", "/proc/x.png"],
            "calibrate",
        ),
        (["robot", "status", "--port", "/nonexistent", "--log", "/proc/x.jsonl"], "robot"),
        (["robot", "run", PARK, "--port", "/nonexistent", "--log", str(folder)], "robot"),
        (["firmware", "build", "--output-dir", str(a_file)], "firmware"),
        (["firmware", "flash", "--port", "/x", "--output-dir", str(a_file)], "firmware"),
    ]


def argument_cases() -> list[tuple[list[str], str]]:
    return [
        ([], "mobipulator"),
        (["fly"], "mobipulator"),
        (["simulate"], "mobipulator simulate"),
        (["simulate", SCENARIO, PARK, "--sample-step", "1e-9"], "mobipulator simulate"),
        (["simulate", SCENARIO, PARK, "--sample-step", "-1"], "mobipulator simulate"),
        (["simulate", SCENARIO, PARK, "--sample-step", "nan"], "mobipulator simulate"),
        (["simulate", SCENARIO, PARK, "--frobnicate"], "mobipulator"),
        (["plan", SCENARIO, "--time-budget", "1e9"], "mobipulator plan"),
        (["plan", SCENARIO, "--time-budget", "0"], "mobipulator plan"),
        (["plan", SCENARIO, "--time-budget", "inf"], "mobipulator plan"),
        (["plan", SCENARIO, "--planner", "fly"], "mobipulator plan"),
        (["plan", SCENARIO, "--weights", "x=1"], "mobipulator plan"),
        (["plan", SCENARIO, "--planner", "seed", "--weights", "time=1"], "mobipulator plan"),
        (["view", SCENARIO, PARK, "--fps", "0.001"], "mobipulator view"),
        (["view", SCENARIO, PARK, "--fps", "1e9"], "mobipulator view"),
        (["view", SCENARIO, PARK, "--length", "3600"], "mobipulator view"),
        (["view", SCENARIO, PARK, "--size", "1x1"], "mobipulator view"),
        (["view", SCENARIO, PARK, "--max-frames", "1"], "mobipulator view"),
        (["robot", "status", "--port", "/x", "--ready-timeout", "inf"], "mobipulator robot"),
        (["robot", "status", "--port", "/x", "--ready-timeout", "-1"], "mobipulator robot"),
        (["calibrate", "--port", "/x", "-o", "c.toml", "--ready-timeout", "1e9"], "mobipulator"),
        (["calibrate", "--from-csv", "m.csv", "-o", "c.toml", "--mounting", "1,1"], "mobipulator"),
        (["demo", "--time-budget", "-5"], "mobipulator demo"),
    ]


def test_bad_output_paths(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    for argv, command in output_cases(tmp_path):
        one_line_exit_2(capsys, argv, command)
    # Nothing was written anywhere: no plan, no calibration, no temporary file.
    leftovers = {p.name for p in tmp_path.iterdir()}
    assert leftovers == {"folder", "a-file.txt"}, leftovers


def test_bad_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    for argv, prefix in argument_cases():
        code, _, err = run_cli(capsys, *argv)
        lines = err.strip().splitlines()
        assert code == 2, (argv, err)
        assert len(lines) == 1 and lines[0].startswith(prefix) and "Traceback" not in err, err


def test_a_full_standard_output_is_one_line_exit_2() -> None:
    with open("/dev/full", "w") as full:
        p = subprocess.run(
            [sys.executable, "-m", "mobipulator.cli", "info"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
            check=False,
        )
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot write the output: No space left" in lines[0], p.stderr


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        counts = {
            "scenario files": len(SCENARIO_CASES),
            "plan files (validate and simulate)": 2 * len(PLAN_CASES),
            "measurement CSVs": len(CSV_CASES),
            "calibration files": len(CALIBRATION_CASES),
            "output paths": len(output_cases(Path(d))) + 1,
            "arguments": len(argument_cases()),
        }
    for what, n in counts.items():
        print(f"{n:4d}  {what}")
    print(f"{sum(counts.values()):4d}  in all")
