"""MCAP run logs: a run recorded as it goes reads back message by message with the schemas in
the file, and equals the run's own result; a log cut short (a killed run) reads up to its last
complete chunk; `log info`, `log convert` and `view --log` on them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.cli import main
from mobipulator.control.executor import run_closed_loop
from mobipulator.control.result import RunResult
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.hardware.robot_link import RunLog, write_result_log
from mobipulator.logs.reader import LogContents, log_info, read_log, run_from_log
from mobipulator.logs.recorder import HostTime, RunRecorder, WorldTime, open_run_log
from mobipulator.scenario import default_scenario
from mobipulator.sim import physics_for
from mobipulator.viz.run_replay import run_replay_data

ROOT = Path(__file__).resolve().parents[2]

SCHEMAS = {
    "/tf/true": "foxglove.FrameTransform",
    "/tf/estimate": "foxglove.FrameTransform",
    "/estimate/robot": "foxglove.Odometry",
    "/estimate/sheet": "foxglove.Odometry",
    "/wheels/commanded": "foxglove.JointStates",
    "/slip": "mobipulator.WheelSlip",
    "/camera/measurement": "mobipulator.Measurement",
    "/events": "foxglove.Log",
    "/scene": "foxglove.SceneUpdate",
    "/plans": "mobipulator.Plan",
    "/outcome": "mobipulator.Outcome",
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunResult, Path, LogContents]:
    """The default scenario closed loop on the ideal model, recorded to MCAP."""
    sc = default_scenario()
    physics = physics_for(sc, "ideal")
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    rec = open_run_log(path, sc, physics, mode="closed", physics_name="ideal")
    result = run_closed_loop(sc, physics, SimulatedCamera(physics, sc.sensing), observer=rec)
    rec.finish(result, physics.time)
    rec.close(result)
    return result, path, read_log(path)


def poses(contents: LogContents, topic: str, child: str) -> np.ndarray:
    from mobipulator.logs.messages import pose_of

    return np.array(
        [
            pose_of(m.translation, m.rotation)
            for m in contents.of(topic)
            if m.child_frame_id == child
        ]
    )


def test_every_message_decodes_with_the_schema_stored_in_the_file(recorded) -> None:
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    result, _, c = recorded
    assert c.complete and c.problem is None
    assert c.schemas == SCHEMAS
    # Decoded from the file's FileDescriptorSet, not with this package's classes.
    tf = c.of("/tf/true")[0]
    assert type(tf) is not FrameTransform and tf.DESCRIPTOR.full_name == "foxglove.FrameTransform"
    n = len(result.trace.times)
    counts = {t: len(ms) for t, ms in c.messages.items()}
    assert counts["/tf/true"] == counts["/tf/estimate"] == 2 * (n + 1)
    assert counts["/estimate/sheet"] == counts["/wheels/commanded"] == n
    assert counts["/slip"] == n - 1  # after each step but the last (it ends in /tf/true)
    assert counts["/camera/measurement"] == len(result.trace.measurements)
    assert counts["/plans"] == len(result.plans) and counts["/outcome"] == 1
    # log time is the world's clock, and each message's timestamp is its log time.
    for ms in c.messages.values():
        for log_time, m in ms:
            if hasattr(m, "timestamp"):
                assert m.timestamp.seconds * 10**9 + m.timestamp.nanos == log_time


def test_the_poses_in_the_log_are_the_runs(recorded) -> None:
    result, _, c = recorded
    tr = result.trace
    for child, want in (("robot", tr.true_robot), ("sheet", tr.true_sheet)):
        got = poses(c, "/tf/true", child)
        np.testing.assert_allclose(got[:-1, :2], want[:, :2], atol=1e-12)
        np.testing.assert_allclose(se2.wrap_angle(got[:-1, 2] - want[:, 2]), 0.0, atol=1e-12)
    final = poses(c, "/tf/true", "sheet")[-1]
    np.testing.assert_allclose(final[:2], result.final.T_desk_sheet[:2], atol=1e-12)
    assert abs(se2.wrap_angle(final[2] - result.final.T_desk_sheet[2])) < 1e-12
    est = c.of("/estimate/sheet")
    cov = np.array([np.reshape(list(m.pose_covariance), (6, 6))[:2, :2] for m in est])
    np.testing.assert_allclose(cov, tr.est_cov_sheet, rtol=1e-12, atol=0)
    cmd = np.array([[j.velocity for j in m.joints] for m in c.of("/wheels/commanded")])
    np.testing.assert_array_equal(cmd, tr.commands)
    assert [m.name for m in c.of("/events")] == [e.kind for e in result.events]
    outcome = json.loads(c.of("/outcome")[0].result_json)
    assert outcome == json.loads(json.dumps(result.to_dict()))
    # The ideal model does not slip.
    slip = np.array([list(m.wheel_slip_speed) for m in c.of("/slip")])
    assert slip.shape[1] == 4 and not slip.any()


def test_the_run_rebuilt_from_the_log_draws_the_same_replay(recorded) -> None:
    result, _, c = recorded
    rebuilt, sc = run_from_log(c)
    assert rebuilt.status is result.status and rebuilt.reason == result.reason
    assert len(rebuilt.plans) == len(result.plans)
    assert rebuilt.plans[0][1].to_dict() == result.plans[0][1].to_dict()
    want = run_replay_data(result, default_scenario())
    got = run_replay_data(rebuilt, sc)
    for key in ("true_robot", "true_sheet", "est_sheet", "plans"):
        if key in want:
            np.testing.assert_allclose(
                np.array(got[key], float), np.array(want[key], float), atol=1e-9, err_msg=key
            )


def test_a_run_killed_half_way_leaves_a_log_that_reads(tmp_path) -> None:
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    cmd = [sys.executable, "-m", "mobipulator.cli", "run", "default", "--physics", "friction"]
    proc = subprocess.Popen([*cmd, "--log", str(path)], env=env, stdout=subprocess.DEVNULL)
    seen = 0
    try:
        # Readable while it is being written: complete chunks appear before the run ends.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists():
                c = read_log(path)
                seen = len(c.of("/tf/true"))
                if seen >= 40:
                    break
            time.sleep(0.1)
        assert proc.poll() is None, "the run ended before the log was seen growing"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(10)
    c = read_log(path)
    assert not c.complete and c.of("/outcome") == []
    got = poses(c, "/tf/true", "sheet")
    assert seen // 2 <= len(got)
    # It holds the run from its start, one sample a control step.
    sc = default_scenario()
    np.testing.assert_allclose(got[0], sc.sheet_start, atol=1e-12)
    times = np.array([t for t, _ in c.messages["/estimate/sheet"]])
    np.testing.assert_allclose(np.diff(times), 0.02e9, atol=1e3)
    # The friction model slips: the wheels' slip is logged (and never negative), and the
    # speeds the servos turned differ from those commanded.
    slip = np.array([list(m.wheel_slip_speed) for m in c.of("/slip")])
    assert slip.max() > 0 and slip.min() >= 0
    turned = np.array([[j.velocity for j in m.joints] for m in c.of("/wheels/measured")])
    commanded = np.array([[j.velocity for j in m.joints] for m in c.of("/wheels/commanded")])
    assert len(turned) and not np.allclose(turned, commanded[1 : len(turned) + 1])
    info = log_info(c)
    assert info.outcome is None and not info.complete
    rebuilt, _ = run_from_log(c)
    assert rebuilt.status.value == "failed" and "without the run's outcome" in rebuilt.reason
    # `log recover` copies it into a complete file, message for message.
    fixed = tmp_path / "fixed.mcap"
    assert main(["log", "recover", str(path), "-o", str(fixed)]) == 0
    r = read_log(fixed)
    assert r.complete and r.problem is None and r.metadata == c.metadata
    assert {t: len(v) for t, v in r.messages.items()} == {t: len(v) for t, v in c.messages.items()}
    np.testing.assert_array_equal(poses(r, "/tf/true", "sheet"), got)
    # `view --log` draws it: the picture and the replay page of the run up to where it died.
    assert main(["view", "--log", str(path), "-o", str(tmp_path / "v"), "--quiet"]) == 1
    assert (tmp_path / "v" / "run.png").stat().st_size > 10_000
    html = (tmp_path / "v" / "replay.html").read_text()
    assert "mobipulatorReplay" in html and "without the run" in html


def test_log_info_prints_topics_counts_duration_and_outcome(recorded, capsys) -> None:
    result, path, c = recorded
    assert main(["log", "info", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["topics"]["/tf/true"] == {
        "schema": "foxglove.FrameTransform",
        "messages": len(c.of("/tf/true")),
    }
    assert doc["duration_s"] == pytest.approx(result.time_s, abs=1e-9)
    assert doc["outcome"]["status"] == result.status.value and doc["complete"]
    assert doc["run"]["physics"] == "ideal" and doc["run"]["clock"] == "world"
    assert main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "foxglove.Odometry" in out and f"outcome: {result.status.value}" in out


def test_log_convert_turns_the_json_lines_log_into_mcap(recorded, tmp_path, capsys) -> None:
    result, _, _ = recorded
    jsonl = tmp_path / "run.jsonl"
    log = RunLog.open(jsonl)
    for t, w in zip(result.trace.times, result.trace.commands, strict=True):
        log.write("command", float(t), wheel_speeds=[float(v) for v in w], sent=[0.0] * 4)
    for m in result.trace.measurements:
        log.write("measurement", float(m[0]), robot=list(m[1:4]), sheet=list(m[4:7]))
    write_result_log(log, result)
    log.close()
    out = tmp_path / "run.mcap"
    assert main(["log", "convert", str(jsonl), "-o", str(out)]) == 0
    c = read_log(out)
    assert c.complete
    est = poses(c, "/tf/estimate", "sheet_estimated")
    np.testing.assert_allclose(est[:, :2], result.trace.est_sheet[:, :2], atol=2e-6)  # 6 digits
    assert len(c.of("/wheels/commanded")) == len(result.trace.times)
    assert json.loads(c.of("/outcome")[0].result_json)["status"] == result.status.value
    assert log_info(c).outcome is not None
    # A malformed line: exit 2, one line naming the line and key; no output left behind.
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"kind": "command", "t": 0.0}\n{"kind": "estimate", "t": "soon"}\n')
    capsys.readouterr()
    assert main(["log", "convert", str(bad), "-o", str(tmp_path / "bad.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 2: t" in err[0], err
    assert not (tmp_path / "bad.mcap").exists()


def test_run_log_jsonl_is_the_json_lines_run_log(tmp_path, capsys) -> None:
    path = tmp_path / "run.jsonl"
    assert main(["run", "default", "--open-loop", "--log", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert {"estimate", "plan", "event", "result"} <= {rec["kind"] for rec in lines}
    assert lines[-1]["kind"] == "result" and lines[-1]["final"] == doc["final"]


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["run", "default", "--log", "run.txt"], "--log"),
        (["run", "default", "--log-images"], "--log-images"),
        (["run", "default", "--log", "x.mcap", "--log-images"], "--log-images"),
        (["log", "info", "/etc/hostname"], "MCAP"),
        (["log", "convert", "x.mcap", "-o", "y.mcap"], "FILE"),
        (["view", "default", "plan.json", "--log", "x.mcap"], "--log"),
        (["view"], "scenario"),
    ],
)
def test_bad_log_arguments_exit_2_with_one_line(argv, named, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0] and "Traceback" not in err[0], err


def test_host_time_maps_the_monotonic_clock_to_utc() -> None:
    clock = HostTime()
    before = time.time_ns()
    clock.latest = 10.0
    now = clock.stamp(10.0)
    assert before - 10**8 <= now <= time.time_ns() + 10**8
    # A world time 2 s behind the latest control step is stamped 2 s earlier.
    assert abs((now - clock.stamp(8.0)) - 2 * 10**9) < 10**8
    assert WorldTime().stamp(1.5) == 1_500_000_000
    assert isinstance(RunRecorder([], default_scenario()).clock, WorldTime)


def test_the_live_foxglove_server_advertises_the_topics_on_the_loopback() -> None:
    import asyncio

    import websockets

    from mobipulator.logs.live import FoxgloveLive
    from mobipulator.logs.messages import frame_transform

    live = FoxgloveLive(port=0)
    try:
        rec = RunRecorder([live], default_scenario())
        rec.true_state(0.0, default_state())

        async def advertised() -> set[str]:
            uri = f"ws://127.0.0.1:{live.port}"
            topics: set[str] = set()
            async with websockets.connect(uri, subprotocols=["foxglove.sdk.v1"]) as ws:
                while "/tf/true" not in topics:
                    raw = await asyncio.wait_for(ws.recv(), 5)
                    if isinstance(raw, str):
                        doc = json.loads(raw)
                        if doc.get("op") == "advertise":
                            topics |= {ch["topic"] for ch in doc["channels"]}
            return topics

        # A thread of its own: another test's Playwright may keep an event loop in this one.
        found: list[set[str]] = []
        client = threading.Thread(target=lambda: found.append(asyncio.run(advertised())))
        client.start()
        client.join(20)
        assert found and "/tf/true" in found[0]
        assert live.url.startswith("ws://127.0.0.1:")
        assert frame_transform(0, "desk", "robot", [0, 0, 0]).child_frame_id == "robot"
    finally:
        live.close()


def default_state():  # type: ignore[no-untyped-def]
    from mobipulator.state import State

    sc = default_scenario()
    return State(np.asarray(sc.robot_start, float), sc.shape_start)


def test_ctrl_c_during_a_run_leaves_a_closed_log_without_an_outcome(tmp_path, monkeypatch, capsys):
    from mobipulator.cli import run as run_cli

    real = run_cli.run_closed_loop

    class Interrupting:
        def __init__(self, inner):  # type: ignore[no-untyped-def]
            self.inner, self.samples = inner, 0

        def __getattr__(self, name):  # type: ignore[no-untyped-def]
            return getattr(self.inner, name)

        def sample(self, *a):  # type: ignore[no-untyped-def]
            self.samples += 1
            if self.samples > 30:
                raise KeyboardInterrupt
            self.inner.sample(*a)

    def run(sc, physics, sensor, options, observer):  # type: ignore[no-untyped-def]
        return real(sc, physics, sensor, options, observer=Interrupting(observer))

    monkeypatch.setattr(run_cli, "run_closed_loop", run)
    path = tmp_path / "cut.mcap"
    assert main(["run", "default", "--log", str(path)]) == 130
    c = read_log(path)
    assert c.complete and c.of("/outcome") == []  # closed with its summary, no outcome
    assert len(c.of("/estimate/sheet")) == 30


def test_log_images_records_each_rendered_frame_as_a_jpeg(tmp_path) -> None:
    import cv2

    from mobipulator.cli.log_flags import record_images
    from mobipulator.control.rendered_camera import (
        RenderedCamera,
        scenario_camera,
        scenario_layout,
    )

    sc = default_scenario()
    physics = physics_for(sc, "ideal")
    camera = RenderedCamera(physics, sc.sensing, scenario_layout(sc), scenario_camera(sc))
    rec = open_run_log(tmp_path / "img.mcap", sc, physics, mode="closed", physics_name="ideal")
    record_images(rec, camera)
    frames = []
    camera.renderer.render = lambda state, rng, _r=camera.renderer.render: (
        frames.append(_r(state, rng)) or frames[-1]
    )
    m = camera.measure(0.25, physics.state, np.zeros(6))
    rec.close()
    c = read_log(tmp_path / "img.mcap")
    (image,) = c.of("/camera/image")
    assert image.format == "jpeg" and image.timestamp.nanos == 250_000_000
    decoded = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert decoded.shape[:2] == frames[0].shape[:2]
    # JPEG at quality 80 of the rendered frame: close, not equal.
    diff = np.abs(decoded.astype(float) - frames[0].astype(float)).mean()
    assert diff < 3.0 and m is not None


def test_a_finished_run_recorded_afterwards_equals_its_live_log(recorded, tmp_path) -> None:
    # record_result (the console's MCAP download) writes what the recorder wrote as it ran,
    # less the slip (the trace has none).
    from mobipulator.logs.recorder import record_result

    result, _, live = recorded
    after = tmp_path / "after.mcap"
    counts = record_result(after, result, default_scenario(), physics_name="ideal")
    c = read_log(after)
    assert c.complete and counts == {t: len(ms) for t, ms in c.messages.items()}
    assert counts == {t: len(ms) for t, ms in live.messages.items() if t != "/slip"}
    for topic in SCHEMAS.keys() - {"/slip"}:
        assert c.schemas[topic] == SCHEMAS[topic]
    ra, _ = run_from_log(live)
    rb, _ = run_from_log(c)
    for name in ("times", "true_robot", "true_sheet", "est_robot", "est_sheet", "commands"):
        np.testing.assert_allclose(getattr(rb.trace, name), getattr(ra.trace, name), atol=1e-12)
    np.testing.assert_allclose(rb.trace.est_cov_sheet, ra.trace.est_cov_sheet, atol=1e-15)
    np.testing.assert_array_equal(rb.trace.measurements, ra.trace.measurements)
    np.testing.assert_array_equal(rb.trace.measurement_fates, ra.trace.measurement_fates)
    assert rb.status == ra.status == result.status and rb.events == ra.events
    assert log_info(c).outcome["final"] == result.to_dict()["final"]
