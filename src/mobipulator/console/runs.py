"""The console's runs: a task run in its world, what the page sees of it, and what it leaves.

:class:`Runs` holds the workers of the three worlds (simulation, open or closed loop; the
robot, closed loop through :class:`~mobipulator.console.robot.RobotWorld`; the robot, open loop
through ``robot run``'s driver), how each run ends (done, stopped, failed: the console's status
and message), and the last run's products (its result, JSON-lines log, MCAP record, estimate,
replay page). :class:`LiveObserver` is the executor's observer of a closed-loop run (estimate,
events and replans shown as they happen); :class:`OpenLoopView` the page's view of an
open-loop robot run. The console's status machine (:mod:`.session`) starts a run and stops it.
"""

from __future__ import annotations

import io
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.console.live import STOP_REASON, LivePhysics, SensorTap
from mobipulator.console.live_view import pose_list
from mobipulator.console.planning import plan_view
from mobipulator.console.status import MAX_LOG, ConsoleRef, ConsoleStatus
from mobipulator.control.sensor import Measurement
from mobipulator.errors import MobipulatorError
from mobipulator.physics import StepSlip
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.state import State


def board_state(code: int) -> str:
    """A STATUS ``state`` as the page shows it ("idle", "running", ...; else the number)."""
    from mobipulator.hardware import protocol as p

    try:
        return p.State(code).name.lower()
    except ValueError:
        return str(code)


def ellipse_of(center: FloatArray, cov: FloatArray) -> dict[str, Any]:
    """The 2-sigma ellipse of a position with covariance ``cov`` (2, 2) [m^2] about
    ``center`` (2,) [m]: radii [m] (largest first) and the angle of the first axis [rad]."""
    vals, vecs = np.linalg.eigh(np.asarray(cov, dtype=float))
    radii = 2.0 * np.sqrt(np.maximum(vals[::-1], 0.0))
    first = vecs[:, 1]
    return {
        "center": [float(v) for v in np.asarray(center, dtype=float)[:2]],
        "radii": [float(r) for r in radii],
        "angle": float(math.atan2(first[1], first[0])),
    }


def estimate_view(result: Any) -> dict[str, Any] | None:
    """A closed-loop run's estimate as the page draws it: the estimated robot and sheet paths
    (at most about 400 points), the final estimate, and the 2-sigma ellipse of the estimated
    sheet position at the end (radii [m] and the angle of the first axis [rad]). None open loop
    (the estimate is the plan's prediction)."""
    if result.mode != "closed" or len(result.trace.times) == 0:
        return None
    tr = result.trace
    k = max(1, len(tr.times) // 400)
    return {
        "robot": [[float(v) for v in row] for row in tr.est_robot[::k]],
        "sheet": [[float(v) for v in row] for row in tr.est_sheet[::k]],
        "final_robot": pose_list(result.estimate.T_desk_robot),
        "final_sheet": pose_list(result.estimate.T_desk_sheet),
        "ellipse": ellipse_of(tr.est_sheet[-1], tr.est_cov_sheet[-1]),
    }


class LiveObserver:
    """The executor's :class:`~mobipulator.control.observer.RunObserver` of a console run:
    the estimate and its ellipse go into the live state at each step, each event into the
    console's log as it happens, and each plan made after the first (a replan, or the
    executor's first plan when the page had none) is drawn when it is made."""

    def __init__(self, console: ConsoleRef, sc: Scenario, page_plan: bool) -> None:
        self.console = console
        self.sc = sc
        self.page_plan = page_plan  # the page's own plan is the first one: drawn already
        self.plans = 0
        self.drawn = 0  # the number of the plan drawn last
        self.events = 0

    def sample(
        self, t: float, true: State, est_x: FloatArray, est_P: FloatArray, w: FloatArray
    ) -> None:
        est = {
            "time": float(t),
            "robot": pose_list(est_x[0:3]),
            "sheet": pose_list(est_x[3:6]),
            "ellipse": ellipse_of(est_x[3:5], est_P[3:5, 3:5]),
        }
        self.console.view.show_estimate(est)

    def measurement(self, m: Measurement, fates: tuple[str, str]) -> None:
        pass  # the camera's poses are shown by the SensorTap (robot mode: the camera's own tap)

    def event(self, event: Any) -> None:
        c = self.console
        with c.lock:
            self.events += 1
            c.log.append(
                {
                    "time": time.time(),
                    "world_time": float(event.time),
                    "kind": str(event.kind),
                    "text": event.detail,
                }
            )
            del c.log[:-MAX_LOG]
            c._bump()
        c.wake()

    def plan(self, t: float, plan: Any, start: State) -> None:
        self.plans += 1
        if self.plans == 1 and self.page_plan:
            return
        # Drawn (the exact simulator's samples) in a thread of its own: the control loop does
        # not wait for the page's picture (on the robot the next windows are due).
        n = self.plans
        threading.Thread(
            target=self._draw, args=(n, t, plan, start), name="console-replan", daemon=True
        ).start()

    def _draw(self, n: int, t: float, plan: Any, start: State) -> None:
        replan = n > 1
        try:  # from the estimate it starts at
            doc = plan_view(
                self.sc,
                plan,
                status="replan" if replan else "executor",
                reason=(
                    f"replanned at {t:.2f} s from the estimate"
                    if replan
                    else "the executor's plan from its estimate"
                ),
                planning_time_s=0.0,
                start=start,
            )
        except MobipulatorError:
            return
        doc["start_time_s"] = float(t)
        c = self.console
        with c.lock:
            if n <= self.drawn or c.runs.observer is not self:
                return  # a later plan is drawn already, or another run began
            self.drawn = n
            c.plans.show(doc)
            c._bump()
        c.wake()


class DriveFailed(Exception):
    """The robot's driver failed (its error is the ``__cause__``); the run is reported failed."""


class OpenLoopView:
    """What the page sees of an open-loop robot run, called with the driver's progress: the
    drive (segment, times [s], the board's state), the commanded wheel speeds [rad/s] and,
    without a camera, the planned poses at the plan's time (the camera's are shown as they
    come)."""

    def __init__(
        self, console: ConsoleRef, sc: Scenario, plan: Any, samples: dict[str, Any]
    ) -> None:
        self.console = console
        self.sc = sc
        self.times = np.asarray(samples["t"], dtype=float)
        self.robots = np.asarray(samples["robot"], dtype=float)
        self.sheets = np.asarray(samples["sheet"], dtype=float)
        self.speeds = [np.asarray(s.wheel_speeds, dtype=float) for s in plan.segments]

    def __call__(self, pr: Any, st: Any, measured: bool) -> None:
        console = self.console
        k = max(pr.segment, 0)
        w = self.speeds[k] if pr.segment >= 0 and not pr.fraction >= 1.0 else np.zeros(4)
        drive = {
            "segment": pr.segment,
            "segments": pr.segments,
            "label": pr.label,
            "elapsed_s": pr.elapsed_s,
            "total_s": pr.total_s,
            "fraction": pr.fraction,
            "poses": "camera" if measured else "planned",
            "board": None
            if st is None
            else {
                "time_ms": st.time_ms,
                "state": board_state(st.state),
                "pulse_us": list(st.pulse_us),
                "queue_depth": st.queue_depth,
            },
        }
        console.view.show_drive(drive)
        if measured:  # the camera's poses were shown as they came; the commanded speeds
            console.view.show_wheel_speeds(w)
            return
        # No camera: the planned poses at the plan's time (the last sample not after it).
        i = max(int(np.searchsorted(self.times, pr.elapsed_s, side="right")) - 1, 0)
        state = State(self.robots[i], se2.relative(self.sheets[i], self.robots[i]))
        console.show_state(pr.elapsed_s, state, w, None, self.sc)


class Runs:
    """The console's runs and the last run's products (module docstring).

    Attributes:
        result: the RunResult of the last run, or None.
        result_scenario: the scenario it ran.
        run_log: its JSON-lines log (:class:`mobipulator.hardware.robot_link.RunLog`).
        plan_run_mcap: an open-loop robot run's MCAP log, as ``robot run --log FILE.mcap``
            writes it, or None.
        drive_result: how the last open-loop run on the robot ended (segments run, the
            confirming STATUS), or None.
        estimate_doc: its estimate as the page draws it (closed loop), or None.
        version: counts the runs ended (the page fetches the result when it moved).
        observer: the executor's observer of the run under way (closed loop), or None.
    """

    def __init__(self, console: ConsoleRef) -> None:
        self.console = console
        self.result: Any = None
        self.result_scenario: Scenario | None = None
        self.run_log = ""
        self.plan_run_mcap: bytes | None = None
        self.drive_result: dict[str, Any] | None = None
        self.estimate_doc: dict[str, Any] | None = None
        self.version = 0
        self.observer: LiveObserver | None = None

    def begin(self) -> None:
        """A run begins (under the console's lock): the last one's result, observer and robot
        record are dropped (its log and estimate stay until it ends)."""
        self.result = None
        self.observer = None
        self.drive_result = None
        self.plan_run_mcap = None

    def worker(self) -> Callable[[Scenario, Any], None]:
        """The worker of a run in the console's world."""
        config = self.console.config
        if config.robot is None:
            return self.run_sim
        return self.run_robot_open if config.open_loop else self.run_robot

    def replay_html(self) -> str | None:
        """The replay page of the last run (mobipulator.viz.run_replay), or None."""
        from mobipulator.viz.run_replay import run_replay_html

        c = self.console
        with c.lock:
            result, sc = self.result, self.result_scenario
            recorded = self.plan_run_mcap
        if recorded is not None:  # open loop on the robot: its log read back, as view --log
            import tempfile
            from pathlib import Path

            from mobipulator.logs.reader import read_log, run_from_log

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "run.mcap"
                path.write_bytes(recorded)
                result, sc = run_from_log(read_log(path))
        if result is None or sc is None:
            return None
        return run_replay_html(result, sc, title=f"mobipulator console run: {sc.name}")

    def run_log_mcap(self) -> bytes | None:
        """The last run as an MCAP log (mobipulator.logs.recorder.record_result), or None."""
        import tempfile
        from pathlib import Path

        from mobipulator.logs.recorder import record_result

        c = self.console
        with c.lock:
            result, sc = self.result, self.result_scenario
            physics = "robot" if c.config.robot is not None else c.physics_name()
            if self.plan_run_mcap is not None:  # open loop on the robot: robot run's log
                return self.plan_run_mcap
        if result is None or sc is None:
            return None
        with tempfile.TemporaryDirectory() as tmp:
            record_result(Path(tmp) / "run.mcap", result, sc, physics_name=physics)
            return (Path(tmp) / "run.mcap").read_bytes()

    def _publish(self, sc: Scenario) -> Callable[[float, State, FloatArray, StepSlip | None], None]:
        c = self.console

        def publish(t: float, state: State, w: FloatArray, slip: StepSlip | None) -> None:
            c.show_state(t, state, w, slip, sc)

        return publish

    def live_observer(self, sc: Scenario, page_plan: bool) -> LiveObserver:
        """The executor's observer of the run that starts (closed loop, simulation or robot):
        the page sees its estimate, events and replans as they happen. ``page_plan``: the run
        tracks the page's plan first (drawn already)."""
        c = self.console
        observer = LiveObserver(c, sc, page_plan)
        with c.lock:
            self.observer = observer
        return observer

    def run_sim(self, sc: Scenario, plan: Any) -> None:
        from mobipulator.control.executor import RunStopped, run_closed_loop, run_open_loop
        from mobipulator.control.result import sheet_goal_error
        from mobipulator.control.sensor import SENSORS
        from mobipulator.planning.budget import cancellable
        from mobipulator.sim import physics_for

        c = self.console
        options = c.executor_options()
        try:
            make = c.config.world
            inner = make(sc) if make is not None else physics_for(sc, c.physics_name())
            world = LivePhysics(
                inner, speed=c.config.speed, stop=c.stop_event, publish=self._publish(sc)
            )
            result = None
            if c.config.open_loop:
                try:
                    with cancellable(c.stop_event):
                        result = run_open_loop(sc, world, options, plan)
                except RunStopped:
                    pass  # the open loop has no safe-stop path of its own: the world stood
            else:
                camera = SENSORS.load(c.config.camera)(sc, world)
                if hasattr(camera, "on_tracked"):  # a camera of images (render): shown
                    camera.on_tracked = c.camera.offer
                sensor = SensorTap(camera, c.show_measurement)
                observer = self.live_observer(sc, plan is not None)
                # Stop sets the event: a plan or replan of the executor ends at its next
                # budget check, and the executor stops safely (result and log kept).
                with cancellable(c.stop_event):
                    result = run_closed_loop(sc, world, sensor, options, plan, observer=observer)
        except Exception as exc:
            self.finish_failed(f"the run failed: {exc}")
            return
        err = (
            result.goal_error
            if result is not None
            else sheet_goal_error(world.state, sc.sheet_goal)
        )
        if result is not None:
            from mobipulator.hardware.robot_link import RunLog, write_result_log

            stream = io.StringIO()
            log = RunLog(stream)
            log.write("note", 0.0, text=f"console run of {sc.name} ({c.physics_name()})")
            write_result_log(log, result)
            self.run_log = stream.getvalue()
        stopped_at = world.stopped_at
        if stopped_at is None and c.stop_event.is_set():
            # Stopped while the executor planned (its plan cancelled): the world had not stepped
            # since the request, so it stood from the request's world time on.
            stopped_at = world.time
        self._finish(sc, result, [float(err[0]), float(err[1])], stopped_at, world.time)

    def run_robot(self, sc: Scenario, plan: Any) -> None:
        from mobipulator.hardware.robot_link import RunLog
        from mobipulator.planning.budget import cancellable

        c = self.console
        stream = io.StringIO()
        try:
            # Stop: STOP goes out at once (stop_now), and the executor's plan ends at its next
            # budget check instead of being waited for.
            with cancellable(c.stop_event):
                outcome = c.config.robot.run(c, sc, plan, RunLog(stream))
        except Exception as exc:
            self.finish_failed(f"the robot run failed: {exc}")
            return
        result = outcome.result
        self.run_log = stream.getvalue()
        self._finish(sc, result, [float(v) for v in result.goal_error], None, float(result.time_s))
        with c.lock:  # however it ended, the robot was stopped and the STOP confirmed
            pulses = list(outcome.stop_status.pulse_us)
            c.message = f"{c.message}; STOP confirmed, pulses {pulses} us"
            c._bump()

    def run_robot_open(self, sc: Scenario, plan: Any) -> None:
        """Go open loop on the robot: the page's plan through ``robot run``'s driver."""
        from mobipulator.hardware.robot_link import RunLog

        c = self.console
        with c.lock:
            samples = dict(c.plan_doc["samples"]) if c.plan_doc is not None else None
        assert samples is not None  # start_run refuses an open-loop Go without the page's plan
        stream = io.StringIO()
        log = RunLog(stream)
        log.write("note", 0.0, text=f"console open-loop run of {sc.name} on the robot")
        try:
            out = self._drive_open_recorded(sc, plan, OpenLoopView(c, sc, plan, samples), log)
        except DriveFailed as failed:
            self.run_log = stream.getvalue()
            self.finish_failed(f"the robot run failed: {failed.__cause__}")
            return
        st = out.final_status
        summary = {
            "status": str(out.status),
            "wire_segments": out.wire_segments,
            "started": out.started,
            "stop_pulses_us": list(st.pulse_us),
            "frames_ok": st.frames_ok,
            "frames_bad": st.frames_bad,
        }
        log.write("result", c.live.time_s, **summary)
        self.run_log = stream.getvalue()
        self._finish_open(sc, out, summary)

    def _drive_open_recorded(self, sc: Scenario, plan: Any, show: OpenLoopView, log: Any) -> Any:
        """The robot's open-loop run of ``plan`` (its driver's outcome), recorded as ``robot run
        --log`` records it and kept for the MCAP download (a failed run's record too);
        :class:`DriveFailed` from the driver's error."""
        import tempfile
        from pathlib import Path

        from mobipulator.logs.plan_run import PlanRunLog

        c = self.console
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "run.mcap"
            record = PlanRunLog(path, sc, plan, c.config.robot.calibration)
            try:
                out = c.config.robot.run_open(c, plan, show, log, record)
            except Exception as exc:
                record.finish({"status": "failed", "reason": str(exc), "plan": sc.name}, str(exc))
                self.plan_run_mcap = path.read_bytes()
                raise DriveFailed from exc
            record.finish_run(out, sc.name)
            self.plan_run_mcap = path.read_bytes()
        return out

    def _finish_open(self, sc: Scenario, out: Any, summary: dict[str, Any]) -> None:
        """The end of an open-loop robot run: done or stopped, how many segments ran, where the
        camera (if any) last saw the sheet [mm, deg from its goal] and the confirmed STOP."""
        from mobipulator.hardware.driver import DriveStatus

        c = self.console
        st = out.final_status
        with c.lock:
            self.drive_result = summary
            ran = f"{out.started} of {out.wire_segments} segments ran open loop"
            seen = c.live.seen
            if c.config.robot.sensor is not None and seen and seen.get("sheet") is not None:
                dp, da = se2.distance(np.asarray(seen["sheet"], dtype=float), sc.sheet_goal)
                err = [float(dp), float(da)]
                c.goal_error = err
                where = (
                    f"the camera sees the sheet {err[0] * 1000:.2f} mm, "
                    f"{math.degrees(err[1]):.2f} deg from its goal"
                )
            else:
                where = "no camera: the sheet's pose is not measured"
            if c.stop_event.is_set() or out.status is DriveStatus.INTERRUPTED:
                c.status = ConsoleStatus.STOPPED
                info = dict(c.stop_info or {})
                info.update(stopped_at_s=c.live.time_s, end_time_s=c.live.time_s)
                c.stop_info = info
                c.message = f"{STOP_REASON}; {ran}; {where}"
            else:
                c.status = ConsoleStatus.DONE
                c.message = f"every segment ran ({ran}); {where}"
            c.message += f"; STOP confirmed, pulses {list(st.pulse_us)} us"
            c.note("run", f"{c.status.value}: {c.message}")

    def finish_failed(self, message: str) -> None:
        c = self.console
        with c.lock:
            c.status = ConsoleStatus.FAILED
            c.message = message
            c.note("error", message)

    def _finish(
        self,
        sc: Scenario,
        result: Any,
        goal_error: list[float],
        stopped_at: float | None,
        end_time: float,
    ) -> None:
        from mobipulator.control.result import RunStatus

        c = self.console
        with c.lock:
            self.result = result
            self.result_scenario = sc
            self.version += 1
            c.goal_error = goal_error
            summary = (
                f"the sheet ends {goal_error[0] * 1000:.2f} mm, "
                f"{math.degrees(goal_error[1]):.2f} deg from its goal"
            )
            if c.stop_event.is_set():
                c.status = ConsoleStatus.STOPPED
                info = dict(c.stop_info or {})
                info.update(stopped_at_s=stopped_at, end_time_s=end_time)
                c.stop_info = info
                c.message = f"{STOP_REASON}; {summary}"
            elif result is not None and result.status is RunStatus.EXACT:
                c.status = ConsoleStatus.DONE
                c.message = result.reason
            else:
                c.status = ConsoleStatus.FAILED
                c.message = result.reason if result is not None else summary
            c.note("run", f"{c.status.value}: {c.message}")
            told = self.observer.events if self.observer is not None else 0
            if result is not None:
                for e in result.events[told:]:  # those the observer did not log as they came
                    c.log.append(
                        {"time": None, "world_time": e.time, "kind": e.kind, "text": e.detail}
                    )
                del c.log[:-MAX_LOG]
            self.estimate_doc = estimate_view(result) if result is not None else None
            if result is not None:
                st = result.final
                c.show_state(end_time, st, np.zeros(4), None, sc)
                if c.plan_doc is None and result.plans:
                    self._show_executor_plan(sc, result)

    def _show_executor_plan(self, sc: Scenario, result: Any) -> None:
        """Draw the executor's first plan (it planned itself: Go without Plan)."""
        c = self.console
        try:
            doc = plan_view(
                sc,
                result.plans[0][1],
                status="executor",
                reason="the executor's plan from its estimate",
                planning_time_s=result.planning_time_s,
                start=result.plan_starts[0],
            )
        except MobipulatorError:
            return
        c.plans.show(doc)
