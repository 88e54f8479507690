"""Read a run log back: every message decoded with the schema stored in the file.

:func:`read_log` reads the file record by record (the ``mcap`` library's stream reader), so it
works on a log still being written and on one whose run died: it keeps every complete chunk
and reports where the file stopped making sense (``LogContents.problem``). Messages are decoded
by ``mcap_protobuf``'s decoder from the file's own FileDescriptorSets, never from this package's
classes, so what reads here reads in Foxglove, Rerun or any MCAP tool.

:func:`run_from_log` turns a log into the :class:`~mobipulator.control.result.RunResult` and the
:class:`~mobipulator.scenario.Scenario` the plots and the replay page take.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import __version__, se2
from mobipulator.atomic import atomic_path
from mobipulator.control.result import (
    MEASUREMENT_FATES,
    EventKind,
    RunEvent,
    RunResult,
    RunStatus,
    RunTrace,
    sheet_goal_error,
)
from mobipulator.errors import InvalidValueError
from mobipulator.logs import messages as msg
from mobipulator.logs.recorder import RUN_METADATA
from mobipulator.scenario import Scenario, default_scenario, scenario_from_dict
from mobipulator.schedule import Plan
from mobipulator.state import State

ACCEPTED = "an MCAP file written by mobipulator (`mobipulator run --log FILE.mcap`)"


@dataclass
class LogContents:
    """What :func:`read_log` found.

    Attributes:
        path: the file.
        messages: topic -> list of (log time [ns], decoded message), in file order.
        schemas: topic -> schema name (``foxglove.FrameTransform``, ...).
        metadata: metadata record name -> its key/value map.
        complete: the file ends with its footer (the writer finished it).
        problem: where reading stopped before the footer (a torn chunk), or None.
    """

    path: Path
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False
    problem: str | None = None

    def of(self, topic: str) -> list[Any]:
        """The decoded messages of ``topic`` (empty when it has none)."""
        return [m for _, m in self.messages.get(topic, [])]

    @property
    def run(self) -> dict[str, str]:
        return self.metadata.get(RUN_METADATA, {})


@dataclass
class _Walk:
    """Where :func:`_records` stopped: at the footer (``complete``) or at ``problem``."""

    complete: bool = False
    problem: str | None = None


def _records(path: str | Path, walk: _Walk) -> Iterator[Any]:
    """The records of an MCAP file in order, up to its footer or its torn end (``walk`` says).

    Raises:
        InvalidValueError: the file cannot be opened, or its first records are not MCAP.
    """
    from mcap.exceptions import InvalidMagic
    from mcap.records import Footer
    from mcap.stream_reader import StreamReader

    try:
        f = Path(path).open("rb")
    except OSError as exc:
        raise InvalidValueError("(file)", str(path), f"{ACCEPTED} ({exc.strerror})") from None
    with f:
        records = StreamReader(f, record_size_limit=1 << 30).records
        seen = 0
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except InvalidMagic:
                raise InvalidValueError(
                    "(file)", str(path), f"{ACCEPTED} (it does not start with MCAP's magic)"
                ) from None
            except Exception as exc:  # a torn chunk: mcap, zstd and struct raise their own kinds
                if seen < 2:  # not even a header and a record after it
                    raise InvalidValueError(
                        "(file)", str(path), f"{ACCEPTED} (its first records do not read)"
                    ) from None
                walk.problem = f"stopped at byte {f.tell()}: {type(exc).__name__} {exc}".strip()
                return
            seen += 1
            if isinstance(rec, Footer):
                walk.complete = True
            yield rec


def read_log(path: str | Path) -> LogContents:
    """Read and decode every message of the log ``path`` (see the module docstring).

    Raises:
        InvalidValueError: not an MCAP file (its first bytes are not the MCAP magic), or a
            message that its schema does not decode.
    """
    msg.require_logs()
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap_protobuf.decoder import DecoderFactory

    out = LogContents(Path(path))
    factory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    messages: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    walk = _Walk()
    for rec in _records(path, walk):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
            schema = schemas.get(rec.schema_id)
            decoders[rec.id] = factory.decoder_for(rec.message_encoding, schema)
            if schema is not None:
                out.schemas[rec.topic] = schema.name
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            dec = decoders.get(rec.channel_id)
            if ch is None or dec is None:
                raise InvalidValueError(
                    str(path),
                    f"a message on channel {rec.channel_id}",
                    "a message whose channel and protobuf schema come before it",
                )
            try:
                decoded = dec(rec.data)
            except Exception as exc:
                raise InvalidValueError(
                    str(path),
                    f"a message on {ch.topic}",
                    f"a message its schema decodes ({type(exc).__name__})",
                ) from None
            messages[ch.topic].append((rec.log_time, decoded))
        elif isinstance(rec, Metadata):
            out.metadata[rec.name] = dict(rec.metadata)
    out.messages = dict(messages)
    out.complete, out.problem = walk.complete, walk.problem
    return out


def recover_log(src: str | Path, dst: str | Path) -> tuple[int, str | None]:
    """Copy the readable part of a log (a torn one: a run that died) into a complete MCAP file
    with its summary and index, which tools that need the index (Rerun) open. Messages are
    copied as they are (no decoding); written atomically. Returns (messages copied, where
    ``src`` stopped or None when it was complete)."""
    msg.require_logs()
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.writer import CompressionType, Writer

    walk = _Walk()
    count = 0
    with atomic_path(dst) as tmp, tmp.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"mobipulator {__version__} (recovered)")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for rec in _records(src, walk):
            if isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in channel_ids:
                channel_ids[rec.id] = w.register_channel(
                    rec.topic,
                    rec.message_encoding,
                    schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata),
                )
            elif isinstance(rec, Message) and rec.channel_id in channel_ids:
                w.add_message(
                    channel_ids[rec.channel_id],
                    rec.log_time,
                    rec.data,
                    rec.publish_time,
                    rec.sequence,
                )
                count += 1
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
        w.finish()
    return count, None if walk.complete else walk.problem


@dataclass(frozen=True)
class LogInfo:
    """The summary ``mobipulator log info`` prints.

    Attributes:
        topics: topic -> (schema name, message count).
        start_s, end_s: [s] first and last log time (world time for a simulation; UTC seconds
            for the robot).
        outcome: the run's result document, or None (the run did not finish).
        complete, problem: as :class:`LogContents`.
        run: the ``mobipulator.run`` metadata (scenario, mode, physics, clock).
    """

    topics: dict[str, tuple[str, int]]
    start_s: float
    end_s: float
    outcome: dict[str, Any] | None
    complete: bool
    problem: str | None
    run: dict[str, str]

    @property
    def duration_s(self) -> float:
        return max(0.0, self.end_s - self.start_s)

    def to_dict(self) -> dict[str, Any]:
        return {
            "topics": {t: {"schema": s, "messages": n} for t, (s, n) in self.topics.items()},
            "start_s": self.start_s,
            "end_s": self.end_s,
            "duration_s": self.duration_s,
            "complete": self.complete,
            "problem": self.problem,
            "outcome": self.outcome,
            "run": {k: v for k, v in self.run.items() if k != "scenario_toml"},
        }


def log_info(contents: LogContents) -> LogInfo:
    """Topics, counts, time span and the outcome of a read log."""
    times = [t for ms in contents.messages.values() for t, _ in ms]
    outcome = contents.of("/outcome")
    return LogInfo(
        topics={
            t: (contents.schemas.get(t, "?"), len(ms))
            for t, ms in sorted(contents.messages.items())
        },
        start_s=min(times) * 1e-9 if times else 0.0,
        end_s=max(times) * 1e-9 if times else 0.0,
        outcome=json.loads(outcome[-1].result_json) if outcome else None,
        complete=contents.complete,
        problem=contents.problem,
        run=contents.run,
    )


def _transforms(contents: LogContents, topic: str) -> dict[str, list[tuple[float, Any]]]:
    by_child: dict[str, list[tuple[float, Any]]] = defaultdict(list)
    for m in contents.of(topic):
        by_child[m.child_frame_id].append((msg.time_of(m), msg.pose_of(m.translation, m.rotation)))
    return by_child


def scenario_of(contents: LogContents) -> Scenario:
    """The scenario a log was recorded from (its TOML and the start and goal it ran with)."""
    run = contents.run
    text = run.get("scenario_toml", "")
    sc = (
        scenario_from_dict(tomllib.loads(text), source=f"<{contents.path.name}>")
        if text
        else default_scenario()
    )
    try:
        start = np.array(json.loads(run["robot_start"]), float)
        sheet = np.array(json.loads(run["sheet_start"]), float)
        goal = np.array(json.loads(run["sheet_goal"]), float)
    except (KeyError, ValueError, TypeError):
        return sc
    return replace(sc, robot_start=start, sheet_start=sheet, sheet_goal=goal)


def _unwrap(poses: np.ndarray) -> np.ndarray:
    if len(poses):
        poses = poses.copy()
        poses[:, 2] = np.unwrap(poses[:, 2])
    return poses


#: [s] the sample step of a plan-streamer log's run (the prediction drawn between segments).
PLAN_RUN_STEP_S = 0.02


def _plan_run_from_log(contents: LogContents, sc: Scenario) -> RunResult:
    """The run of an open-loop plan-streamer log: times from the first commanded segment (the
    board's START) to the last command (the plan's end or the confirmed stop), the robot and
    the sheet at the logged plan's prediction there (as ``true`` and ``estimate``: nothing
    measured them, and the reason says so), the commanded wheel speeds; the status from the
    outcome's (completed: judged on the predicted sheet; otherwise FAILED)."""
    from mobipulator.control.tracking import PlanReference

    m = contents.of("/plans")[0]
    plan = Plan.from_dict(json.loads(m.plan_json), "log")
    start = State(np.array(list(m.start_robot)), np.array(list(m.start_shape)))
    ref = PlanReference(plan, start)
    commanded = [
        (msg.time_of(c), [j.velocity for j in c.joints]) for c in contents.of("/wheels/commanded")
    ]
    t0, t_end = commanded[0][0], commanded[-1][0]
    span = max(t_end - t0, 0.0)
    times = np.linspace(0.0, span, max(2, math.ceil(span / PLAN_RUN_STEP_S) + 1))
    states = [ref.at(float(t))[0] for t in times]
    robot = _unwrap(np.array([s.T_desk_robot for s in states], float))
    sheet = _unwrap(np.array([s.T_desk_sheet for s in states], float))
    ts = np.array([t - t0 for t, _ in commanded], float)
    idx = np.clip(np.searchsorted(ts, times + 1e-12, side="right") - 1, 0, len(ts) - 1)
    commands = np.array([w for _, w in commanded], float).reshape(-1, 4)[idx]
    zeros = np.zeros((len(times), 2, 2))
    trace = RunTrace(
        times=times,
        true_robot=robot,
        true_sheet=sheet,
        est_robot=robot.copy(),
        est_sheet=sheet.copy(),
        est_cov_robot=zeros,
        est_cov_sheet=zeros.copy(),
        commands=commands,
        measurements=np.zeros((0, 7)),
        measurement_fates=np.zeros((0, 2), dtype=int),
    )
    final = states[-1]
    error = sheet_goal_error(final, sc.sheet_goal)
    doc = log_info(contents).outcome or {}
    driven = str(doc.get("status", ""))
    if driven == "completed":
        within = error[0] <= sc.tolerance[0] and error[1] <= sc.tolerance[1]
        status = RunStatus.EXACT if within else RunStatus.APPROXIMATE
    else:
        status = RunStatus.FAILED
    told = str(doc.get("reason", "")) or f"the log ends at {span:.2f} s without the run's outcome"
    kinds = {k.value for k in EventKind}
    streamed = RunEvent(0.0, EventKind.PLAN, f"the plan streamed ({len(plan.segments)} segments)")
    logged = [
        RunEvent(msg.time_of(e) - t0, EventKind(e.name), e.message)
        for e in contents.of("/events")
        if e.name in kinds
    ]
    events = (streamed, *logged)
    return RunResult(
        status=status,
        reason=f"{told}; open loop: the poses are the plan's prediction, nothing measured them",
        mode="open",
        final=final,
        estimate=final,
        goal_error=error,
        tolerance=sc.tolerance,
        replans=0,
        corrections=0,
        time_s=span,
        planning_time_s=0.0,
        events=events,
        plans=((0.0, plan),),
        trace=trace,
        plan_starts=(start,),
    )


def _odometry(ms: list[Any], k: int) -> tuple[np.ndarray, np.ndarray]:
    """The first ``k`` estimate messages' poses (k x 3: x [m], y [m], theta [rad]) and the
    covariances of their positions (k x 2 x 2 [m^2])."""
    poses = np.array([msg.pose_of(m.pose.position, m.pose.orientation) for m in ms[:k]])
    cov = np.array([np.reshape(list(m.pose_covariance), (6, 6))[:2, :2] for m in ms[:k]])
    return poses.reshape(-1, 3), cov.reshape(-1, 2, 2)


def _at_times(stamped: list[tuple[float, Any]], times: np.ndarray, width: int) -> np.ndarray:
    """The latest value at or before each sample time [s] (the first before it begins;
    NaN when nothing was logged), len(times) x width."""
    if not stamped:
        return np.full((len(times), width), math.nan)
    ts = np.array([t for t, _ in stamped], float)
    values = np.array([v for _, v in stamped], float).reshape(-1, width)
    idx = np.clip(np.searchsorted(ts, times + 1e-12, side="right") - 1, 0, len(ts) - 1)
    return values[idx]


def _measurements(contents: LogContents) -> tuple[np.ndarray, np.ndarray]:
    """The camera's measurements (n x 7: time [s], robot and sheet poses, NaN where a body was
    not seen) and their fates (n x 2: indices into MEASUREMENT_FATES, robot and sheet)."""
    meas_msgs = contents.of("/camera/measurement")
    nan3 = [math.nan] * 3
    meas = np.array(
        [[msg.time_of(m), *(list(m.robot) or nan3), *(list(m.sheet) or nan3)] for m in meas_msgs],
        float,
    ).reshape(-1, 7)
    fate_index = {name: i for i, name in enumerate(MEASUREMENT_FATES)}
    fates = np.array(
        [[fate_index.get(m.robot_fate, 0), fate_index.get(m.sheet_fate, 0)] for m in meas_msgs],
        int,
    ).reshape(-1, 2)
    return meas, fates


def _trace_of(
    contents: LogContents,
    robot_t: list[tuple[float, Any]],
    sheet_t: list[tuple[float, Any]],
) -> RunTrace:
    """The run's samples at the estimator's times: the true poses held from ``robot_t`` and
    ``sheet_t`` (time [s], pose), the estimates with their covariances, the commanded wheel
    speeds [rad/s] (0 before the first) and the camera's measurements."""
    odo_r = contents.of("/estimate/robot")
    odo_s = contents.of("/estimate/sheet")
    k = min(len(odo_r), len(odo_s))
    times = np.array([msg.time_of(m) for m in odo_r[:k]], float)
    est_r, cov_r = _odometry(odo_r, k)
    est_s, cov_s = _odometry(odo_s, k)
    commands = [
        (msg.time_of(m), [j.velocity for j in m.joints]) for m in contents.of("/wheels/commanded")
    ]
    meas, fates = _measurements(contents)
    return RunTrace(
        times=times,
        true_robot=_unwrap(_at_times(robot_t, times, 3)),
        true_sheet=_unwrap(_at_times(sheet_t, times, 3)),
        est_robot=_unwrap(est_r),
        est_sheet=_unwrap(est_s),
        est_cov_robot=cov_r,
        est_cov_sheet=cov_s,
        commands=np.nan_to_num(_at_times(commands, times, 4)),
        measurements=meas,
        measurement_fates=fates,
    )


def _last_estimate(contents: LogContents, final: State) -> State:
    """The last estimated state the log's ``/tf/estimate`` holds (``final`` without one)."""
    est_tf = _transforms(contents, "/tf/estimate")
    if est_tf.get("robot_estimated") and est_tf.get("sheet_estimated"):
        er = np.array(est_tf["robot_estimated"][-1][1])
        es = np.array(est_tf["sheet_estimated"][-1][1])
        return State(er, se2.relative(es, er))
    return final


def _plans_of(contents: LogContents) -> tuple[list[tuple[float, Plan]], list[State]]:
    """The plans the run followed, each with its log time [s], and the states they start from."""
    plans: list[tuple[float, Plan]] = []
    starts: list[State] = []
    for m in contents.of("/plans"):
        plans.append((msg.time_of(m), Plan.from_dict(json.loads(m.plan_json), "log")))
        starts.append(State(np.array(list(m.start_robot)), np.array(list(m.start_shape))))
    return plans, starts


@dataclass(frozen=True)
class _Outcome:
    """How a logged run ended: its ``/outcome`` message, or what a log cut short implies.

    Attributes:
        status, reason, mode: as in RunResult.
        replans, corrections: counts.
        planning_time_s: [s] time spent planning.
    """

    status: RunStatus
    reason: str
    replans: int
    corrections: int
    planning_time_s: float
    mode: str


def _outcome_of(contents: LogContents, plans: int, duration_s: float) -> _Outcome:
    """The run's outcome; a log without one (``plans`` plans over ``duration_s`` [s] of true
    poses) is a FAILED run that "ends without the run's outcome"."""
    doc = log_info(contents).outcome
    if doc is not None:
        return _Outcome(
            status=RunStatus(doc["status"]),
            reason=str(doc["reason"]),
            replans=int(doc["replans"]),
            corrections=int(doc["corrections"]),
            planning_time_s=float(doc["planning_time_s"]),
            mode=str(doc["mode"]),
        )
    return _Outcome(
        status=RunStatus.FAILED,
        reason=f"the log ends at {duration_s:.2f} s without the run's outcome",
        replans=max(0, plans - 1),
        corrections=0,
        planning_time_s=0.0,
        mode=contents.run.get("mode", "closed"),
    )


def run_from_log(contents: LogContents) -> tuple[RunResult, Scenario]:
    """The run and its scenario, rebuilt from the log's messages (and its outcome when the run
    finished; otherwise the last logged true state with status FAILED, "the log ends ...").

    A log of the open-loop plan streamer (``robot run --log FILE.mcap``, the console's open
    loop on the robot: :mod:`mobipulator.logs.plan_run`) has no measured pose: its run is the
    plan's prediction along the commanded segments (:func:`_plan_run_from_log`)."""
    sc = scenario_of(contents)
    true = _transforms(contents, "/tf/true")
    robot_t = true.get("robot", [])
    sheet_t = true.get("sheet", [])
    n = min(len(robot_t), len(sheet_t))
    if n == 0 and contents.of("/wheels/commanded") and contents.of("/plans"):
        return _plan_run_from_log(contents, sc), sc
    if n == 0:
        raise InvalidValueError(str(contents.path), "/tf/true", "a log with at least one true pose")
    trace = _trace_of(contents, robot_t, sheet_t)
    final_robot = np.array(robot_t[n - 1][1])
    final_sheet = np.array(sheet_t[n - 1][1])
    final = State(final_robot, se2.relative(final_sheet, final_robot))
    estimate = _last_estimate(contents, final)
    plans, starts = _plans_of(contents)
    # The executor's events (a converted log's notes and sent plans are not of its kinds).
    kinds = {k.value for k in EventKind}
    events = tuple(
        RunEvent(msg.time_of(m), EventKind(m.name), m.message)
        for m in contents.of("/events")
        if m.name in kinds
    )
    t0 = robot_t[0][0]
    t_end = robot_t[n - 1][0]
    outcome = _outcome_of(contents, len(plans), t_end - t0)
    result = RunResult(
        status=outcome.status,
        reason=outcome.reason,
        mode=outcome.mode,
        final=final,
        estimate=estimate,
        goal_error=sheet_goal_error(final, sc.sheet_goal),
        tolerance=sc.tolerance,
        replans=outcome.replans,
        corrections=outcome.corrections,
        time_s=t_end - t0,
        planning_time_s=outcome.planning_time_s,
        events=events,
        plans=tuple(plans),
        trace=trace,
        plan_starts=tuple(starts),
    )
    return result, sc
