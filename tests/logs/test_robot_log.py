"""`robot run-closed --log FILE.mcap`: the command's recording path with the robot's clock (the
host's monotonic clock mapped to UTC). The board and the camera are replaced: the executor runs
on the ideal model through the simulated camera, as `run_robot_closed_loop` runs it on the link
(the run on the simulated Uno itself is tests/hardware/test_run_closed_cli.py)."""

from __future__ import annotations

import contextlib
import itertools
import json
import time
from types import SimpleNamespace

import numpy as np

from mobipulator.cli import main, robot_closed
from mobipulator.control.executor import run_closed_loop
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.hardware import robot_link
from mobipulator.logs.messages import pose_of
from mobipulator.logs.reader import log_info, read_log
from mobipulator.sim import physics_for


def test_run_closed_writes_an_mcap_log_stamped_with_the_host_clock(tmp_path, monkeypatch, capsys):
    runs = []

    def fake_run(scenario, link, calibration, sensor, **kw):  # type: ignore[no-untyped-def]
        physics = physics_for(scenario, "ideal")
        result = run_closed_loop(
            scenario, physics, SimulatedCamera(physics, scenario.sensing), observer=kw["observer"]
        )
        runs.append(result)
        return robot_link.RobotRunOutcome(result, SimpleNamespace(pulse_us=(1500,) * 4), 70, 0, 0)

    monkeypatch.setattr(robot_link, "run_robot_closed_loop", fake_run)
    monkeypatch.setattr(robot_closed, "connected", lambda args: contextlib.nullcontext(None))
    monkeypatch.setattr(robot_closed, "open_camera", lambda args, sc: (None, lambda: None))
    layout = tmp_path / "camera.toml"
    layout.write_text("# not read\n")
    log = tmp_path / "robot.mcap"
    before = time.time_ns()
    argv = ["robot", "run-closed", "default", "--port", "/dev/null", "--layout", str(layout)]
    code = main([*argv, "--device", "0", "--log", str(log), "--json"])
    after = time.time_ns()
    doc = json.loads(capsys.readouterr().out)
    result = runs[0]
    assert code == 0 and doc["status"] == "exact"
    c = read_log(log)
    info = log_info(c)
    assert c.complete and info.run["clock"] == "host" and info.run["physics"] == "robot"
    assert info.outcome is not None and info.outcome["status"] == "exact"
    times = [t for ms in c.messages.values() for t, _ in ms]
    assert before <= min(times) and max(times) <= after  # UTC, within the command's run
    est = [t for t, _ in c.messages["/estimate/sheet"]]
    assert all(b > a for a, b in itertools.pairwise(est))  # monotonic
    sheet = [
        pose_of(m.translation, m.rotation) for m in c.of("/tf/true") if m.child_frame_id == "sheet"
    ]
    np.testing.assert_allclose(sheet[-1][:2], result.final.T_desk_sheet[:2], atol=1e-12)


def test_robot_run_refuses_an_mcap_frame_log(tmp_path, capsys) -> None:
    plan = tmp_path / "p.json"
    plan.write_text("{}")
    code = main(
        ["robot", "run", str(plan), "--port", "/dev/null", "--log", str(tmp_path / "f.mcap")]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--log" in err[0] and "run-closed" in err[0], err
