"""`robot run PLAN --log FILE.mcap`: the open-loop plan streamer recorded as MCAP, against the
real firmware in libsimavr behind a pty (the virtual robot of `robot sim`).

Every message is decoded with the schema stored in the file (the reader never uses this
package's classes); the commanded wheel speeds are the plan's, stamped with the host clock at
the times the board was told to start each segment; the QUEUE_SEGMENT frames in the log are
the wire segments sent; the plan, its scene and the outcome are there.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from test_driver_e2e import write_plan

from mobipulator.cli import main
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import (
    nominal_calibration,
    pulses_to_wheel_speeds,
    save_calibration,
)
from mobipulator.hardware.driver import plan_to_wire_segments
from mobipulator.hardware.simavr import PtyBridge, SimulatedUno
from mobipulator.logs.reader import log_info, read_log


def test_robot_run_records_an_mcap_log_of_the_plan_it_streams(
    firmware_build, simulator_library, tmp_path: Path, capsys
) -> None:
    calibration = nominal_calibration()
    cal_path = tmp_path / "servos.toml"
    save_calibration(calibration, cal_path)
    plan = write_plan(
        tmp_path / "plan.json",
        [([1.0, 1.0, 1.0, 1.0], 0.2, "a"), ([-1.0, 1.0, 0.5, -0.5], 0.3, "b")],
    )
    wire = plan_to_wire_segments(plan, calibration)
    log = tmp_path / "run.mcap"
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    before = time.time_ns()
    with PtyBridge(uno) as bridge:
        argv = ["robot", "run", str(tmp_path / "plan.json"), "--port", bridge.port]
        code = main([*argv, "--calibration", str(cal_path), "--log", str(log), "--no-progress"])
    uno.close()
    after = time.time_ns()
    out = capsys.readouterr().out
    assert code == 0 and "completed: 2 of 2 segments run" in out and f"run log: {log}" in out

    c = read_log(log)  # raises unless every message decodes with the file's schema
    assert c.complete and c.problem is None
    assert c.run["clock"] == "host" and c.run["mode"] == "open" and c.run["physics"] == "robot"
    assert c.schemas["/link/frames"] == "mobipulator.LinkFrame"
    assert c.schemas["/wheels/commanded"] == "foxglove.JointStates"
    assert c.schemas["/scene"] == "foxglove.SceneUpdate"
    assert c.schemas["/outcome"] == "mobipulator.Outcome"
    times = [t for ms in c.messages.values() for t, _ in ms]
    assert before <= min(times) and max(times) <= after  # UTC, within the command's run

    # Commanded: each segment's speeds, then zeros at the plan's end and at the confirmed stop.
    commanded = c.messages["/wheels/commanded"]
    speeds = np.array([[j.velocity for j in m.joints] for _, m in commanded])
    want = np.vstack([plan.wheel_speed_array(), np.zeros((2, 4))])
    np.testing.assert_array_equal(speeds, want)
    assert [j.name for j in commanded[0][1].joints] == ["wheel_1", "wheel_2", "wheel_3", "wheel_4"]
    stamps = np.array([t for t, _ in commanded])
    # Stamped at START + each segment's start: 200 ms apart, then the plan's end 300 ms later.
    np.testing.assert_allclose(np.diff(stamps[:3]), [200e6, 300e6], atol=2)
    assert stamps[3] >= stamps[2]
    sent = np.array([[j.velocity for j in m.joints] for m in c.of("/wheels/sent")])
    np.testing.assert_allclose(
        sent[:2], pulses_to_wheel_speeds(calibration, [w.pulse_us for w in wire]), atol=1e-12
    )
    assert np.max(np.abs(sent[:2] - plan.wheel_speed_array())) < 0.05  # 1 us of pulse

    # The link's frames: the QUEUE_SEGMENTs are the wire segments, their bytes decode to them.
    frames = c.of("/link/frames")
    queued = [f for f in frames if f.direction == "tx" and f.type == "QUEUE_SEGMENT"]
    assert [tuple(json.loads(f.fields_json)["pulse_us"]) for f in queued] == [
        w.pulse_us for w in wire
    ]
    for f in queued:
        body = bytes(f.raw).rstrip(b"\0")
        decoded = p.decode_message(p.decode_frame_body(body))
        assert (
            decoded.tag == f.tag
            and list(decoded.message.pulse_us) == json.loads(f.fields_json)["pulse_us"]
        )
    assert any(f.direction == "rx" and f.type == "STATUS_REPLY" for f in frames)
    assert any(e.name == "link" and "port closed" in e.message for e in c.of("/events"))

    # The plan, its drawn path, the predicted poses, the outcome.
    assert json.loads(c.of("/plans")[0].plan_json) == plan.to_dict()
    ids = {e.id for m in c.of("/scene") for e in m.entities}
    assert {"desk", "goal", "plan"} <= ids
    assert {m.child_frame_id for m in c.of("/tf/estimate")} == {
        "robot_estimated",
        "sheet_estimated",
    }
    info = log_info(c)
    assert info.outcome is not None and info.outcome["status"] == "completed"
    assert info.outcome["started"] == info.outcome["wire_segments"] == len(wire)
    assert main(["log", "info", str(log)]) == 0
    assert "/link/frames" in capsys.readouterr().out
    # view --log draws it: the plan's prediction along the commanded segments (nothing measured).
    code = main(["view", "--log", str(log), "-o", str(tmp_path / "view")])
    assert code == 1  # approximate: this plan is not aimed at the scenario's goal
    out = capsys.readouterr().out
    assert "every segment ran; open loop: the poses are the plan's prediction" in out, out
    html = (tmp_path / "view" / "replay.html").read_text()
    assert '"mode": "open"' in html or '"mode":"open"' in html


def test_robot_run_log_of_a_link_that_fails_is_complete_with_the_failure(tmp_path, capsys):
    plan = tmp_path / "plan.json"
    write_plan(plan, [([1.0, 1.0, 1.0, 1.0], 0.2, "a")])
    log = tmp_path / "new" / "run.mcap"  # its folder is made
    missing = str(tmp_path / "no-such-port")
    assert main(["robot", "run", str(plan), "--port", missing, "--log", str(log)]) == 1
    assert "cannot open serial port" in capsys.readouterr().err
    c = read_log(log)
    info = log_info(c)
    assert c.complete and info.outcome is not None and info.outcome["status"] == "failed"
    assert "cannot open serial port" in info.outcome["reason"]
    assert [m.name for m in c.of("/events")] == ["fault"]
    assert json.loads(c.of("/plans")[0].plan_json)["segments"][0]["label"] == "a"
    # --scenario only draws an MCAP log: refused (exit 2) without one.
    argv = ["robot", "run", str(plan), "--port", missing, "--scenario", "default"]
    assert main(argv) == 2
    assert "--scenario" in capsys.readouterr().err


def test_ctrl_c_during_robot_run_leaves_a_log_that_says_so(
    firmware_build, simulator_library, tmp_path: Path, monkeypatch, capsys
) -> None:
    from mobipulator.cli import robot

    class InterruptingBar:  # Ctrl-C on the second status of the run
        def __init__(self) -> None:
            self.calls = 0

        def __call__(self, pr) -> None:  # type: ignore[no-untyped-def]
            self.calls += 1
            if self.calls == 2:
                raise KeyboardInterrupt

        def close(self) -> None:
            pass

    monkeypatch.setattr(robot, "TextProgressBar", InterruptingBar)
    write_plan(tmp_path / "plan.json", [([1.0, 1.0, 1.0, 1.0], 2.0, "long")])
    log = tmp_path / "run.mcap"
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    with PtyBridge(uno) as bridge:
        argv = ["robot", "run", str(tmp_path / "plan.json"), "--port", bridge.port]
        assert main([*argv, "--log", str(log)]) == 130
    uno.close()
    assert "interrupted: " in capsys.readouterr().out
    c = read_log(log)
    info = log_info(c)
    assert c.complete and info.outcome is not None and info.outcome["status"] == "interrupted"
    assert [e.name for e in c.of("/events") if e.name != "link"] == ["stop"]
    speeds = [[j.velocity for j in m.joints] for m in c.of("/wheels/commanded")]
    assert speeds == [[1.0] * 4, [0.0] * 4]  # the segment, then the confirmed stop
