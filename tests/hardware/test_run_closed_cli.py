"""`mobipulator robot run-closed`: bad arguments refused before anything opens; a plan tracked
closed loop against the simulated Uno driving the friction model (the virtual world's simulated
camera in place of the tracker on a device)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_run_closed_e2e import CALIBRATION, MISMATCH, SCENARIO, STOPS, board_sleep

from mobipulator.cli import main, robot_closed
from mobipulator.control.executor import ExecutorOptions
from mobipulator.control.result import sheet_goal_error
from mobipulator.control.tracking import PlanReference
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import save_calibration
from mobipulator.hardware.virtual_world import VirtualWorld
from mobipulator.planning.search import SearchPlanner
from mobipulator.scenario import load_scenario
from mobipulator.schedule import Plan, Segment, save_plan
from mobipulator.sim import physics_for
from mobipulator.state import State
from support import work


@pytest.fixture
def files(tmp_path: Path) -> dict[str, str]:
    scenario = tmp_path / "short-carry.toml"
    scenario.write_text(SCENARIO)
    cal = tmp_path / "servos.toml"
    save_calibration(CALIBRATION, cal)
    layout = tmp_path / "camera.toml"
    layout.write_text("# not read: the camera opener is replaced in these tests\n")
    fast = tmp_path / "fast.json"
    sc = load_scenario(scenario)
    save_plan(Plan(sc.robot, (Segment(np.array([0.0, 0.0, 9.0, 9.0]), 0.5, "too fast"),)), fast)
    return {"scenario": str(scenario), "cal": str(cal), "layout": str(layout), "fast": str(fast)}


def no_camera(args, scenario):  # type: ignore[no-untyped-def]
    raise AssertionError("the camera was opened before the arguments were checked")


@pytest.mark.parametrize(
    ("extra", "target", "named"),
    [
        (["--window-s", "0.01"], None, "--window-s"),
        (["--watchdog-ms", "80"], None, "--watchdog-ms"),
        (["--watchdog-ms", "99999"], None, "--watchdog-ms"),
        (["--device", "-1"], None, "--device"),
        (["--layout", "/nonexistent/camera.toml"], None, "--layout"),
        (["--log", "/proc/mobipulator/run.jsonl"], None, "--log"),
        (["--frame-log", "/proc/x.jsonl"], None, "--frame-log"),
        (["--scenario", "default"], None, "--scenario"),
        (["--calibration", "/nonexistent/servos.toml"], None, "servos.toml"),
        ([], "/nonexistent/scenario.toml", "scenario.toml"),
        ([], "fast", "wheel_speeds"),
        (["--stop-band", "1400,1450"], None, "stop_pulse_us"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_naming_the_field(
    files, capsys, monkeypatch, extra, target, named
) -> None:
    monkeypatch.setattr(robot_closed, "open_camera", no_camera)
    tgt = files["scenario"] if target is None else files.get(target, target)
    argv = ["robot", "run-closed", tgt, "--port", "/nonexistent/tty"]
    argv += ["--calibration", files["cal"], "--layout", files["layout"], "--device", "0"]
    code = main([*argv, *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and named in err[0] and "Traceback" not in err[0], err


def test_argparse_refuses_a_flag_out_of_range(files, capsys) -> None:
    argv = ["robot", "run-closed", files["scenario"], "--port", "/x", "--layout", "l", "--device"]
    with pytest.raises(SystemExit) as ex:
        main([*argv, "0", "--camera-wait", "0"])
    assert ex.value.code == 2
    assert "--camera-wait" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ex:
        main([*argv, "0", "--camera-delay", "2"])
    assert ex.value.code == 2
    assert "--camera-delay" in capsys.readouterr().err
    for bad in ("0", "-5", "nan", "1e9"):
        with pytest.raises(SystemExit) as ex:
            main([*argv, "0", "--time-limit", bad])
        assert ex.value.code == 2
        assert "--time-limit" in capsys.readouterr().err


def test_run_closed_tracks_a_plan_on_the_simulated_uno_with_friction(
    firmware_build, simulator_library, files, tmp_path, capsys, monkeypatch
) -> None:
    sc = load_scenario(files["scenario"])
    found = SearchPlanner(speed_fraction=0.8, **ExecutorOptions().planner).plan(sc, **work(10.0))
    plan_path = tmp_path / "carry.json"
    save_plan(found.plan, plan_path)
    # The world: the friction model (slip) under the mismatched servos.
    world = physics_for(sc, "friction")
    with VirtualWorld(
        firmware_build.elf_path, simulator_library, sc, servos=MISMATCH, physics=world
    ) as vw:
        monkeypatch.setattr(
            robot_closed, "open_camera", lambda args, scenario: (vw.feed, lambda: None)
        )
        log = tmp_path / "run.jsonl"
        code = main(
            [
                "robot",
                "run-closed",
                str(plan_path),
                "--scenario",
                files["scenario"],
                "--port",
                vw.port,
                "--calibration",
                files["cal"],
                "--layout",
                files["layout"],
                "--device",
                "0",
                "--log",
                str(log),
                "--json",
            ]
        )
        out = capsys.readouterr().out
        truth = vw.truth()
    doc = json.loads(out)
    # The goal is where the plan takes the sheet from the start the camera saw (here: the
    # scenario's start, within the camera's noise).
    start = State(np.asarray(sc.robot_start, float), sc.shape_start)
    goal = PlanReference(found.plan, start).final.T_desk_sheet
    true_err = sheet_goal_error(truth, goal)
    assert code == 0, doc["reason"]
    assert doc["status"] == "exact" and doc["events"][0]["kind"] == "plan"
    assert doc["events"][0]["detail"] == "the given plan, from the estimate"
    assert true_err[0] < 0.002 and np.degrees(true_err[1]) < 1.0, true_err
    # The JSON's final state is the camera's last view of the world: the truth within its noise.
    np.testing.assert_allclose(doc["final"]["sheet"][:2], truth.T_desk_sheet[:2], atol=0.003)
    robot = doc["robot"]
    assert robot["windows"] > 20 and robot["stop_confirmed"]
    assert tuple(robot["stop_pulses_us"]) == STOPS
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    kinds = {rec["kind"] for rec in lines}
    assert {"command", "measurement", "estimate", "event", "plan", "result"} <= kinds
    commands = [rec for rec in lines if rec["kind"] == "command"]
    assert all(len(c["pulse_us"]) == 4 and c["window_s"] == 0.1 for c in commands)
    assert any(r["kind"] == "note" and "STOP confirmed" in r["text"] for r in lines)
    assert lines[-1]["kind"] == "result" and lines[-1]["status"] == "exact"


def test_ctrl_c_mid_run_confirms_stop_and_exits_130(
    firmware_build, simulator_library, files, capsys, monkeypatch
) -> None:
    sc = load_scenario(files["scenario"])
    with VirtualWorld(firmware_build.elf_path, simulator_library, sc, servos=MISMATCH) as vw:
        feed = vw.feed
        real_poll = feed.poll
        polls = [0]

        def poll():  # type: ignore[no-untyped-def]
            polls[0] += 1
            if polls[0] == 15:  # about 1 s into the plan (0.4 s settle, 0.1 s windows)
                raise KeyboardInterrupt
            return real_poll()

        monkeypatch.setattr(feed, "poll", poll)
        opener = lambda args, scenario: (feed, lambda: None)  # noqa: E731
        monkeypatch.setattr(robot_closed, "open_camera", opener)
        code = main(
            [
                "robot",
                "run-closed",
                files["scenario"],
                "--port",
                vw.port,
                "--calibration",
                files["cal"],
                "--layout",
                files["layout"],
                "--device",
                "0",
            ]
        )
        err = capsys.readouterr().err
        board_sleep(vw, 0.1)
        assert vw.peak_speeds.any()  # it had moved
        assert not vw.speeds().any()  # and every wheel stands
        last = vw.uno.messages[-1][1].message
    assert code == 130
    assert "interrupted; STOP confirmed" in err
    assert isinstance(last, p.Status) and tuple(last.pulse_us) == STOPS
