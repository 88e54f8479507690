"""The command line: exit statuses, --json, --plot, one-line errors, argparse messages."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mobipulator import se2
from mobipulator.cli import main
from mobipulator.robot import DEFAULT_ROBOT, Robot
from mobipulator.scenario import load_scenario
from mobipulator.schedule import Plan, Segment, load_plan, save_plan
from mobipulator.sim import simulate
from support import ROOT, one_error_line
from support import run_cli as run

SCENARIO = str(ROOT / "scenarios" / "a4-carry.toml")
PARK = str(ROOT / "plans" / "parallel-park.json")


def off_the_desk_plan(tmp_path: Path) -> str:
    """A long carry: the sheet leaves the desk, later the hands."""
    plan = Plan(DEFAULT_ROBOT, (Segment(np.array([0.0, 0.0, 4.0, 4.0]), 15.0, "carry"),))
    return str(save_plan(plan, tmp_path / "off.json"))


def test_validate(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "validate", SCENARIO)
    assert code == 0 and "ok" in out and err == ""
    code, out, _ = run(capsys, "validate", SCENARIO, PARK)
    assert code == 0 and "4 segments" in out
    code, out, _ = run(capsys, "validate", "default")
    assert code == 0 and "a4-carry" in out


def test_validate_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(Path(SCENARIO).read_text().replace("half_width = 0.045", "half_width = nan"))
    code, out, err = run(capsys, "validate", str(bad))
    assert code == 2 and out == ""
    line = one_error_line(err, "validate")
    assert str(bad) in line and "robot.half_width = nan" in line and "> 0" in line


def test_validate_plan_over_the_speed_limit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fast = Plan(DEFAULT_ROBOT, (Segment(np.array([7.0, 0.0, 0.0, 0.0]), 1.0),))
    p = save_plan(fast, tmp_path / "fast.json")
    code, _, err = run(capsys, "validate", SCENARIO, str(p))
    assert code == 2 and "max_wheel_speed" in one_error_line(err, "validate")
    code, _, err = run(capsys, "simulate", SCENARIO, str(p))
    assert code == 2 and "segments[0].wheel_speeds" in one_error_line(err, "simulate")


def test_simulate_ok_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "simulate", SCENARIO, PARK, "--no-goal")
    assert code == 0 and "status: ok" in out and err == ""
    # The parallel park breaks no constraint but leaves the sheet short of the goal: exit 1.
    code, out, _ = run(capsys, "simulate", SCENARIO, PARK)
    assert code == 1 and "status: ok" in out and "outside the goal's tolerance" in out
    code, out, _ = run(capsys, "simulate", SCENARIO, PARK, "--json", "--no-goal")
    assert code == 0
    d = json.loads(out)
    assert d["goal_reached"] is False
    assert {"status", "final", "events"} <= set(d)
    assert {"robot", "sheet"} <= set(d["final"])
    expected = simulate(load_scenario(SCENARIO), load_plan(PARK))
    assert d["status"] == "ok" and d["events"] == []
    np.testing.assert_allclose(d["final"]["robot"], se2.wrap_pose(expected.final.T_desk_robot))
    np.testing.assert_allclose(d["final"]["sheet"], se2.wrap_pose(expected.final.T_desk_sheet))
    # The parallel park leaves the sheet where it was and shifts the robot sideways.
    sc = load_scenario(SCENARIO)
    np.testing.assert_allclose(d["final"]["sheet"], sc.sheet_start, atol=1e-12)
    assert d["final"]["robot"][0] == pytest.approx(sc.robot_start[0], abs=1e-12)
    assert d["final"]["robot"][1] != pytest.approx(sc.robot_start[1], abs=1e-3)


def test_simulate_violation_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = off_the_desk_plan(tmp_path)
    code, out, _ = run(capsys, "simulate", SCENARIO, plan, "--json")
    d = json.loads(out)
    assert code == 1 and d["status"] == "violated" and len(d["events"]) == 1
    e = d["events"][0]
    assert e["constraint"] == "sheet_on_desk" and e["segment"] == 0 and e["wheel"] is None
    # The sheet's x+ edge (0.30 + 0.1485) reaches the desk's edge at 0.80 at c w t.
    t = (0.80 - 0.30 - 0.1485) / (DEFAULT_ROBOT.c * 4.0)
    assert abs(e["time"] - t) < 2e-9
    # Where: a leading corner of the sheet, on the desk's edge (not the robot's centre).
    assert e["corner"] in ("x+y+", "x+y-") and e["obstacle"] is None
    assert e["point_desk"][0] == pytest.approx(0.80, abs=1e-9)
    assert abs(e["point_desk"][1] - e["sheet"][1]) == pytest.approx(0.105, abs=1e-12)
    assert -1e-9 <= e["clearance"] <= 0.0
    assert d["final"]["robot"] == pytest.approx(e["robot"]) and d["end_time"] == e["time"]
    code, out, _ = run(capsys, "simulate", SCENARIO, plan, "--keep-going", "--json")
    d = json.loads(out)
    assert code == 1 and [x["constraint"] for x in d["events"]][:1] == ["sheet_on_desk"]
    assert len(d["events"]) >= 3 and d["end_time"] == pytest.approx(15.0)
    code, out, _ = run(
        capsys, "simulate", SCENARIO, plan, "--ignore-constraints", "--json", "--no-goal"
    )
    d = json.loads(out)
    assert code == 0 and d["status"] == "ok" and d["events"] == []
    assert d["constraints_checked"] is False
    assert d["final"]["robot"][0] == pytest.approx(0.15 + DEFAULT_ROBOT.c * 4.0 * 15.0)
    code, out, _ = run(capsys, "simulate", SCENARIO, plan)
    assert code == 1 and "event at" in out and "sheet_on_desk" in out
    assert "(at desk x=0.8000 m, y=" in out and "sheet corner x+y" in out


def test_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "nested" / "trajectory.png"
    code, out, _ = run(capsys, "simulate", SCENARIO, PARK, "--plot", str(png), "--no-goal")
    assert code == 0 and str(png) in out
    img = Image.open(png)
    assert img.format == "PNG" and img.size == (1200, 720)  # 10 x 6 in at 120 dpi
    px = np.asarray(img.convert("RGB"), dtype=float)
    assert px.std() > 20  # not blank
    colours = {tuple(c) for c in px.reshape(-1, 3)[::7].astype(int)}
    assert len(colours) > 50

    # Orange hands and blue feet are drawn (matplotlib tab:orange, tab:blue).
    def near(rgb: tuple[int, int, int]) -> int:
        return int((np.abs(px - rgb).sum(-1) < 30).sum())

    assert near((255, 127, 14)) > 20 and near((31, 119, 180)) > 20
    code, out, _ = run(
        capsys, "simulate", SCENARIO, PARK, "--plot", str(tmp_path / "t.png"), "--json"
    )
    assert code == 1 and json.loads(out)["status"] == "ok"


def test_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad_plan = tmp_path / "bad.json"
    bad_plan.write_text('{"format": "mobipulator-plan", "version": 1, "robot": {}, "segments": []}')
    cases = [
        (("simulate", SCENARIO, str(tmp_path / "none.json")), "readable plan file"),
        (("simulate", str(tmp_path / "none.toml"), PARK), "readable scenario file"),
        (("simulate", SCENARIO, str(bad_plan)), "robot.half_length"),
        (("simulate", SCENARIO, str(tmp_path)), "Is a directory"),
        (("simulate", SCENARIO, PARK, "--plot", "/proc/no/such/dir/x.png"), "--plot"),
        (("info", str(tmp_path / "none.toml")), "readable scenario file"),
        (("validate", SCENARIO, str(bad_plan)), "robot.half_length"),
        (("demo", "--output", "/proc/no/such"), "--output"),
    ]
    for argv, words in cases:
        code, _, err = run(capsys, *argv)
        assert code == 2, argv
        assert words in one_error_line(err, argv[0]), argv


def test_plan_for_another_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    other = Plan(Robot(half_length=0.08), (Segment(np.zeros(4), 1.0),))
    p = save_plan(other, tmp_path / "other.json")
    code, _, err = run(capsys, "simulate", SCENARIO, str(p))
    line = one_error_line(err, "simulate")
    assert code == 2 and "robot.half_length = 0.08" in line and "0.06" in line


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        ((), "required: COMMAND"),
        (("simulate",), "the following arguments are required: scenario, plan"),
        (("simulate", SCENARIO, PARK, "--sample-step", "-1"), "argument --sample-step"),
        (("simulate", SCENARIO, PARK, "--sample-step", "x"), "'x' is not a number"),
        (("simulate", SCENARIO, PARK, "--plot", "out.txt"), "argument --plot"),
        (("simulate", SCENARIO, PARK, "--frobnicate"), "unrecognized arguments: --frobnicate"),
        (("fly",), "invalid choice: 'fly'"),
    ],
)
def test_wrong_arguments_get_argparse_messages(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], words: str
) -> None:
    with pytest.raises(SystemExit) as info:
        main(list(argv))
    assert info.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mobipulator") and "usage:" not in err, err
    assert words in err and "--help" in err


def test_info_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "info")
    assert code == 0
    assert "a = 0.06 m" in out and "translate-right" in out and "hand_on_sheet_1" in out
    for cmd in ("validate", "simulate", "info", "demo"):
        with pytest.raises(SystemExit) as info:
            main([cmd, "--help"])
        assert info.value.code == 0
        assert "usage: mobipulator " + cmd in capsys.readouterr().out


def test_demo_writes_its_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, _ = run(capsys, "demo", "--output", str(tmp_path / "demo"))
    assert code == 0
    for name in ("plan.json", "result.json", "trajectory.png"):
        assert (tmp_path / "demo" / name).stat().st_size > 100
    assert json.loads((tmp_path / "demo" / "result.json").read_text())["status"] == "ok"


def test_demo_that_does_not_reach_the_goal_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A 1 ms budget runs out before the search starts: the (empty) plan is valid, the goal missed.
    code, out, _ = run(capsys, "demo", "--output", str(tmp_path / "demo"), "--time-budget", "0.001")
    assert code == 1
    assert "timeout" in out
    assert json.loads((tmp_path / "demo" / "result.json").read_text())["status"] == "ok"


def test_subprocess_entry_point_never_shows_a_traceback(tmp_path: Path) -> None:
    exe = [sys.executable, "-m", "mobipulator.cli"]
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [\n")
    for argv, status in (
        (["validate", SCENARIO], 0),
        (["simulate", SCENARIO, PARK, "--json", "--no-goal"], 0),
        (["simulate", SCENARIO, PARK, "--json"], 1),
        (["simulate", SCENARIO, off_the_desk_plan(tmp_path)], 1),
        (["validate", str(bad)], 2),
        (["simulate", SCENARIO, PARK, "--plot", "x.jpeg2"], 2),
        (["simulate"], 2),
    ):
        p = subprocess.run(exe + argv, capture_output=True, text=True, timeout=120, check=False)
        assert p.returncode == status, (argv, p.stderr)
        assert "Traceback" not in p.stderr
    p = subprocess.run(
        [*exe, "simulate", SCENARIO, PARK, "--json", "--no-goal"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(p.stdout)["status"] == "ok"


def test_ctrl_c_while_the_command_line_starts_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # Building the parser imports every command's modules (about half a second); Ctrl-C there
    # printed a traceback of the import.
    import mobipulator.cli as cli

    def interrupted(*command: str) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    try:
        code = main(["plan", SCENARIO])
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C while the parser is built escaped main")
    assert code == cli.EXIT_INTERRUPTED == 130
    out, err = capsys.readouterr()
    assert out == "" and err == "interrupted\n"


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_ctrl_c_half_way_through_planning_leaves_no_plan_file(tmp_path: Path) -> None:
    # A real SIGINT to the entry point while the planner works on a task it needs more than its
    # 30 s budget for (hard task small-24: an A4 sheet turned 153 degrees on a 0.5 x 0.4 m desk):
    # one line, status 130, no plan file.
    import signal
    import time

    scenario = tmp_path / "small-24.toml"
    scenario.write_text(
        "[robot]\nstart = [0.198689, 0.199625, 0.214097]\n[desk]\nsize = [0.5, 0.4]\n"
        '[sheet]\npreset = "A4"\nstart = [0.335116, 0.213794, 2.96493]\n'
        "goal = [0.26949, 0.16504, 0.302441]\n"
    )
    out = tmp_path / "plan.json"
    argv = ["plan", str(scenario), "-o", str(out), "--time-budget", "30"]
    p = subprocess.Popen(
        [sys.executable, "-m", "mobipulator.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Signalled once it has used 1 s of CPU (the imports take about 0.5 s), stopped first so
    # that the signal surely lands while the planner works, whatever the machine's load.
    t0 = time.monotonic()
    while _cpu_seconds(p.pid) < 1.0 and p.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    p.send_signal(signal.SIGSTOP)
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGINT)
    p.send_signal(signal.SIGCONT)
    stdout, stderr = p.communicate(timeout=60)
    assert (p.returncode, stderr, stdout) == (130, "interrupted\n", "")
    assert not out.exists()


@pytest.mark.parametrize(("code", "finalised"), [(130, False), (0, True), (2, True)])
def test_the_command_ends_without_finalisation_only_after_an_interruption(
    code: int, finalised: bool
) -> None:
    # ``run`` (the ``mobipulator`` command, ``python -m mobipulator.cli``) ends an interrupted
    # command at once: a signal that landed in native code cannot crash the finalisation then.
    script = (
        "import atexit, sys\n"
        "from mobipulator import cli\n"
        "atexit.register(lambda: print('finalised', file=sys.stderr, flush=True))\n"
        f"cli.main = lambda: (print('interrupted', file=sys.stderr), {code})[1]\n"
        "sys.exit(cli.run())\n"
    )
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert p.returncode == code
    assert p.stderr.splitlines() == ["interrupted", *(["finalised"] if finalised else [])]
