"""The messages of a run log: Foxglove's well-known protobuf schemas and five of our own.

Frames: ``desk`` is the root; ``robot`` and ``sheet`` are the TRUE poses (the simulator's
state, or on the robot the camera's last measurement), ``robot_estimated`` and
``sheet_estimated`` the closed loop's estimate. A pose ``(x, y, theta)`` [m, m, rad] becomes a
translation ``(x, y, 0)`` and a rotation of ``theta`` about z.

Our own schemas (package ``mobipulator``, built from a descriptor here, so no ``protoc``) carry
what Foxglove has no well-known schema for: ``WheelSlip`` (each wheel's slip speed [m/s] and
surface, the sheet's slip [m/s]), ``Measurement`` (a camera frame's poses and what the
estimator did with them), ``Plan`` (a plan in the JSON of docs/plan-format.md and its start),
``Outcome`` (the run's ``--json`` result) and ``LinkFrame`` (a frame of the serial link to the
robot, docs/PROTOCOL.md: its direction, bytes on the wire and decoded fields).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.errors import MissingDependencyError

INSTALL_HINT = "pip install 'mobipulator[logs]'"

#: Names of the wheels in JointStates messages (KINEMATICS.md numbering: 1, 2 hands).
WHEEL_NAMES = ("wheel_1", "wheel_2", "wheel_3", "wheel_4")

_PROTO_PACKAGE = "mobipulator"
_custom: dict[str, Any] = {}


def require_logs() -> None:
    """Raise :class:`MissingDependencyError` unless the ``logs`` extra is installed."""
    try:
        import foxglove_schemas_protobuf  # noqa: F401
        import mcap  # noqa: F401
        import mcap_protobuf  # noqa: F401
    except ImportError:
        raise MissingDependencyError(f"MCAP logs need the logs extra: {INSTALL_HINT}") from None


def ns(t_s: float) -> int:
    """Nanoseconds of a time [s] (MCAP's and protobuf's unit)."""
    return round(float(t_s) * 1e9)


def _stamp(msg: Any, t_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(int(t_ns), 1_000_000_000)


def _set_pose(pose: Any, T: ArrayLike) -> None:
    x, y, theta = (float(v) for v in np.asarray(T, dtype=float))
    pose.position.x, pose.position.y, pose.position.z = x, y, 0.0
    pose.orientation.z, pose.orientation.w = math.sin(theta / 2.0), math.cos(theta / 2.0)
    pose.orientation.x = pose.orientation.y = 0.0


def pose_of(translation: Any, rotation: Any) -> tuple[float, float, float]:
    """``(x, y, theta)`` of a translation and a rotation about z (the inverse of the above)."""
    theta = 2.0 * math.atan2(float(rotation.z), float(rotation.w))
    theta = math.atan2(math.sin(theta), math.cos(theta))
    return float(translation.x), float(translation.y), theta


def frame_transform(t_ns: int, parent: str, child: str, T_parent_child: ArrayLike) -> Any:
    """``foxglove.FrameTransform``: the pose of ``child`` in ``parent``."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    m = FrameTransform(parent_frame_id=parent, child_frame_id=child)
    _stamp(m, t_ns)
    x, y, theta = (float(v) for v in np.asarray(T_parent_child, dtype=float))
    m.translation.x, m.translation.y, m.translation.z = x, y, 0.0
    m.rotation.z, m.rotation.w = math.sin(theta / 2.0), math.cos(theta / 2.0)
    return m


def odometry(t_ns: int, body: str, T_desk_body: ArrayLike, cov_xy_theta: ArrayLike) -> Any:
    """``foxglove.Odometry`` of an estimate: pose in ``desk`` and its covariance.

    ``cov_xy_theta``: (3, 3) covariance of (x [m], y [m], theta [rad]); it fills the x, y and
    rotation-about-z rows and columns of the message's 6x6 (the rest is zero).
    """
    from foxglove_schemas_protobuf.Odometry_pb2 import Odometry

    m = Odometry(frame_id="desk", body_frame_id=body)
    _stamp(m, t_ns)
    _set_pose(m.pose, T_desk_body)
    C = np.asarray(cov_xy_theta, dtype=float)
    full = np.zeros((6, 6))
    idx = [0, 1, 5]
    full[np.ix_(idx, idx)] = C
    m.pose_covariance.extend(float(v) for v in full.ravel())
    return m


def joint_states(t_ns: int, wheel_speeds: ArrayLike) -> Any:
    """``foxglove.JointStates``: the four wheels' speeds [rad/s] as joint velocities."""
    from foxglove_schemas_protobuf.JointStates_pb2 import JointStates

    m = JointStates()
    _stamp(m, t_ns)
    for name, w in zip(WHEEL_NAMES, np.asarray(wheel_speeds, dtype=float), strict=True):
        m.joints.add(name=name, velocity=float(w))
    return m


LOG_LEVELS = {"stop": "ERROR", "fault": "ERROR", "plan-failed": "WARNING", "outlier": "WARNING"}


def log_message(t_ns: int, name: str, text: str, level: str = "INFO") -> Any:
    """``foxglove.Log`` of an event: ``name`` its kind, ``text`` its detail."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    m = Log(name=name, message=text, level=Log.Level.Value(level))
    _stamp(m, t_ns)
    return m


def compressed_image(t_ns: int, jpeg: bytes, frame_id: str = "camera") -> Any:
    """``foxglove.CompressedImage`` of a JPEG frame."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    m = CompressedImage(frame_id=frame_id, data=jpeg, format="jpeg")
    _stamp(m, t_ns)
    return m


def _color(c: Any, rgba: tuple[float, float, float, float]) -> None:
    c.r, c.g, c.b, c.a = rgba


def _line(
    entity: Any,
    points: ArrayLike,
    rgba: tuple[float, float, float, float],
    loop: bool,
    thickness: float = 0.003,
) -> None:
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive

    line = entity.lines.add(type=LinePrimitive.LINE_LOOP if loop else LinePrimitive.LINE_STRIP)
    line.thickness = thickness
    line.pose.orientation.w = 1.0
    _color(line.color, rgba)
    for x, y in np.asarray(points, dtype=float).reshape(-1, 2):
        line.points.add(x=float(x), y=float(y), z=0.0)


def scene_update(t_ns: int, entities: list[dict[str, Any]]) -> Any:
    """``foxglove.SceneUpdate`` of outlines and paths.

    Each entity: ``id``, ``frame`` (the frame its points are in; ``frame_locked`` so it moves
    with that frame), ``lines``: list of ``(points (K, 2) [m], rgba, loop)``.
    """
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    m = SceneUpdate()
    for spec in entities:
        e = m.entities.add(id=spec["id"], frame_id=spec["frame"], frame_locked=True)
        _stamp(e, t_ns)
        for points, rgba, loop in spec["lines"]:
            _line(e, points, rgba, loop)
    return m


def _custom_classes() -> dict[str, Any]:
    """Our five message classes, made once from a descriptor (proto3)."""
    if _custom:
        return _custom
    from google.protobuf import (
        descriptor_pb2,
        descriptor_pool,
        message_factory,
        timestamp_pb2,  # noqa: F401  (its file into the pool)
    )

    fdp = descriptor_pb2.FileDescriptorProto(
        name="mobipulator/log.proto",
        package=_PROTO_PACKAGE,
        syntax="proto3",
        dependency=["google/protobuf/timestamp.proto"],
    )
    F = descriptor_pb2.FieldDescriptorProto
    rep, opt = F.LABEL_REPEATED, F.LABEL_OPTIONAL
    ts = (F.TYPE_MESSAGE, ".google.protobuf.Timestamp")
    dbl, txt = (F.TYPE_DOUBLE, None), (F.TYPE_STRING, None)
    i64, raw = (F.TYPE_INT64, None), (F.TYPE_BYTES, None)
    layouts = {
        "WheelSlip": [
            ("timestamp", ts, opt),
            ("wheel_slip_speed", dbl, rep),
            ("wheel_surface", txt, rep),
            ("sheet_slip_speed", dbl, opt),
        ],
        "Measurement": [
            ("timestamp", ts, opt),
            ("robot", dbl, rep),
            ("sheet", dbl, rep),
            ("robot_fate", txt, opt),
            ("sheet_fate", txt, opt),
        ],
        "Plan": [
            ("timestamp", ts, opt),
            ("plan_json", txt, opt),
            ("start_robot", dbl, rep),
            ("start_shape", dbl, rep),
        ],
        "Outcome": [("timestamp", ts, opt), ("result_json", txt, opt)],
        "LinkFrame": [
            ("timestamp", ts, opt),
            ("direction", txt, opt),
            ("raw", raw, opt),
            ("type", txt, opt),
            ("tag", i64, opt),
            ("fields_json", txt, opt),
            ("error", txt, opt),
        ],
    }
    for name, fields in layouts.items():
        msg = fdp.message_type.add(name=name)
        for number, (fname, (ftype, tname), label) in enumerate(fields, start=1):
            f = msg.field.add(name=fname, number=number, type=ftype, label=label)
            if tname is not None:
                f.type_name = tname
    pool = descriptor_pool.Default()
    try:
        fd = pool.FindFileByName(fdp.name)
    except KeyError:
        fd = pool.Add(fdp)
    for name in layouts:
        _custom[name] = message_factory.GetMessageClass(fd.message_types_by_name[name])
    return _custom


def wheel_slip(
    t_ns: int, speeds_m_s: ArrayLike, surfaces: tuple[str, ...], sheet_m_s: float
) -> Any:
    """``mobipulator.WheelSlip`` of one step."""
    m = _custom_classes()["WheelSlip"]()
    _stamp(m, t_ns)
    m.wheel_slip_speed.extend(float(v) for v in np.asarray(speeds_m_s, dtype=float))
    m.wheel_surface.extend(str(s) for s in surfaces)
    m.sheet_slip_speed = float(sheet_m_s)
    return m


def measurement(
    t_ns: int, robot: ArrayLike | None, sheet: ArrayLike | None, fates: tuple[str, str]
) -> Any:
    """``mobipulator.Measurement``: poses seen (empty where not seen) and their fates."""
    m = _custom_classes()["Measurement"]()
    _stamp(m, t_ns)
    if robot is not None:
        m.robot.extend(float(v) for v in np.asarray(robot, dtype=float))
    if sheet is not None:
        m.sheet.extend(float(v) for v in np.asarray(sheet, dtype=float))
    m.robot_fate, m.sheet_fate = fates
    return m


def plan_message(t_ns: int, plan_json: str, start_robot: ArrayLike, start_shape: ArrayLike) -> Any:
    """``mobipulator.Plan``: a plan and the state it starts from."""
    m = _custom_classes()["Plan"]()
    _stamp(m, t_ns)
    m.plan_json = plan_json
    m.start_robot.extend(float(v) for v in np.asarray(start_robot, dtype=float))
    m.start_shape.extend(float(v) for v in np.asarray(start_shape, dtype=float))
    return m


def outcome(t_ns: int, result_json: str) -> Any:
    """``mobipulator.Outcome``: the run's result document."""
    m = _custom_classes()["Outcome"]()
    _stamp(m, t_ns)
    m.result_json = result_json
    return m


def link_frame(
    t_ns: int,
    direction: str,
    raw: bytes,
    type_name: str = "",
    tag: int = -1,
    fields_json: str = "",
    error: str = "",
) -> Any:
    """``mobipulator.LinkFrame``: a frame sent (``tx``) or received (``rx``) on the robot's link;
    ``type_name``, ``tag`` (-1: none) and ``fields_json`` once decoded, ``error`` for bytes
    that did not decode."""
    m = _custom_classes()["LinkFrame"]()
    _stamp(m, t_ns)
    m.direction, m.raw, m.type, m.tag = direction, bytes(raw), type_name, int(tag)
    m.fields_json, m.error = fields_json, error
    return m


def time_of(msg: Any) -> float:
    """[s] the ``timestamp`` of a decoded message."""
    return float(msg.timestamp.seconds) + 1e-9 * float(msg.timestamp.nanos)
