"""`robot run-closed --log FILE.mcap`: the command's recording path with the robot's clock (the
host's monotonic clock mapped to UTC). The board and the camera are replaced: the executor runs
on the ideal model through the simulated camera, as `run_robot_closed_loop` runs it on the link
(the run on the simulated Uno itself is tests/hardware/test_run_closed_cli.py)."""

from __future__ import annotations

import contextlib
import itertools
import json
import threading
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

    image = np.tile(np.arange(160, dtype=np.uint8), (120, 1))

    def camera_thread(feed) -> None:  # type: ignore[no-untyped-def]
        for _ in range(5):  # what TrackerCamera does with each frame it reads
            feed.on_image(time.monotonic(), image)
            time.sleep(0.01)

    def fake_run(scenario, link, calibration, sensor, **kw):  # type: ignore[no-untyped-def]
        physics = physics_for(scenario, "ideal")
        cam = threading.Thread(target=camera_thread, args=(sensor,))
        cam.start()
        result = run_closed_loop(
            scenario, physics, SimulatedCamera(physics, scenario.sensing), observer=kw["observer"]
        )
        cam.join()
        runs.append(result)
        return robot_link.RobotRunOutcome(result, SimpleNamespace(pulse_us=(1500,) * 4), 70, 0, 0)

    monkeypatch.setattr(robot_link, "run_robot_closed_loop", fake_run)
    monkeypatch.setattr(robot_closed, "connected", lambda args: contextlib.nullcontext(None))
    feed = SimpleNamespace(on_image=None)
    monkeypatch.setattr(robot_closed, "open_camera", lambda args, sc: (feed, lambda: None))
    layout = tmp_path / "camera.toml"
    layout.write_text("# not read\n")
    log = tmp_path / "robot.mcap"
    before = time.time_ns()
    argv = ["robot", "run-closed", "default", "--port", "/dev/null", "--layout", str(layout)]
    code = main([*argv, "--device", "0", "--log", str(log), "--log-images", "--json"])
    after = time.time_ns()
    doc = json.loads(capsys.readouterr().out)
    result = runs[0]
    assert code == 0 and doc["status"] == "exact"
    c = read_log(log)
    info = log_info(c)
    assert c.complete and info.run["clock"] == "host" and info.run["physics"] == "robot"
    assert info.outcome is not None and info.outcome["status"] == "exact"
    times = [t for ms in c.messages.values() for t, _ in ms]
    # UTC, within the command's run; a world time is stamped "now less how far it lies behind
    # the latest step", and this fake robot runs faster than real time, so a late measurement
    # or event may land up to a control window or two before the command's start.
    assert before - 0.5e9 <= min(times) and max(times) <= after
    est = [t for t, _ in c.messages["/estimate/sheet"]]
    assert all(b > a for a, b in itertools.pairwise(est))  # monotonic
    sheet = [
        pose_of(m.translation, m.rotation) for m in c.of("/tf/true") if m.child_frame_id == "sheet"
    ]
    np.testing.assert_allclose(sheet[-1][:2], result.final.T_desk_sheet[:2], atol=1e-12)
    # The camera thread's frames, as JPEG, stamped with the host clock when taken.
    import cv2

    frames = c.messages["/camera/image"]
    assert len(frames) == 5 and all(before <= t <= after for t, _ in frames)
    decoded = cv2.imdecode(np.frombuffer(frames[0][1].data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert decoded.shape == image.shape and np.abs(decoded.astype(int) - image).mean() < 3


def test_robot_status_refuses_an_mcap_frame_log(tmp_path, capsys) -> None:
    # `robot run` and `run-closed` record runs as MCAP; the other commands log frames only.
    code = main(["robot", "status", "--port", "/dev/null", "--log", str(tmp_path / "f.mcap")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--log" in err[0] and "robot run --log" in err[0], err
    assert not (tmp_path / "f.mcap").exists()


def test_the_tracker_camera_hands_each_frame_to_the_feeds_image_hook() -> None:
    from mobipulator.hardware.robot_camera import TrackerCamera
    from mobipulator.hardware.robot_link import ClockedSensor
    from mobipulator.perception.sources import Frame

    images = [np.full((4, 4), i, np.uint8) for i in range(3)]

    class Source:
        def __iter__(self):  # type: ignore[no-untyped-def]
            return iter([Frame(float(i), im) for i, im in enumerate(images)])

        def close(self) -> None:
            pass

    tracked = SimpleNamespace(
        robot=None, sheet=None, reason="no tags", sheet_source=None, sheet_symmetry=None
    )
    tracker = SimpleNamespace(track=lambda image, t, sheet_prior=None: tracked)
    feed = ClockedSensor(0.001, 0.01)
    seen: list[tuple[float, np.ndarray]] = []
    feed.on_image = lambda taken, image: seen.append((taken, image))
    before = time.monotonic()
    cam = TrackerCamera(Source(), tracker, feed, "fake").start()  # type: ignore[arg-type]
    cam._thread.join(5)  # type: ignore[union-attr]
    cam.close()
    assert [im for _, im in seen] == images and all(before <= t for t, _ in seen)
