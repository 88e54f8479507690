"""The scenario file (docs/scenario-format.md): every key; one-line errors for malformed files."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.errors import ScenarioError
from mobipulator.robot import Robot
from mobipulator.scenario import default_scenario, default_scenario_text, load_scenario

ROOT = Path(__file__).resolve().parent.parent

FULL = """\
name = "full"
description = "every key"

[robot]
half_length = 0.07
half_width = 0.05
wheel_radius = 0.015
wheel_width = 0.01
max_wheel_speed = 5.0
start = [0.20, 0.35, 0.1]

[desk]
size = [1.0, 0.7]

[sheet]
size = [0.30, 0.21]
start = [0.36, 0.36, 0.1]
goal = [0.6, 0.35, -0.2]
tolerance = [0.004, 0.03]

[margins]
hands = 0.004
feet = 0.006
desk = 0.012
sheet = 0.001
obstacles = 0.007

[planner]
name = "seed"
time_budget = 2.5

[[obstacles]]
name = "mug"
polygon = [[0.85, 0.55], [0.95, 0.55], [0.95, 0.65], [0.85, 0.65]]

[[obstacles]]
polygon = [[0.05, 0.05], [0.15, 0.05], [0.10, 0.12]]
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_every_key_is_read(tmp_path: Path) -> None:
    sc = load_scenario(write(tmp_path, FULL))
    assert sc.name == "full" and sc.description == "every key"
    r = sc.robot
    assert (r.half_length, r.half_width, r.wheel_radius) == (0.07, 0.05, 0.015)
    assert (r.wheel_width, r.max_wheel_speed) == (0.01, 5.0)
    np.testing.assert_array_equal(sc.robot_start, [0.20, 0.35, 0.1])
    np.testing.assert_array_equal(sc.world.desk_size, [1.0, 0.7])
    np.testing.assert_array_equal(sc.world.sheet_size, [0.30, 0.21])
    np.testing.assert_array_equal(sc.sheet_start, [0.36, 0.36, 0.1])
    np.testing.assert_array_equal(sc.sheet_goal, [0.6, 0.35, -0.2])
    assert sc.tolerance == (0.004, 0.03)
    m = sc.world.margins
    assert (m.hands, m.feet, m.desk, m.sheet, m.obstacles) == (0.004, 0.006, 0.012, 0.001, 0.007)
    assert sc.planner == {"name": "seed", "time_budget": 2.5}
    assert len(sc.world.obstacles) == 2
    np.testing.assert_array_equal(sc.world.obstacles[1], [[0.05, 0.05], [0.15, 0.05], [0.10, 0.12]])
    np.testing.assert_allclose(sc.shape_start, se2.relative(sc.sheet_start, sc.robot_start))
    assert sc.source == str(tmp_path / "s.toml")


def test_optional_keys_default(tmp_path: Path) -> None:
    text = """
[robot]
start = [0.15, 0.30, 0.0]
[desk]
size = [0.8, 0.6]
[sheet]
preset = "A4"
start = [0.30, 0.30, 0.0]
goal = [0.50, 0.30, 0.0]
"""
    sc = load_scenario(write(tmp_path, text, "plain.toml"))
    assert sc.name == "plain"  # from the file name
    assert sc.robot.half_length == 0.06 and sc.robot.max_wheel_speed == Robot().max_wheel_speed
    np.testing.assert_array_equal(sc.world.sheet_size, [0.297, 0.210])
    assert sc.tolerance == (0.005, pytest.approx(math.radians(2.0)))
    assert sc.world.obstacles == () and sc.robot_goal is None and sc.planner == {}
    for preset, size in (("A5", [0.210, 0.148]), ("Letter", [0.2794, 0.2159])):
        sc = load_scenario(write(tmp_path, text.replace('"A4"', f'"{preset}"')))
        np.testing.assert_array_equal(sc.world.sheet_size, size)


def test_default_scenario_is_embedded_copy() -> None:
    repo = (ROOT / "scenarios" / "a4-carry.toml").read_bytes()
    assert default_scenario_text().encode() == repo
    sc = default_scenario()
    assert sc.name == "a4-carry"
    assert load_scenario(ROOT / "scenarios" / "a4-carry.toml").robot == sc.robot


BASE = (ROOT / "scenarios" / "a4-carry.toml").read_text()


def replace_line(text: str, key: str, new: str | None, section: str) -> str:
    """Replace (or delete, new=None) the line ``key = ...`` in ``[section]``."""
    out, current, done = [], "", False
    for line in text.splitlines():
        m = re.match(r"^\[+([^\]]+)\]+", line)
        if m:
            current = m.group(1)
        if not done and current == section and re.match(rf"^{key}\s*=", line):
            done = True
            if new is not None:
                out.append(f"{key} = {new}")
            continue
        out.append(line)
    assert done, (section, key)
    return "\n".join(out) + "\n"


# (section, key, new value or None to delete, the key named in the error)
MALFORMED = [
    ("", "name", "5", "name"),
    ("", "name", '""', "name"),
    ("", "description", "[1]", "description"),
    ("robot", "half_length", "-0.06", "robot.half_length"),
    ("robot", "half_length", "0", "robot.half_length"),
    ("robot", "half_width", "nan", "robot.half_width"),
    ("robot", "wheel_radius", "inf", "robot.wheel_radius"),
    ("robot", "wheel_radius", '"1in"', "robot.wheel_radius"),
    ("robot", "wheel_width", "true", "robot.wheel_width"),
    ("robot", "max_wheel_speed", "-6.0", "robot.max_wheel_speed"),
    ("robot", "start", None, "robot.start"),
    ("robot", "start", "[0.15, 0.30]", "robot.start"),
    ("robot", "start", "[0.15, 0.30, nan]", "robot.start"),
    ("robot", "start", '[0.15, "0.30", 0.0]', "robot.start"),
    ("robot", "start", "0.15", "robot.start"),
    ("desk", "size", None, "desk.size"),
    ("desk", "size", "[0.8, -0.6]", "desk.size"),
    ("desk", "size", "[0.8, 0.6, 0.1]", "desk.size"),
    ("desk", "size", "[inf, 0.6]", "desk.size"),
    ("sheet", "preset", '"A3"', "sheet.preset"),
    ("sheet", "preset", None, "sheet.size"),
    ("sheet", "start", None, "sheet.start"),
    ("sheet", "start", "[0.3, 0.3, -nan]", "sheet.start"),
    ("sheet", "goal", None, "sheet.goal"),
    ("sheet", "goal", "[0.5, 0.34]", "sheet.goal"),
    ("sheet", "tolerance", "[0.005, 0.0]", "sheet.tolerance"),
    ("sheet", "tolerance", "[0.005]", "sheet.tolerance"),
    ("margins", "hands", "-0.001", "margins.hands"),
    ("margins", "feet", "nan", "margins.feet"),
    ("margins", "desk", '"1cm"', "margins.desk"),
]


@pytest.mark.parametrize(
    ("section", "key", "new", "named"), MALFORMED, ids=[f"{s}.{k}={n}" for s, k, n, _ in MALFORMED]
)
def test_malformed_scenarios(
    tmp_path: Path, section: str, key: str, new: str | None, named: str
) -> None:
    text = replace_line(BASE, key, new, section)
    check_error(tmp_path, text, named)


def check_error(tmp_path: Path, text: str, named: str) -> ScenarioError:
    p = write(tmp_path, text, "bad.toml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    err = info.value
    assert err.field == named
    msg = str(err)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: {named} = ")  # the file, the key, the value
    assert ": expected " in msg  # what is accepted
    return err


def test_missing_tables_and_unknown_keys(tmp_path: Path) -> None:
    check_error(tmp_path, BASE.replace("[desk]\nsize = [0.80, 0.60]\n", ""), "desk")
    check_error(tmp_path, BASE.replace("[robot]", "[robot]\nwheelbase = 0.12"), "robot.wheelbase")
    check_error(tmp_path, BASE.replace("[desk]", "[desk]\ncolour = 'oak'"), "desk.colour")
    check_error(tmp_path, BASE.replace("[margins]", "[margins]\nhand = 0.01"), "margins.hand")
    check_error(tmp_path, BASE.replace('name = "a4-carry"', 'name = "x"\nspeed = 1'), "speed")
    check_error(tmp_path, BASE.replace("[sheet]", "[sheet]\nsize = [0.3, 0.2]"), "sheet.size")
    check_error(tmp_path, "obstacles = 3\n" + BASE, "obstacles")
    no_desk = BASE.replace("[desk]\nsize = [0.80, 0.60]\n", "")
    check_error(tmp_path, "desk = 5\n" + no_desk, "desk")


def test_obstacles_malformed(tmp_path: Path) -> None:
    ok = "[[obstacles]]\npolygon = [[0.7, 0.05], [0.78, 0.05], [0.78, 0.12]]\n"
    assert len(load_scenario(write(tmp_path, BASE + ok)).world.obstacles) == 1
    for poly, named in (
        ("[[0.7, 0.05], [0.78, 0.05]]", "obstacles[0].polygon"),
        ("[[0.7, 0.05], [0.78, nan], [0.78, 0.12]]", "obstacles[0].polygon"),
        ("[[0.7, 0.05], [0.78, 0.05, 1], [0.78, 0.12]]", "obstacles[0].polygon"),
        ("[[0.7, 0.05], [0.78, 0.12], [0.78, 0.05], [0.7, 0.12]]", "obstacles[0].polygon"),
        ("[[0.7, 0.05], [0.74, 0.05], [0.78, 0.05]]", "obstacles[0].polygon"),
    ):
        check_error(tmp_path, BASE + f"[[obstacles]]\npolygon = {poly}\n", named)
    check_error(tmp_path, BASE + "[[obstacles]]\nshape = 'box'\n", "obstacles[0]")


def test_impossible_starts_and_goals(tmp_path: Path) -> None:
    # A start with the feet on the sheet (robot moved 10 cm forward onto it).
    err = check_error(
        tmp_path, replace_line(BASE, "start", "[0.25, 0.30, 0.0]", "robot"), "robot.start"
    )
    assert "foot_off_sheet" in str(err)
    # A start with a foot too close to the desk's edge (0.09 m from it, margin 0.1 m).
    err = check_error(tmp_path, replace_line(BASE, "desk", "0.1", "margins"), "robot.start")
    assert "wheel_on_desk_3" in str(err)
    # A start with the sheet hanging off the desk (robot and sheet moved to the left edge).
    text = replace_line(BASE, "start", "[0.115, 0.30, 0.0]", "robot")
    text = replace_line(text, "start", "[0.265, 0.30, 0.0]", "sheet")
    text = text.replace("[margins]", "[margins]\nsheet = 0.2")
    err = check_error(tmp_path, text, "sheet.start")
    assert "sheet_on_desk" in str(err)
    # A goal off the desk.
    err = check_error(
        tmp_path, replace_line(BASE, "goal", "[0.75, 0.34, 0.3]", "sheet"), "sheet.goal"
    )
    assert "on the desk (corner" in str(err)
    # An obstacle on the goal.
    err = check_error(
        tmp_path,
        BASE + "[[obstacles]]\npolygon = [[0.48, 0.32], [0.52, 0.32], [0.50, 0.36]]\n",
        "sheet.goal",
    )
    assert "obstacles[0]" in str(err)
    # An obstacle on the start.
    err = check_error(
        tmp_path,
        BASE + "[[obstacles]]\npolygon = [[0.28, 0.28], [0.32, 0.28], [0.30, 0.32]]\n",
        "sheet.start",
    )
    assert "sheet_clear_of_obstacles" in str(err)
    # A robot goal that breaks a constraint.
    check_error(
        tmp_path,
        BASE.replace(
            "start = [0.15, 0.30, 0.0]", "start = [0.15, 0.30, 0.0]\ngoal = [0.9, 0.3, 0.0]"
        ),
        "robot.goal",
    )


def test_syntax_and_file_errors(tmp_path: Path) -> None:
    p = write(tmp_path, BASE + "\n[robot\n", "broken.toml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value).startswith(f"{p}: (syntax) = ") and "\n" not in str(info.value)
    with pytest.raises(ScenarioError, match="readable scenario file"):
        load_scenario(tmp_path / "missing.toml")
    p = tmp_path / "latin1.toml"
    p.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match=r"UTF-8 TOML scenario .* is not UTF-8"):
        load_scenario(p)


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_example_scenarios_load_and_document_themselves(path: Path) -> None:
    sc = load_scenario(path)
    text = path.read_text()
    assert text.startswith("#"), "each example scenario starts with a comment header"
    assert sc.name == tomllib.loads(text).get("name", path.stem)


PHYSICS = """
[physics]
model = "friction"
mu_wheel_desk = 0.6
mu_wheel_sheet = 0.85
mu_sheet_desk = 0.25
robot_mass = 0.4
robot_com = [0.01, -0.005]
sheet_mass = 0.0045
wheel_speed_gain = [1.0, 0.98, 1.01, 1.0]
wheel_speed_offset = [0.0, 0.01, 0.0, -0.02]
wheel_radius = [0.0127, 0.0127, 0.0126, 0.0128]
stall_torque = 0.31
slip_noise = 0.01
sheet_grid = 8
step = 0.004
seed = 11
solver = "clarabel"
"""


def test_physics_table_every_key(tmp_path: Path) -> None:
    sc = load_scenario(write(tmp_path, BASE + PHYSICS))
    p = sc.physics
    assert (p.model, p.solver, p.sheet_grid, p.seed) == ("friction", "clarabel", 8, 11)
    assert (p.mu_wheel_desk, p.mu_wheel_sheet, p.mu_sheet_desk) == (0.6, 0.85, 0.25)
    assert (p.robot_mass, p.robot_com, p.sheet_mass) == (0.4, (0.01, -0.005), 0.0045)
    assert p.wheel_speed_gain == (1.0, 0.98, 1.01, 1.0)
    assert p.wheel_speed_offset == (0.0, 0.01, 0.0, -0.02)
    assert p.wheel_radius == (0.0127, 0.0127, 0.0126, 0.0128)
    assert (p.stall_torque, p.slip_noise, p.step) == (0.31, 0.01, 0.004)
    assert default_scenario().physics.model == "ideal"


PHYSICS_MALFORMED = [
    ("model", '"mujoco"'),
    ("mu_wheel_desk", "-0.1"),
    ("mu_sheet_desk", "nan"),
    ("mu_wheel_sheet", '"high"'),
    ("robot_mass", "0"),
    ("sheet_mass", "-0.005"),
    ("robot_com", "[0.0]"),
    ("robot_com", "[0.05, 0.03]"),
    ("wheel_speed_gain", "[1.0, 1.0, 1.0]"),
    ("wheel_speed_gain", "[1.0, 1.0, 0.0, 1.0]"),
    ("wheel_speed_offset", "[0.0, 0.0, 0.0, inf]"),
    ("wheel_radius", "[0.01, 0.01, 0.01, -0.01]"),
    ("stall_torque", "-1"),
    ("slip_noise", "inf"),
    ("sheet_grid", "1"),
    ("sheet_grid", "5.0"),
    ("step", "0"),
    ("step", "1.0"),
    ("seed", "-1"),
    ("solver", '"ipopt"'),
    ("friction", "0.5"),
]


@pytest.mark.parametrize(
    ("key", "value"), PHYSICS_MALFORMED, ids=[f"{k}={v}" for k, v in PHYSICS_MALFORMED]
)
def test_physics_table_malformed(tmp_path: Path, key: str, value: str) -> None:
    check_error(tmp_path, BASE + f"\n[physics]\n{key} = {value}\n", f"physics.{key}")
