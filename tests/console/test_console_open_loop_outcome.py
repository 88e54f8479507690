"""The console's open-loop robot run (``--port --open-loop``) against a stand-in robot: what the
page sees of the driver's progress, the ending it reports (completed, interrupted, failed) and
the logs it keeps. The real driver over the virtual robot: tests/console/test_console_robot.py;
here the robot side is a stub, so that every ending is reached without a board."""

from __future__ import annotations

import json
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from console_support import SMALL_SCENARIO

from mobipulator.console.session import Console, ConsoleConfig, ConsoleStatus
from mobipulator.control.sensor import Measurement
from mobipulator.hardware import protocol as p
from mobipulator.hardware.driver import DriveStatus, RunProgress, RunResult
from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
from mobipulator.logs.reader import log_info, read_log

STOP_PULSES = (1500, 1490, 1510, 1505)


def status(t_ms: int, state: int = p.State.RUNNING, queue: int = 3) -> p.Status:
    return p.Status(state, 0, queue, 5, 7, t_ms, STOP_PULSES, 40, 1, 0, 500)


class StubRobot:
    """The robot world's side the console uses: ``run_open`` calls ``show`` with two
    progresses (before the first segment, and 0.25 s into segment 1) and then ends as told."""

    def __init__(self, ending: str) -> None:
        self.ending = ending
        self.calibration = model_servo_calibration(ServoModelSettings())
        self.sensor = object() if ending == "camera" else None
        self.shown: list[dict[str, Any]] = []

    def attach_camera(self, offer: Any) -> None:
        pass

    def health(self) -> None:
        return None

    def run_open(self, console: Console, plan: Any, show: Any, log: Any, record: Any) -> RunResult:
        n = len(plan.segments)
        show(RunProgress(0.0, -1, n, "", 0.0, plan.duration), None, False)
        self.shown.append(console.live_dict())
        first = plan.segments[0]
        show(
            RunProgress(0.1, 1, n, plan.segments[1].label, first.duration + 0.25, plan.duration),
            status(1234),
            False,
        )
        self.shown.append(console.live_dict())
        if self.ending == "failed":
            raise OSError("the port went away")
        if self.ending == "camera":  # the camera saw the sheet 3 mm and 0.02 rad off its goal
            sheet = np.asarray(console.scenario.sheet_goal, dtype=float) + np.array(
                [0.003, 0, 0.02]
            )
            console.show_measurement(Measurement(1.5, None, sheet, 0.001, 0.01))
            version = console.live_version
            show(RunProgress(1.0, n - 1, n, "", plan.duration, plan.duration), status(3000), True)
            self.shown.append(console.live_dict())
            assert console.live_version == version + 1
        done = self.ending != "interrupted"
        drive = DriveStatus.COMPLETED if done else DriveStatus.INTERRUPTED
        started = n if done else 2
        return RunResult(drive, n, started, status(2000, state=p.State.IDLE, queue=0), "1.0")


def run_console(ending: str, tmp_path: Path) -> tuple[Console, StubRobot]:
    robot = StubRobot(ending)
    console = Console(
        tomllib.loads(SMALL_SCENARIO), "short.toml", ConsoleConfig(robot=robot, open_loop=True)
    )
    console.start_plan("tester")
    wait(console, ConsoleStatus.PLANNING)
    assert console.status is ConsoleStatus.PLANNED, console.message
    console.start_run("tester")
    wait(console, ConsoleStatus.RUNNING)
    return console, robot


def wait(console: Console, busy: ConsoleStatus) -> None:
    end = time.monotonic() + 60
    while console.status is busy and time.monotonic() < end:
        time.sleep(0.01)
    assert console.worker is not None
    console.worker.join(10)


@pytest.mark.parametrize("ending", ["completed", "interrupted", "failed"])
def test_the_page_sees_the_drive_and_the_planned_poses(ending: str, tmp_path: Path) -> None:
    console, robot = run_console(ending, tmp_path)
    plan = console.planning.plan
    samples = console.plan_doc["samples"]
    before, during = robot.shown
    assert before["drive"] == {
        "segment": -1,
        "segments": len(plan.segments),
        "label": "",
        "elapsed_s": 0.0,
        "total_s": plan.duration,
        "fraction": 0.0,
        "poses": "planned",
        "board": None,
    }
    assert before["wheel_speeds"] == [0.0] * 4  # nothing runs before the first segment
    assert during["drive"]["board"] == {
        "time_ms": 1234,
        "state": "running",
        "pulse_us": list(STOP_PULSES),
        "queue_depth": 3,
    }
    assert during["drive"]["segment"] == 1 and during["drive"]["poses"] == "planned"
    assert during["wheel_speeds"] == [float(v) for v in plan.segments[1].wheel_speeds]
    # No camera: the planned poses of the last sample not after the plan's time.
    t = plan.segments[0].duration + 0.25
    i = int(np.searchsorted(samples["t"], t, side="right")) - 1
    assert during["t_world"] == t
    np.testing.assert_allclose(during["robot"], samples["robot"][i], atol=1e-12)
    np.testing.assert_allclose(during["sheet"], samples["sheet"][i], atol=1e-12)


def test_a_completed_run_is_done_with_its_summary_and_log(tmp_path: Path) -> None:
    console, _ = run_console("completed", tmp_path)
    n = len(console.planning.plan.segments)
    assert console.status is ConsoleStatus.DONE
    assert console.message == (
        f"every segment ran ({n} of {n} segments ran open loop); no camera: the sheet's pose is "
        f"not measured; STOP confirmed, pulses {list(STOP_PULSES)} us"
    )
    summary = {
        "status": "completed",
        "wire_segments": n,
        "started": n,
        "stop_pulses_us": list(STOP_PULSES),
        "frames_ok": 40,
        "frames_bad": 1,
    }
    assert console.drive_result == summary
    assert console.goal_error is None and console.stop_info is None
    note, result = (json.loads(line) for line in console.run_log.splitlines())
    assert note["kind"] == "note" and note["t"] == 0.0
    assert note["text"] == "console open-loop run of short-carry on the robot"
    t = console.planning.plan.segments[0].duration + 0.25  # the live time at the end
    assert result["kind"] == "result" and result["t"] == round(t, 6)
    assert {k: v for k, v in result.items() if k in summary} == summary
    contents = read_log(write(tmp_path, console.plan_run_mcap))
    outcome = log_info(contents).outcome
    assert outcome is not None and outcome["status"] == "completed"
    assert outcome == {
        **summary,
        "reason": "every segment ran",
        "plan": "short-carry",
        "firmware_version": "1.0",
    }
    assert console.log[-1]["kind"] == "run" and console.log[-1]["text"].startswith("done: ")


def test_an_interrupted_run_is_stopped_at_the_live_time(tmp_path: Path) -> None:
    console, _ = run_console("interrupted", tmp_path)
    n = len(console.planning.plan.segments)
    assert console.status is ConsoleStatus.STOPPED
    assert console.message.endswith(
        f"; 2 of {n} segments ran open loop; no camera: the sheet's pose is not measured; "
        f"STOP confirmed, pulses {list(STOP_PULSES)} us"
    )
    t = console.planning.plan.segments[0].duration + 0.25
    assert console.stop_info == {"stopped_at_s": t, "end_time_s": t}
    assert console.drive_result["status"] == "interrupted"
    outcome = log_info(read_log(write(tmp_path, console.plan_run_mcap))).outcome
    assert outcome is not None and outcome["status"] == "interrupted"


def test_a_failed_run_is_failed_with_the_driver_error_and_keeps_its_logs(tmp_path: Path) -> None:
    console, _ = run_console("failed", tmp_path)
    assert console.status is ConsoleStatus.FAILED
    assert console.message == "the robot run failed: the port went away"
    assert console.drive_result is None
    assert "console open-loop run of" in console.run_log
    assert '"result"' not in console.run_log
    outcome = log_info(read_log(write(tmp_path, console.plan_run_mcap))).outcome
    assert outcome == {"status": "failed", "reason": "the port went away", "plan": "short-carry"}
    assert console.log[-1]["kind"] == "error"
    assert console.log[-1]["text"] == "the robot run failed: the port went away"


def write(tmp_path: Path, data: bytes | None) -> Path:
    assert data is not None
    path = tmp_path / "run.mcap"
    path.write_bytes(data)
    return path


def test_with_a_camera_the_page_sees_its_poses_and_the_end_says_where_it_saw_the_sheet(
    tmp_path: Path,
) -> None:
    console, robot = run_console("camera", tmp_path)
    plan = console.planning.plan
    seen = robot.shown[-1]
    assert seen["drive"]["poses"] == "camera" and seen["drive"]["fraction"] == 1.0
    # The plan's end (fraction 1): no speeds commanded; the camera's pose is the one shown.
    assert seen["wheel_speeds"] == [0.0] * 4
    assert seen["seen"]["time"] == 1.5
    assert console.status is ConsoleStatus.DONE
    assert console.goal_error == pytest.approx([0.003, 0.02], abs=1e-12)
    n = len(plan.segments)
    assert console.message == (
        f"every segment ran ({n} of {n} segments ran open loop); the camera sees the sheet "
        f"3.00 mm, 1.15 deg from its goal; STOP confirmed, pulses {list(STOP_PULSES)} us"
    )
