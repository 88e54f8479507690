"""Record a run as it happens: an MCAP file (and optionally a live Foxglove stream).

:class:`RunRecorder` is a :class:`~mobipulator.control.observer.RunObserver`: the executor tells
it every control step, measurement, event and plan, and it writes them at once as the messages
of :mod:`mobipulator.logs.messages` on the topics of :data:`TOPICS`. The MCAP file is written
in chunks closed every ``chunk_s`` of world time (and at most one second of wall time apart),
each flushed to the file as it closes, so a reader sees the run up to its last complete chunk
while it is being written, and a run that dies leaves every chunk it closed readable
(:func:`mobipulator.logs.reader.read_log` stops at the torn end).

Timestamps (``log_time`` and each message's ``timestamp``): :class:`WorldTime` for a
simulation (the world's clock, ns from 0); :class:`HostTime` for the robot (the host's
monotonic clock mapped to UTC when the log opened).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np

from mobipulator import __version__, se2
from mobipulator.control.result import RunEvent, RunResult
from mobipulator.control.sensor import Measurement
from mobipulator.control.tracking import PlanReference
from mobipulator.geometry import rectangle_corners
from mobipulator.logs import messages as msg
from mobipulator.scenario import Scenario, default_scenario_text
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: topic -> what it carries (docs/logs.md has the table with the schemas).
TOPICS = {
    "/tf/true": "foxglove.FrameTransform desk->robot, desk->sheet: the true poses",
    "/tf/estimate": "foxglove.FrameTransform desk->robot_estimated, desk->sheet_estimated",
    "/estimate/robot": "foxglove.Odometry: the estimated robot and its covariance",
    "/estimate/sheet": "foxglove.Odometry: the estimated sheet and its covariance",
    "/wheels/commanded": "foxglove.JointStates: the wheel speeds commanded [rad/s]",
    "/wheels/measured": "foxglove.JointStates: the wheel speeds the servos turned [rad/s]",
    "/slip": "mobipulator.WheelSlip: each wheel's and the sheet's slip speed [m/s]",
    "/camera/measurement": "mobipulator.Measurement: the poses a camera frame gave",
    "/camera/image": "foxglove.CompressedImage: the camera's frames (JPEG, --log-images)",
    "/events": "foxglove.Log: plans, replans, faults, stops",
    "/scene": "foxglove.SceneUpdate: desk, obstacles, goal, sheet and robot outlines, plans",
    "/plans": "mobipulator.Plan: every plan and the state it starts from",
    "/outcome": "mobipulator.Outcome: the run's result (absent when the run died)",
    "/wheels/sent": "foxglove.JointStates: the wheel speeds the sent pulse widths give [rad/s]",
    "/link/frames": "mobipulator.LinkFrame: every frame of the robot's serial link (robot run)",
}

#: Name of the MCAP metadata record that describes the run.
RUN_METADATA = "mobipulator.run"


class Clock(Protocol):
    """Maps a world time [s] to a log time [ns]."""

    name: str

    def stamp(self, t: float) -> int: ...


class WorldTime:
    """The world's clock of a simulation: ``t`` [s] as ns from 0."""

    name = "world"

    def stamp(self, t: float) -> int:
        return msg.ns(t)


class HostTime:
    """The host's monotonic clock mapped to UTC (for the robot).

    The map is fixed when the clock is made (``time.time_ns()`` against
    ``time.monotonic_ns()``), so a change of the wall clock during the run does not bend the
    log. A world time is stamped with the monotonic time at which the world reached it: now,
    less how far it lies behind the latest control step's world time.
    """

    name = "host"

    def __init__(self) -> None:
        self._utc0 = time.time_ns()
        self._mono0 = time.monotonic_ns()
        self.latest = 0.0

    def stamp(self, t: float) -> int:
        now = self._utc0 + time.monotonic_ns() - self._mono0
        return now - msg.ns(max(0.0, self.latest - t))

    def stamp_monotonic(self, mono_s: float) -> int:
        """The UTC ns of the monotonic time ``mono_s`` [s] (a camera frame's)."""
        return self._utc0 + msg.ns(mono_s) - self._mono0


class Sink(Protocol):
    """Where messages go: an MCAP file, a live server."""

    def write(self, topic: str, message: Any, log_time_ns: int) -> None: ...

    def flush(self) -> None: ...

    def close(self, metadata: dict[str, str] | None = None) -> None: ...


class McapSink:
    """An MCAP file written with the ``mcap`` library (zstd chunks, protobuf messages)."""

    def __init__(self, path: str | Path, metadata: dict[str, str]) -> None:
        msg.require_logs()
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        # check_output_file accepts a folder that can be created: create it.
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = self.path.open("wb")
        # Chunks are closed by flush(), not by size: 16 MiB only bounds a chunk of images.
        self._writer = Writer(
            self._file, chunk_size=16 * 1024 * 1024, compression=CompressionType.ZSTD
        )
        self._writer.start(profile="", library=f"mobipulator {__version__}")
        self._writer.add_metadata(RUN_METADATA, metadata)
        self._file.flush()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._closed = False

    def _channel(self, topic: str, message: Any) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            from mcap_protobuf.schema import register_schema

            name = type(message).DESCRIPTOR.full_name
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._schemas[name] = register_schema(self._writer, type(message))
            cid = self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=sid
            )
        return cid

    def write(self, topic: str, message: Any, log_time_ns: int) -> None:
        cid = self._channel(topic, message)
        self._writer.add_message(cid, log_time_ns, message.SerializeToString(), log_time_ns)

    def flush(self) -> None:
        self._writer.flush()

    def close(self, metadata: dict[str, str] | None = None) -> None:
        if self._closed:
            return
        self._closed = True
        if metadata:
            self._writer.add_metadata(RUN_METADATA + ".outcome", metadata)
        self._writer.finish()
        self._file.close()


def scenario_text(scenario: Scenario) -> str:
    """The TOML text a scenario came from (the embedded default's, or its file's); "" when it
    was made in memory."""
    src = scenario.source or ""
    if src.startswith("<embedded"):
        return default_scenario_text()
    p = Path(src)
    if src and p.is_file():
        return p.read_text(encoding="utf-8")
    return ""


def run_metadata(scenario: Scenario, mode: str, physics: str, clock: str) -> dict[str, str]:
    """The ``mobipulator.run`` metadata: what the reader needs to redraw the run."""

    def pose(v: Any) -> str:
        return json.dumps([float(x) for x in np.asarray(v, dtype=float)])

    return {
        "version": __version__,
        "scenario": scenario.name,
        "scenario_toml": scenario_text(scenario),
        "robot_start": pose(scenario.robot_start),
        "sheet_start": pose(scenario.sheet_start),
        "sheet_goal": pose(scenario.sheet_goal),
        "mode": mode,
        "physics": physics,
        "clock": clock,
    }


_DESK = (0.55, 0.45, 0.3, 1.0)
_OBSTACLE = (0.8, 0.2, 0.2, 1.0)
_GOAL = (0.2, 0.7, 0.2, 1.0)
_SHEET = (0.95, 0.95, 0.95, 1.0)
_ESTIMATE = (0.3, 0.5, 1.0, 0.8)
_ROBOT = (0.2, 0.2, 0.2, 1.0)
_PLAN = (1.0, 0.6, 0.0, 1.0)


def _box(size: FloatArray) -> FloatArray:
    return rectangle_corners(np.zeros(3), size)


def static_scene(scenario: Scenario) -> list[dict[str, Any]]:
    """Entities drawn once: desk, obstacles and goal in ``desk``; sheet and robot outlines in
    their frames (true and estimated)."""
    w = scenario.world
    r = scenario.robot
    desk = np.array([[0, 0], [w.desk_size[0], 0], w.desk_size, [0, w.desk_size[1]]], float)
    sheet = _box(w.sheet_size)
    robot = _box(np.array([2 * (r.half_length + r.wheel_radius), 2 * r.half_width + r.wheel_width]))
    return [
        {"id": "desk", "frame": "desk", "lines": [(desk, _DESK, True)]},
        {
            "id": "obstacles",
            "frame": "desk",
            "lines": [(np.asarray(o, float), _OBSTACLE, True) for o in w.obstacles],
        },
        {
            "id": "goal",
            "frame": "desk",
            "lines": [(rectangle_corners(scenario.sheet_goal, w.sheet_size), _GOAL, True)],
        },
        {"id": "sheet", "frame": "sheet", "lines": [(sheet, _SHEET, True)]},
        {"id": "sheet_estimated", "frame": "sheet_estimated", "lines": [(sheet, _ESTIMATE, True)]},
        {"id": "robot", "frame": "robot", "lines": [(robot, _ROBOT, True)]},
        {"id": "robot_estimated", "frame": "robot_estimated", "lines": [(robot, _ESTIMATE, True)]},
    ]


#: [s] spacing of the points of a planned path in the scene.
PLAN_PATH_STEP_S = 0.1


def plan_paths(plan: Plan, start: State) -> tuple[FloatArray, FloatArray]:
    """(robot (N, 2), sheet (N, 2)) [m] centre paths of ``plan`` from ``start``."""
    states = PlanReference(plan, start).sampled(PLAN_PATH_STEP_S)
    robot = np.array([s.T_desk_robot[:2] for s in states])
    sheet = np.array([s.T_desk_sheet[:2] for s in states])
    return robot, sheet


class RunRecorder:
    """Writes one run to ``sinks`` as it happens (module docstring).

    Args:
        sinks: where the messages go (an :class:`McapSink`, a live server).
        scenario: drawn once into ``/scene``.
        physics: the world being run; after each step its ``slip()`` and, where it has them,
            the wheel speeds its servos turned (``last_wheel_speeds``) are logged.
        clock: :class:`WorldTime` (default) or :class:`HostTime`.
        chunk_s: [s] of world time per MCAP chunk.
    """

    def __init__(
        self,
        sinks: Iterable[Sink],
        scenario: Scenario,
        physics: Any = None,
        clock: Clock | None = None,
        chunk_s: float = 0.5,
    ) -> None:
        self.sinks = list(sinks)
        self.scenario = scenario
        self.physics = physics
        self.clock: Clock = clock or WorldTime()
        self.chunk_s = chunk_s
        self._last_flush_t = -math.inf
        self._last_flush_wall = time.monotonic()
        self._stepped = False
        self._scene_written = False
        self.counts: dict[str, int] = {}
        # The robot's camera thread writes images while the executor's thread writes the rest.
        self._lock = threading.Lock()

    def _write(self, topic: str, message: Any, t_ns: int) -> None:
        with self._lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1
            for s in self.sinks:
                s.write(topic, message, t_ns)

    def write(self, topic: str, message: Any, t_ns: int) -> None:
        """A message of ``topic`` stamped ``t_ns`` by the caller (the robot's plan streamer,
        :mod:`mobipulator.logs.plan_run`, which has no world clock); the chunk is closed at
        least once a second of wall time. Any thread."""
        self._write(topic, message, t_ns)
        wall = time.monotonic()
        if wall - self._last_flush_wall >= 1.0:
            with self._lock:
                self._last_flush_wall = wall
                for s in self.sinks:
                    s.flush()

    def _scene(self, t_ns: int) -> None:
        if not self._scene_written:
            self._scene_written = True
            self._write("/scene", msg.scene_update(t_ns, static_scene(self.scenario)), t_ns)

    def _maybe_flush(self, t: float) -> None:
        wall = time.monotonic()
        if t - self._last_flush_t >= self.chunk_s or wall - self._last_flush_wall >= 1.0:
            if self._last_flush_t > -math.inf:
                with self._lock:
                    for s in self.sinks:
                        s.flush()
            self._last_flush_t, self._last_flush_wall = t, wall

    def true_state(self, t: float, true: State) -> None:
        """The true poses at world time ``t`` [s] on ``/tf/true``."""
        k = self.clock.stamp(t)
        self._write("/tf/true", msg.frame_transform(k, "desk", "robot", true.T_desk_robot), k)
        self._write("/tf/true", msg.frame_transform(k, "desk", "sheet", true.T_desk_sheet), k)

    def sample(
        self, t: float, true: State, est_x: FloatArray, est_P: FloatArray, w: FloatArray
    ) -> None:
        if isinstance(self.clock, HostTime):
            self.clock.latest = t
        k = self.clock.stamp(t)
        self._scene(k)
        self._maybe_flush(t)
        self.true_state(t, true)
        robot, sheet = est_x[0:3], est_x[3:6]
        self._write("/tf/estimate", msg.frame_transform(k, "desk", "robot_estimated", robot), k)
        self._write("/tf/estimate", msg.frame_transform(k, "desk", "sheet_estimated", sheet), k)
        self._write(
            "/estimate/robot", msg.odometry(k, "robot_estimated", robot, est_P[0:3, 0:3]), k
        )
        self._write(
            "/estimate/sheet", msg.odometry(k, "sheet_estimated", sheet, est_P[3:6, 3:6]), k
        )
        self._write("/wheels/commanded", msg.joint_states(k, w), k)
        if self._stepped and self.physics is not None:
            self._after_step(k)
        self._stepped = True

    def _after_step(self, k: int) -> None:
        """What the physics tells of the step that just ended (stamped at its end)."""
        turned = getattr(self.physics, "last_wheel_speeds", None)
        if turned is not None:
            self._write("/wheels/measured", msg.joint_states(k, turned), k)
        slip = self.physics.slip()
        self._write(
            "/slip",
            msg.wheel_slip(k, slip.wheel_slip_speed, slip.wheel_surface, slip.sheet_slip_speed),
            k,
        )

    def measurement(self, m: Measurement, fates: tuple[str, str]) -> None:
        k = self.clock.stamp(m.time)
        self._write("/camera/measurement", msg.measurement(k, m.robot, m.sheet, fates), k)

    def image(self, t: float, jpeg: bytes) -> None:
        """A camera frame (JPEG bytes) taken at world time ``t`` [s]."""
        k = self.clock.stamp(t)
        self._write("/camera/image", msg.compressed_image(k, jpeg), k)

    def host_image(self, mono_s: float, jpeg: bytes) -> None:
        """A camera frame (JPEG bytes) taken at the host's monotonic time ``mono_s`` [s] (the
        robot's camera; any thread)."""
        if not isinstance(self.clock, HostTime):
            raise TypeError("host_image needs the recorder's clock to be HostTime")
        k = self.clock.stamp_monotonic(mono_s)
        self._write("/camera/image", msg.compressed_image(k, jpeg), k)

    def event(self, event: RunEvent) -> None:
        k = self.clock.stamp(event.time)
        kind = str(event.kind)
        level = msg.LOG_LEVELS.get(kind, "INFO")
        self._write("/events", msg.log_message(k, kind, event.detail, level), k)

    def plan(self, t: float, plan: Plan, start: State) -> None:
        k = self.clock.stamp(t)
        self._scene(k)
        doc = json.dumps(plan.to_dict())
        self._write("/plans", msg.plan_message(k, doc, start.T_desk_robot, start.T_sheet_robot), k)
        robot, sheet = plan_paths(plan, start)
        entity = {
            "id": "plan",
            "frame": "desk",
            "lines": [(sheet, _PLAN, False), (robot, _ROBOT, False)],
        }
        self._write("/scene", msg.scene_update(k, [entity]), k)

    def finish(self, result: RunResult, t_end: float, extra: dict[str, Any] | None = None) -> None:
        """The final true state at world time ``t_end`` [s] and the result on ``/outcome``."""
        if isinstance(self.clock, HostTime):
            self.clock.latest = t_end
        k = self.clock.stamp(t_end)
        self._scene(k)
        self.true_state(t_end, result.final)
        robot, sheet = result.estimate.T_desk_robot, result.estimate.T_desk_sheet
        self._write("/tf/estimate", msg.frame_transform(k, "desk", "robot_estimated", robot), k)
        self._write("/tf/estimate", msg.frame_transform(k, "desk", "sheet_estimated", sheet), k)
        doc = result.to_dict()
        doc.update(extra or {})
        self._write("/outcome", msg.outcome(k, json.dumps(doc)), k)

    def close(
        self, result: RunResult | None = None, metadata: dict[str, str] | None = None
    ) -> None:
        """Finish every sink (the MCAP summary; a metadata record of the outcome: ``result``'s,
        or ``metadata`` as given); images that arrive later are dropped."""
        meta = metadata
        if result is not None:
            e = se2.wrap_pose(result.final.T_desk_sheet)
            meta = {
                "status": result.status.value,
                "reason": result.reason,
                "final_sheet": json.dumps([float(v) for v in e]),
            }
        with self._lock:
            for s in self.sinks:
                s.close(meta)
            self.sinks = []


def open_run_log(
    path: str | Path,
    scenario: Scenario,
    physics: Any,
    *,
    mode: str,
    physics_name: str,
    clock: Clock | None = None,
    live: Sink | None = None,
) -> RunRecorder:
    """A :class:`RunRecorder` writing ``path`` (MCAP) and, if given, streaming to ``live``."""
    clock = clock or WorldTime()
    sink = McapSink(path, run_metadata(scenario, mode, physics_name, clock.name))
    sinks: list[Sink] = [sink]
    if live is not None:
        sinks.append(live)
    return RunRecorder(sinks, scenario, physics, clock)


def record_result(
    path: str | Path, result: RunResult, scenario: Scenario, *, physics_name: str
) -> dict[str, int]:
    """Write a run that has ended (a :class:`RunResult` and its trace) as the MCAP log the
    recorder would have written while it ran (the console's download): poses true and
    estimated, covariance, commands, measurements, plans, events, outcome; not the slip or the
    measured wheel speeds (the trace has none). Returns the message count of each topic."""
    from mobipulator.control.result import MEASUREMENT_FATES
    from mobipulator.control.sensor import Measurement

    rec = open_run_log(path, scenario, None, mode=result.mode, physics_name=physics_name)
    try:
        for (t, plan), start in zip(result.plans, result.plan_starts, strict=False):
            rec.plan(t, plan, start)
        tr = result.trace
        for i, t in enumerate(tr.times):
            robot, sheet = tr.true_robot[i], tr.true_sheet[i]
            P = np.zeros((6, 6))
            P[0:2, 0:2], P[3:5, 3:5] = tr.est_cov_robot[i], tr.est_cov_sheet[i]
            est = np.concatenate([tr.est_robot[i], tr.est_sheet[i]])
            true = State(robot, se2.relative(sheet, robot))
            rec.sample(float(t), true, est, P, tr.commands[i])
        for j, row in enumerate(tr.measurements):
            seen = [None if np.isnan(v).any() else v for v in (row[1:4], row[4:7])]
            fates = tr.measurement_fates[j] if j < len(tr.measurement_fates) else (0, 0)
            names = (MEASUREMENT_FATES[int(fates[0])], MEASUREMENT_FATES[int(fates[1])])
            rec.measurement(Measurement(float(row[0]), seen[0], seen[1], 0.0, 0.0), names)
        for e in result.events:
            rec.event(e)
        rec.finish(result, result.time_s, {"scenario": scenario.name})
    finally:
        rec.close(result)
    return dict(rec.counts)
