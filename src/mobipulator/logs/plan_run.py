"""The MCAP log of ``robot run PLAN --log FILE.mcap``: the open-loop plan streamer on the robot.

The run has no world clock and no camera, so it is written through the same
:class:`~mobipulator.logs.recorder.RunRecorder` and :class:`~mobipulator.logs.recorder.McapSink`
as every other run, stamped with :class:`~mobipulator.logs.recorder.HostTime` (the host's
monotonic clock mapped to UTC once), on these topics:

- ``/link/frames`` (``mobipulator.LinkFrame``): every frame sent and received, when it was;
  the link's notes (a reset, a retry, the port closed) on ``/events`` (name ``link``);
- ``/plans`` and ``/scene``: the plan and its paths from the scenario's start, the desk;
- ``/wheels/commanded``: each segment's wheel speeds [rad/s] from the time it was commanded to
  start (``run_plan``'s ``on_segment``), zeros from the plan's end and from the confirmed stop;
  ``/wheels/sent``: the speeds the sent pulse widths give through the calibration;
- ``/tf/estimate``: the plan's prediction of the robot and the sheet at each segment's start
  (open loop there is no measurement: ``/tf/true`` is absent);
- ``/events`` ``stop`` or ``fault`` and ``/outcome``: how the run ended.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator.hardware.calibration import Calibration, pulses_to_wheel_speeds
from mobipulator.hardware.driver import DriveStatus, RunResult, WireSegment
from mobipulator.hardware.link import FrameLog
from mobipulator.logs import messages as msg
from mobipulator.logs.recorder import HostTime, McapSink, RunRecorder, run_metadata
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan
from mobipulator.state import State


class RecorderFrameLog(FrameLog):
    """A :class:`~mobipulator.hardware.link.FrameLog` whose records go to the run's MCAP log
    (``/link/frames``, notes to ``/events``) instead of JSON lines."""

    def __init__(self, recorder: RunRecorder, clock: HostTime) -> None:
        self.recorder = recorder
        self.clock = clock

    def write(self, record: dict[str, Any]) -> None:
        k = self.clock.stamp_monotonic(time.monotonic())
        direction = str(record.get("dir", ""))
        if direction == "note":
            self.recorder.write("/events", msg.log_message(k, "link", str(record["text"])), k)
            return
        fields = record.get("fields")
        m = msg.link_frame(
            k,
            direction,
            bytes.fromhex(record.get("raw", "")),
            str(record.get("type", "")),
            int(record.get("tag", -1)),
            json.dumps(fields) if fields is not None else "",
            str(record.get("error", "")),
        )
        self.recorder.write("/link/frames", m, k)

    def close(self) -> None:
        """The recorder is closed by :meth:`PlanRunLog.close`."""


class PlanRunLog:
    """The log of one open-loop run of ``plan`` on the robot (module docstring).

    Args:
        path: the MCAP file.
        scenario: whose desk and start the plan runs from (drawn, and the prediction's start).
        plan: the plan streamed.
        calibration: the servo calibration the pulses come from.
    """

    def __init__(
        self, path: str | Path, scenario: Scenario, plan: Plan, calibration: Calibration
    ) -> None:
        from mobipulator.control.tracking import PlanReference

        self.clock = HostTime()
        sink = McapSink(path, run_metadata(scenario, "open", "robot", self.clock.name))
        self.recorder = RunRecorder([sink], scenario, None, self.clock)
        self.plan = plan
        self.calibration = calibration
        start = State(scenario.robot_start, scenario.shape_start)
        self.reference = PlanReference(plan, start)
        self.frames = RecorderFrameLog(self.recorder, self.clock)
        self.recorder.plan(0.0, plan, start)

    def _commanded(self, k: int, w: Any, sent: Any) -> None:
        self.recorder.write("/wheels/commanded", msg.joint_states(k, w), k)
        self.recorder.write("/wheels/sent", msg.joint_states(k, sent), k)

    def on_segment(self, seg: WireSegment | None, t_s: float) -> None:
        """``run_plan``'s hook: ``seg`` commanded from the host's monotonic ``t_s`` [s] (None:
        the plan ended there, every wheel at its stop pulse)."""
        k = self.clock.stamp_monotonic(t_s)
        if seg is None:
            self._commanded(k, np.zeros(4), np.zeros(4))
            state = self.reference.final
        else:
            w = self.plan.segments[seg.index].wheel_speeds
            pulses = np.asarray(seg.pulse_us, dtype=float)
            self._commanded(k, w, pulses_to_wheel_speeds(self.calibration, pulses))
            state, _ = self.reference.at(seg.start_ms / 1000.0)
        for child, T in (
            ("robot_estimated", state.T_desk_robot),
            ("sheet_estimated", state.T_desk_sheet),
        ):
            self.recorder.write("/tf/estimate", msg.frame_transform(k, "desk", child, T), k)

    def finish(self, doc: dict[str, Any], failure: str | None = None) -> None:
        """The stop (zero commands now), an event when the run did not complete, the outcome
        ``doc`` on ``/outcome``, and close the file."""
        k = self.clock.stamp_monotonic(time.monotonic())
        self._commanded(k, np.zeros(4), np.zeros(4))
        status = str(doc.get("status", ""))
        if status != "completed":
            kind = "stop" if status == "interrupted" else "fault"
            text = failure or f"{status}; STOP confirmed"
            level = msg.LOG_LEVELS.get(kind, "INFO")
            self.recorder.write("/events", msg.log_message(k, kind, text, level), k)
        self.recorder.write("/outcome", msg.outcome(k, json.dumps(doc)), k)
        self.close({"status": status, "reason": str(doc.get("reason", ""))})

    def finish_run(self, result: RunResult, plan: str) -> None:
        """:meth:`finish` with the outcome of ``run_plan``'s ``result`` (``plan``: its name)."""
        st = result.final_status
        self.finish(
            {
                "status": str(result.status),
                "reason": "every segment ran"
                if result.status is DriveStatus.COMPLETED
                else "interrupted; STOP confirmed",
                "plan": plan,
                "wire_segments": result.wire_segments,
                "started": result.started,
                "stop_pulses_us": list(st.pulse_us),
                "frames_ok": st.frames_ok,
                "frames_bad": st.frames_bad,
                "firmware_version": result.firmware_version,
            }
        )

    def close(self, metadata: dict[str, str] | None = None) -> None:
        """Close the file (its summary); idempotent."""
        self.recorder.close(metadata=metadata)
