"""The console's state: the scenario being edited, its plan, the run, who drives, the live view.

One :class:`Console` serves every page and script. It is the only place that starts work, and
it starts at most one thing at a time (a plan or a run, in a worker thread, never on the web
server's event loop), so two pages can never start two runs. Everything it runs is the
library's: the scenario reader and the planners' checks for validity
(:mod:`mobipulator.console.document`), the planner registry
(:func:`mobipulator.planning.base.make_planner`), the exact simulator to draw a plan
(:func:`mobipulator.sim.simulate`), the executor (:mod:`mobipulator.control.executor`) over the
world of :func:`mobipulator.sim.physics_for` and the simulated camera, or over the robot link.

Control: any number of clients watch; one (the *controller*) may edit, plan and run. A client
that asks while nobody holds control gets it; another can take it over (the page asks first).
Stop is accepted from every client: a safety stop needs no permission. When the controller's
last page closes, control is free again, and a run under way stops (a page that is gone can no
longer stop it).

Status (``run-status`` on the page): idle, planning, planned, running, stopping, stopped,
done (the sheet ended within the scenario's tolerance), failed (anything else, with the reason
as the message).
"""

from __future__ import annotations

import enum
import io
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.console.camera_view import CameraView
from mobipulator.console.document import Validity, apply_edit, check, parse_edit, scenario_toml
from mobipulator.console.live import STOP_REASON, LivePhysics, SensorTap, wheel_surfaces
from mobipulator.control.sensor import Measurement
from mobipulator.errors import MobipulatorError
from mobipulator.physics import StepSlip
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Default planning budget [s] when neither the console nor the scenario gives one.
DEFAULT_TIME_BUDGET = 5.0
#: [s] between two samples of a drawn plan.
PLAN_SAMPLE_S = 0.05
#: Most events kept in the console's log.
MAX_LOG = 500


class ConsoleStatus(enum.Enum):
    """What the console is doing (the page's ``run-status``)."""

    IDLE = "idle"
    PLANNING = "planning"
    PLANNED = "planned"
    RUNNING = "running"
    STOPPING = "stopping"
    STOPPED = "stopped"
    DONE = "done"
    FAILED = "failed"


BUSY = (ConsoleStatus.PLANNING, ConsoleStatus.RUNNING, ConsoleStatus.STOPPING)


class ConsoleConflict(MobipulatorError):
    """A command that cannot be done now: another client drives, or a plan or run is under way
    (HTTP 409)."""


@dataclass(frozen=True)
class ConsoleConfig:
    """How the console runs a task.

    Attributes:
        physics: "ideal" or "friction" (a name of the Physics registry); None: the scenario's.
        speed: world seconds per wall-clock second in simulation (``inf``: as fast as it goes).
        planner: a registered planner's name; None: the scenario's [planner] name, else search.
        time_budget: [s] planning budget; None: the scenario's, else 5 s.
        open_loop: stream the plan without feedback (closed loop through the camera otherwise).
        camera: the simulated camera, a name of the sensor registry
            (:data:`mobipulator.control.sensor.SENSORS`).
        robot: the robot world (:class:`mobipulator.console.robot.RobotWorld`); None:
            simulation.
        world: in simulation, the world of a scenario (a Physics at its start) instead of
            ``physics_for(scenario, physics)``: a world of a script's or a test's own, such
            as a servo mismatch.
        executor: the executor's options over its defaults (names of
            :class:`~mobipulator.control.executor.ExecutorOptions`).
    """

    physics: str | None = None
    speed: float = 1.0
    planner: str | None = None
    time_budget: float | None = None
    open_loop: bool = False
    camera: str = "sim"
    robot: Any = None
    world: Callable[[Scenario], Any] | None = None
    executor: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class _Live:
    """The latest state of the world the page shows."""

    time_s: float = 0.0
    state: State | None = None
    wheel_speeds: list[float] = field(default_factory=lambda: [0.0] * 4)
    slip: list[float] | None = None
    surfaces: list[str] = field(default_factory=list)
    seen: dict[str, Any] | None = None
    estimate: dict[str, Any] | None = None  # the executor's, closed loop (time, poses, ellipse)
    drive: dict[str, Any] | None = None  # open loop on the robot: the plan's progress, STATUS
    server_time: float = 0.0


def _pose(T: Any) -> list[float]:
    return [float(v) for v in se2.wrap_pose(np.asarray(T, dtype=float))]


def _robot_doc(r: Robot) -> dict[str, Any]:
    """The robot's geometry as the page draws it: half length and width, wheel radius and
    width [m], the footprint's corners and the wheels' centres [m] (robot frame)."""
    return {
        "half_length": r.a,
        "half_width": r.b,
        "wheel_radius": r.c,
        "wheel_width": r.wheel_width,
        "footprint": [[float(x), float(y)] for x, y in r.footprint()],
        "wheels": [[float(x), float(y)] for x, y in r.wheel_positions()],
    }


def scene_of(sc: Scenario) -> dict[str, Any]:
    """The still scene a page draws: desk, sheet size, obstacles, the robot's geometry."""
    r = sc.robot
    return {
        "desk": [float(v) for v in sc.world.desk_size],
        "sheet_size": [float(v) for v in sc.world.sheet_size],
        "obstacles": [[[float(x), float(y)] for x, y in ob] for ob in sc.world.obstacles],
        "robot": _robot_doc(r),
        "tolerance": [float(v) for v in sc.tolerance],
    }


def _scene_from_data(data: Mapping[str, Any]) -> dict[str, Any] | None:
    """What can be drawn of a scenario table the reader refused (desk, sheet size, obstacles)."""
    from mobipulator.geometry import SHEET_PRESETS

    try:
        desk = [float(v) for v in data["desk"]["size"]]
        sheet = data.get("sheet", {})
        size = SHEET_PRESETS[sheet["preset"]] if "preset" in sheet else sheet["size"]
        obstacles = [ob["polygon"] for ob in data.get("obstacles", [])]
        r = Robot(**{k: v for k, v in data.get("robot", {}).items() if k != "start"})
    except (KeyError, TypeError, ValueError, MobipulatorError):
        return None
    return {
        "desk": desk,
        "sheet_size": [float(v) for v in size],
        "obstacles": obstacles,
        "robot": _robot_doc(r),
        "tolerance": [0.005, math.radians(2.0)],
    }


def plan_view(
    sc: Scenario,
    plan: Any,
    *,
    status: str,
    reason: str,
    planning_time_s: float,
    start: State | None = None,
) -> dict[str, Any]:
    """A plan as the page draws it: the exact simulator's samples of the robot and the sheet
    from ``start`` (default the scenario's), the segments (label, contact mode, wheel speeds,
    start time) and the instants of control switches (the moving axle changes) and reversals
    (the robot's forward speed changes sign)."""
    from mobipulator.kinematics import robot_twist
    from mobipulator.sim import simulate

    sim = simulate(sc, plan, sample_step=PLAN_SAMPLE_S, check_constraints=False, start=start)
    tr = sim.trajectory
    segments = []
    marks = []
    t = 0.0
    prev_axles: tuple[bool, bool] | None = None
    prev_dir = 0.0
    for i, s in enumerate(plan.segments):
        w = np.asarray(s.wheel_speeds, dtype=float)
        axles = (bool(np.any(w[:2] != 0)), bool(np.any(w[2:] != 0)))
        u = float(robot_twist(plan.robot, w)[0])
        direction = math.copysign(1.0, u) if abs(u) > 1e-9 else 0.0
        if prev_axles is not None and any(axles) and axles != prev_axles:
            marks.append({"time": t, "kind": "switch", "segment": i})
        if direction and prev_dir and direction != prev_dir:
            marks.append({"time": t, "kind": "reversal", "segment": i})
        if any(axles):
            prev_axles = axles
        if direction:
            prev_dir = direction
        segments.append(
            {
                "start": t,
                "duration": s.duration,
                "label": s.label,
                "mode": s.mode,
                "wheel_speeds": [float(v) for v in w],
            }
        )
        t += s.duration
    return {
        "planner": None,
        "status": status,
        "reason": reason,
        "planning_time_s": planning_time_s,
        "duration_s": plan.duration,
        "samples": {
            "t": [float(v) for v in tr.times],
            "robot": [[float(v) for v in row] for row in tr.T_desk_robot],
            "sheet": [[float(v) for v in row] for row in tr.T_desk_sheet],
            "segment": [int(k) for k in tr.segment],
        },
        "segments": segments,
        "marks": marks,
        "plan": plan.to_dict(),
    }


def board_state(code: int) -> str:
    """A STATUS ``state`` as the page shows it ("idle", "running", ...; else the number)."""
    from mobipulator.hardware import protocol as p

    try:
        return p.State(code).name.lower()
    except ValueError:
        return str(code)


def _lower_priority() -> None:
    """Lower this thread's CPU priority (Linux: per thread): the pages and the server's event
    loop stay responsive while a plan computes. The plan is the same (its budget is work)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
    except (AttributeError, OSError):  # another system, or not allowed: plan at normal priority
        pass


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
        "final_robot": _pose(result.estimate.T_desk_robot),
        "final_sheet": _pose(result.estimate.T_desk_sheet),
        "ellipse": ellipse_of(tr.est_sheet[-1], tr.est_cov_sheet[-1]),
    }


class _LiveObserver:
    """The executor's :class:`~mobipulator.control.observer.RunObserver` of a console run:
    the estimate and its ellipse go into the live state at each step, each event into the
    console's log as it happens, and each plan made after the first (a replan, or the
    executor's first plan when the page had none) is drawn when it is made."""

    def __init__(self, console: Console, sc: Scenario, page_plan: bool) -> None:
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
            "robot": _pose(est_x[0:3]),
            "sheet": _pose(est_x[3:6]),
            "ellipse": ellipse_of(est_x[3:5], est_P[3:5, 3:5]),
        }
        with self.console.lock:
            self.console.live.estimate = est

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
            if n <= self.drawn or c.observer is not self:
                return  # a later plan is drawn already, or another run began
            self.drawn = n
            c.plan_doc = doc
            c.plan_version += 1
            c._bump()
        c.wake()


class _DriveFailed(Exception):
    """The robot's driver failed (its error is the ``__cause__``); the run is reported failed."""


class _OpenLoopView:
    """What the page sees of an open-loop robot run, called with the driver's progress: the
    drive (segment, times [s], the board's state), the commanded wheel speeds [rad/s] and,
    without a camera, the planned poses at the plan's time (the camera's are shown as they
    come)."""

    def __init__(self, console: Console, sc: Scenario, plan: Any, samples: dict[str, Any]) -> None:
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
        with console.lock:
            console.live.drive = drive
        if measured:  # the camera's poses were shown as they came; the commanded speeds
            with console.lock:
                console.live.wheel_speeds = [float(v) for v in w]
                console.live_version += 1
            console.wake()
            return
        # No camera: the planned poses at the plan's time (the last sample not after it).
        i = max(int(np.searchsorted(self.times, pr.elapsed_s, side="right")) - 1, 0)
        state = State(self.robots[i], se2.relative(self.sheets[i], self.robots[i]))
        console.show_state(pr.elapsed_s, state, w, None, self.sc)


class Console:
    """The console's one state (module docstring).

    Args:
        data: the scenario table (parsed TOML) to start from.
        source: where it came from (shown, and in error messages).
        config: how tasks are run.
    """

    def __init__(
        self, data: Mapping[str, Any], source: str, config: ConsoleConfig | None = None
    ) -> None:
        self.config = config or ConsoleConfig()
        self.lock = threading.RLock()
        self.data: dict[str, Any] = dict(data)
        self.source = source
        self.validity: Validity = check(self.data, source)
        self.status = ConsoleStatus.IDLE
        self.message = ""
        self.planning: Any = None  # the PlanningResult of the last Plan
        self.plan_doc: dict[str, Any] | None = None
        self.plan_version = 0
        self.plan_started: float | None = None
        self.plan_budget = 0.0
        #: The budget report of the last plan Stop cancelled (ended_by "cancelled"), or None.
        self.plan_cancelled: Any = None
        self.result: Any = None  # the RunResult of the last run
        self.run_log = ""  # its JSON-lines log (mobipulator.hardware.robot_link.RunLog)
        #: An open-loop robot run's MCAP log, as ``robot run --log FILE.mcap`` writes it.
        self.plan_run_mcap: bytes | None = None
        #: How the last open-loop run on the robot ended (segments run, the confirming STATUS).
        self.drive_result: dict[str, Any] | None = None
        self.estimate_doc: dict[str, Any] | None = None  # its estimate (closed loop)
        self.result_scenario: Scenario | None = None
        self.run_version = 0
        self.goal_error: list[float] | None = None
        self.stop_event = threading.Event()
        self.stop_info: dict[str, Any] | None = None
        self.worker: threading.Thread | None = None
        self.controller: str | None = None
        self.sockets: dict[str, int] = {}
        self.log: list[dict[str, Any]] = []
        self.ended_at_shutdown: str | None = None
        self.observer: _LiveObserver | None = None  # the run's, closed loop in simulation
        self.status_version = 0
        self.live = _Live()
        self.live_version = 0
        #: Called (from any thread) after the live state changed: the sockets' wake-ups.
        self.watchers: set[Callable[[], None]] = set()
        #: The camera's latest frame (a closed-loop camera that renders or reads images: the
        #: robot's, or the simulated ``render`` camera).
        self.camera = CameraView(changed=self._camera_changed)
        if self.config.robot is not None:
            self.config.robot.attach_camera(self.camera.offer)
        self._reset_live()

    # -- reading ----------------------------------------------------------------------------

    @property
    def scenario(self) -> Scenario | None:
        return self.validity.scenario

    def _bump(self) -> None:
        self.status_version += 1

    def note(self, kind: str, text: str) -> None:
        """Add a line to the console's event log (shown on the page)."""
        with self.lock:
            self.log.append({"time": time.time(), "kind": kind, "text": text})
            del self.log[:-MAX_LOG]
            self._bump()

    def _reset_live(self) -> None:
        """The live view back at the start (the table's, when the reader refused it)."""
        sc = self.scenario
        if sc is not None:
            state = State(np.asarray(sc.robot_start, dtype=float), sc.shape_start)
        else:
            try:
                robot = np.array(self.data["robot"]["start"], dtype=float).reshape(3)
                sheet = np.array(self.data["sheet"]["start"], dtype=float).reshape(3)
            except (KeyError, TypeError, ValueError):
                return
            state = State(robot, se2.relative(sheet, robot))
        self.show_state(0.0, state, np.zeros(4), None, sc)

    def show_state(
        self,
        t: float,
        state: State,
        w: FloatArray,
        slip: StepSlip | None,
        sc: Scenario | None = None,
    ) -> None:
        sc = sc or self.scenario
        surfaces = (
            wheel_surfaces(sc.robot, state, sc.world.sheet_size, sc.world.desk_size)
            if sc is not None
            else []
        )
        with self.lock:
            lv = self.live
            lv.time_s, lv.state, lv.server_time = float(t), state, time.time()
            lv.wheel_speeds = [float(v) for v in w]
            lv.slip = None if slip is None else [float(v) for v in slip.wheel_slip_speed]
            lv.surfaces = surfaces
            self.live_version += 1
        self.wake()

    def _camera_changed(self) -> None:
        with self.lock:
            self.live_version += 1
        self.wake()

    def desk_size(self) -> tuple[float, float] | None:
        """[m] the desk of the scenario (or of the table the reader refused), or None."""
        sc = self.scenario
        if sc is not None:
            return (float(sc.world.desk_size[0]), float(sc.world.desk_size[1]))
        scene = _scene_from_data(self.data)
        return None if scene is None else (float(scene["desk"][0]), float(scene["desk"][1]))

    def wake(self) -> None:
        """Tell the sockets that the status or the live state changed (from any thread)."""
        with self.lock:
            watchers = list(self.watchers)
        for wake in watchers:
            wake()

    def live_dict(self) -> dict[str, Any]:
        """The live state message (``type`` "state")."""
        camera = self.camera.summary()
        with self.lock:
            lv = self.live
            st = lv.state
            return {
                "type": "state",
                "version": self.live_version,
                "t_world": lv.time_s,
                "t_server": lv.server_time,
                "robot": None if st is None else _pose(st.T_desk_robot),
                "sheet": None if st is None else _pose(st.T_desk_sheet),
                "wheel_speeds": lv.wheel_speeds,
                "slip": lv.slip,
                "surfaces": lv.surfaces,
                "seen": lv.seen,
                "estimate": lv.estimate,
                "drive": lv.drive,
                "camera": camera,
            }

    def status_dict(self, client: str | None) -> dict[str, Any]:
        """``GET /api/status``: everything a page shows but the live state and the plan."""
        with self.lock:
            sc = self.scenario
            data = self.data
            st = self.live.state
            goal = data.get("sheet", {}).get("goal")
            progress = None
            if self.status is ConsoleStatus.PLANNING and self.plan_started is not None:
                progress = {
                    "elapsed_s": time.monotonic() - self.plan_started,
                    "budget_s": self.plan_budget,
                }
            return {
                "type": "status",
                "version": self.status_version,
                "status": self.status.value,
                "message": self.message,
                "goal": goal,
                "robot_start": data.get("robot", {}).get("start"),
                "sheet_start": data.get("sheet", {}).get("start"),
                "sheet": None if st is None else _pose(st.T_desk_sheet),
                "robot": None if st is None else _pose(st.T_desk_robot),
                "goal_error": self.goal_error,
                "controller": client is not None and client == self.controller,
                "controlled_by": self.controller,
                "clients": sum(self.sockets.values()),
                **self.validity.to_dict(),
                "scene": scene_of(sc) if sc is not None else _scene_from_data(data),
                "name": data.get("name", ""),
                "source": self.source,
                "world": "robot" if self.config.robot is not None else "sim",
                "physics": self.physics_name(),
                "speed": self.config.speed if math.isfinite(self.config.speed) else None,
                "loop": "open" if self.config.open_loop else "closed",
                "planner": self.planner_name(),
                "time_budget": self.time_budget(),
                "progress": progress,
                "plan_cancelled": (
                    None if self.plan_cancelled is None else self.plan_cancelled.to_dict()
                ),
                "tube_m": self.executor_options().tube_position_m,
                "plan_version": self.plan_version,
                "has_plan": self.plan_doc is not None,
                "run_version": self.run_version,
                "has_estimate": self.estimate_doc is not None,
                "stop": self.stop_info,
                "drive": self.live.drive,
                "drive_result": self.drive_result,
                "log": self.log[-50:],
                "health": self.config.robot.health() if self.config.robot is not None else None,
            }

    def planner_name(self) -> str:
        sc = self.scenario
        name = self.config.planner or (sc.planner.get("name") if sc is not None else None)
        return str(name or "search")

    def time_budget(self) -> float:
        sc = self.scenario
        b = self.config.time_budget or (sc.planner.get("time_budget") if sc is not None else None)
        return float(b or DEFAULT_TIME_BUDGET)

    def physics_name(self) -> str:
        sc = self.scenario
        if self.config.physics:
            return self.config.physics
        return sc.physics.model if sc is not None else "ideal"

    def replay_html(self) -> str | None:
        """The replay page of the last run (mobipulator.viz.run_replay), or None."""
        from mobipulator.viz.run_replay import run_replay_html

        with self.lock:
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

        with self.lock:
            result, sc = self.result, self.result_scenario
            physics = "robot" if self.config.robot is not None else self.physics_name()
            if self.plan_run_mcap is not None:  # open loop on the robot: robot run's log
                return self.plan_run_mcap
        if result is None or sc is None:
            return None
        with tempfile.TemporaryDirectory() as tmp:
            record_result(Path(tmp) / "run.mcap", result, sc, physics_name=physics)
            return (Path(tmp) / "run.mcap").read_bytes()

    def scenario_text(self) -> str:
        with self.lock:
            return scenario_toml(self.data, f"saved by mobipulator console from {self.source}")

    # -- control ------------------------------------------------------------------------------

    def connect(self, client: str) -> None:
        """A page's live socket opened: it takes control when nobody holds it."""
        with self.lock:
            self.sockets[client] = self.sockets.get(client, 0) + 1
            if self.controller is None:
                self.controller = client
            self._bump()

    def disconnect(self, client: str) -> None:
        """A page's live socket closed: the controller's last page gone frees control and stops
        a run under way."""
        with self.lock:
            n = self.sockets.get(client, 0) - 1
            if n > 0:
                self.sockets[client] = n
            else:
                self.sockets.pop(client, None)
                if self.controller == client:
                    self.controller = None
                    if self.status in (ConsoleStatus.RUNNING, ConsoleStatus.PLANNING):
                        self.note("stop", "the controlling page closed: stopping the run")
                        self._request_stop("the controlling page closed")
            self._bump()

    def take_control(self, client: str) -> None:
        with self.lock:
            if self.controller != client:
                previous = self.controller
                self.controller = client
                self.note(
                    "control", f"{client} took control" + (f" from {previous}" if previous else "")
                )
            self._bump()

    def release_control(self, client: str) -> None:
        with self.lock:
            if self.controller == client:
                self.controller = None
                self._bump()

    def _require_control(self, client: str, what: str) -> None:
        if self.controller is None:
            self.controller = client  # nobody drives: the first to ask does
            self._bump()
        elif self.controller != client:
            raise ConsoleConflict(
                f"cannot {what}: {self.controller} holds control (take control first)"
            )
        if self.status in BUSY:
            raise ConsoleConflict(f"cannot {what} while {self.status.value}")

    # -- editing ------------------------------------------------------------------------------

    def check_edit(self, edit: Any) -> Validity:
        """The validity the scenario would have with ``edit`` (nothing changes)."""
        changes = parse_edit(edit)
        with self.lock:
            data = apply_edit(self.data, changes)
        return check(data, self.source)

    def edit(self, client: str, edit: Any) -> None:
        """Apply ``edit`` (see :func:`~mobipulator.console.document.parse_edit`); the plan, made
        for the scenario before, is dropped."""
        changes = parse_edit(edit)
        with self.lock:
            self._require_control(client, "edit the scenario")
            data = apply_edit(self.data, changes)
        validity = check(data, self.source)
        with self.lock:
            if self.status in BUSY:
                raise ConsoleConflict(f"cannot edit the scenario while {self.status.value}")
            self.data, self.validity = data, validity
            self._forget_plan()
            self._reset_live()
            self._bump()

    def load(self, client: str, data: Mapping[str, Any], source: str) -> None:
        """Replace the scenario by an uploaded one (already read by the scenario reader)."""
        validity = check(data, source)
        with self.lock:
            self._require_control(client, "load a scenario")
            self.data, self.source, self.validity = dict(data), source, validity
            self._forget_plan()
            self._reset_live()
            self.note("scenario", f"loaded {source}")

    def _forget_plan(self) -> None:
        self.planning = None
        self.plan_doc = None
        self.plan_version += 1
        self.goal_error = None
        self.stop_info = None
        self.status = ConsoleStatus.IDLE
        self.message = "" if self.validity.ok else self.validity.reason

    # -- planning -----------------------------------------------------------------------------

    def _require_valid(self, what: str) -> Scenario:
        sc = self.validity.scenario
        if not self.validity.ok or sc is None:
            raise ConsoleConflict(f"cannot {what}: {self.validity.reason}")
        return sc

    def start_plan(self, client: str) -> None:
        """Plan in a worker thread with the chosen planner and budget."""
        with self.lock:
            self._require_control(client, "plan")
            sc = self._require_valid("plan")
            self.stop_event.clear()
            self.status = ConsoleStatus.PLANNING
            self.message = ""
            self.plan_started = time.monotonic()
            self.plan_budget = self.time_budget()
            self.plan_cancelled = None
            self.goal_error = None
            self.stop_info = None
            self._bump()
            self._start(self._plan_worker, sc, self.planner_name(), self.plan_budget)

    def _start(self, target: Callable[..., None], *args: Any) -> None:
        self.worker = threading.Thread(target=target, args=args, name="console-worker", daemon=True)
        self.worker.start()

    def executor_options(self) -> Any:
        """The executor's options of a run: its defaults (those of `mobipulator run`), planning
        with the console's planner."""
        from mobipulator.control.executor import ExecutorOptions

        return ExecutorOptions(**{"planner_name": self.planner_name(), **self.config.executor})

    def _plan_once(self, sc: Scenario, name: str, budget: float) -> Any:
        """One plan, bounded as the executor bounds its plans (a work budget worth ``budget``
        seconds by default: the same plan at any load). Closed loop, it plans as the executor
        does (its planner options and widened margins), so that the plan drawn is one the
        executor can track."""
        from mobipulator.control.executor import plan_budget, planner_options, planning_scenario
        from mobipulator.planning.base import make_planner

        o = self.executor_options()
        wall, work = plan_budget(o, budget)
        task, opts = sc, {}
        if not self.config.open_loop:
            start = State(np.asarray(sc.robot_start, dtype=float), sc.shape_start)
            task, opts = planning_scenario(sc, start, o.replanner.plan_margin_m), planner_options(o)
        return make_planner(name, **opts).plan(task, time_budget=wall, work_budget=work)

    def _plan_worker(self, sc: Scenario, name: str, budget: float) -> None:
        from mobipulator.planning.budget import PlanningCancelled, cancellable

        _lower_priority()
        try:
            # Stop sets the event: the planner ends at its next budget check.
            with cancellable(self.stop_event):
                result = self._plan_once(sc, name, budget)
            doc = None
            if result.plan.segments:
                doc = plan_view(
                    sc,
                    result.plan,
                    status=result.status.value,
                    reason=result.reason,
                    planning_time_s=result.planning_time,
                )
            if doc is not None:
                doc["planner"] = name
        except PlanningCancelled as exc:
            with self.lock:
                self.status = ConsoleStatus.STOPPED
                self.message = f"planning stopped: {exc}; no plan, nothing runs"
                self.plan_cancelled = exc.report
                self.note("plan", self.message)
            return
        except Exception as exc:  # a planner failure is a banner, never a dead console
            with self.lock:
                self.status = ConsoleStatus.FAILED
                self.message = f"planning failed: {exc}"
                self.note("error", self.message)
            return
        with self.lock:
            if self.stop_event.is_set():
                self.status = ConsoleStatus.STOPPED
                self.message = "planning stopped; its plan was dropped"
                self._bump()
                return
            usable = result.plan.segments and result.status.value != "infeasible"
            self.planning = result if usable else None
            self.plan_doc = doc if usable else None
            self.plan_version += 1
            self.status = ConsoleStatus.PLANNED if usable else ConsoleStatus.FAILED
            self.message = f"{name} planner: {result.status.value}: {result.reason}"
            self.note("plan", self.message)

    # -- running ------------------------------------------------------------------------------

    def start_run(self, client: str) -> None:
        """Go: run the plan (or, without one, let the executor plan) in the chosen world."""
        with self.lock:
            self._require_control(client, "start a run")
            sc = self._require_valid("start a run")
            plan = self.planning.plan if self.planning is not None else None
            robot_open = self.config.robot is not None and self.config.open_loop
            if robot_open and (plan is None or self.plan_doc is None):
                raise ConsoleConflict(
                    "cannot start a run: open loop on the robot streams the page's plan "
                    "(press Plan first)"
                )
            self.stop_event.clear()
            self.status = ConsoleStatus.RUNNING
            self.message = "" if plan is not None else "no plan yet: the executor plans first"
            self.goal_error = None
            self.stop_info = None
            self.result = None
            self.observer = None
            self.live.estimate = None
            self.live.drive = None
            self.drive_result = None
            self.plan_run_mcap = None
            self._bump()
            target = self._run_sim
            if self.config.robot is not None:
                target = self._run_robot_open if self.config.open_loop else self._run_robot
            self._start(target, sc, plan)

    def _publish(self, sc: Scenario) -> Callable[[float, State, FloatArray, StepSlip | None], None]:
        def publish(t: float, state: State, w: FloatArray, slip: StepSlip | None) -> None:
            self.show_state(t, state, w, slip, sc)

        return publish

    def live_observer(self, sc: Scenario, page_plan: bool) -> _LiveObserver:
        """The executor's observer of the run that starts (closed loop, simulation or robot):
        the page sees its estimate, events and replans as they happen. ``page_plan``: the run
        tracks the page's plan first (drawn already)."""
        observer = _LiveObserver(self, sc, page_plan)
        with self.lock:
            self.observer = observer
        return observer

    def show_measurement(self, m: Measurement) -> None:
        with self.lock:
            self.live.seen = {
                "time": m.time,
                "robot": None if m.robot is None else _pose(m.robot),
                "sheet": None if m.sheet is None else _pose(m.sheet),
            }

    def _run_sim(self, sc: Scenario, plan: Any) -> None:
        from mobipulator.control.executor import RunStopped, run_closed_loop, run_open_loop
        from mobipulator.control.result import sheet_goal_error
        from mobipulator.control.sensor import SENSORS
        from mobipulator.planning.budget import cancellable
        from mobipulator.sim import physics_for

        options = self.executor_options()
        try:
            make = self.config.world
            inner = make(sc) if make is not None else physics_for(sc, self.physics_name())
            world = LivePhysics(
                inner, speed=self.config.speed, stop=self.stop_event, publish=self._publish(sc)
            )
            result = None
            if self.config.open_loop:
                try:
                    with cancellable(self.stop_event):
                        result = run_open_loop(sc, world, options, plan)
                except RunStopped:
                    pass  # the open loop has no safe-stop path of its own: the world stood
            else:
                camera = SENSORS.load(self.config.camera)(sc, world)
                if hasattr(camera, "on_tracked"):  # a camera of images (render): shown
                    camera.on_tracked = self.camera.offer
                sensor = SensorTap(camera, self.show_measurement)
                observer = self.live_observer(sc, plan is not None)
                # Stop sets the event: a plan or replan of the executor ends at its next
                # budget check, and the executor stops safely (result and log kept).
                with cancellable(self.stop_event):
                    result = run_closed_loop(sc, world, sensor, options, plan, observer=observer)
        except Exception as exc:
            self._finish_failed(f"the run failed: {exc}")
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
            log.write("note", 0.0, text=f"console run of {sc.name} ({self.physics_name()})")
            write_result_log(log, result)
            self.run_log = stream.getvalue()
        stopped_at = world.stopped_at
        if stopped_at is None and self.stop_event.is_set():
            # Stopped while the executor planned (its plan cancelled): the world had not stepped
            # since the request, so it stood from the request's world time on.
            stopped_at = world.time
        self._finish(sc, result, [float(err[0]), float(err[1])], stopped_at, world.time)

    def _run_robot(self, sc: Scenario, plan: Any) -> None:
        from mobipulator.hardware.robot_link import RunLog
        from mobipulator.planning.budget import cancellable

        stream = io.StringIO()
        try:
            # Stop: STOP goes out at once (stop_now), and the executor's plan ends at its next
            # budget check instead of being waited for.
            with cancellable(self.stop_event):
                outcome = self.config.robot.run(self, sc, plan, RunLog(stream))
        except Exception as exc:
            self._finish_failed(f"the robot run failed: {exc}")
            return
        result = outcome.result
        self.run_log = stream.getvalue()
        self._finish(sc, result, [float(v) for v in result.goal_error], None, float(result.time_s))
        with self.lock:  # however it ended, the robot was stopped and the STOP confirmed
            pulses = list(outcome.stop_status.pulse_us)
            self.message = f"{self.message}; STOP confirmed, pulses {pulses} us"
            self._bump()

    def _run_robot_open(self, sc: Scenario, plan: Any) -> None:
        """Go open loop on the robot: the page's plan through ``robot run``'s driver."""
        from mobipulator.hardware.robot_link import RunLog

        with self.lock:
            samples = dict(self.plan_doc["samples"]) if self.plan_doc is not None else None
        assert samples is not None  # start_run refuses an open-loop Go without the page's plan
        stream = io.StringIO()
        log = RunLog(stream)
        log.write("note", 0.0, text=f"console open-loop run of {sc.name} on the robot")
        try:
            out = self._drive_open_recorded(sc, plan, _OpenLoopView(self, sc, plan, samples), log)
        except _DriveFailed as failed:
            self.run_log = stream.getvalue()
            self._finish_failed(f"the robot run failed: {failed.__cause__}")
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
        log.write("result", self.live.time_s, **summary)
        self.run_log = stream.getvalue()
        self._finish_open(sc, out, summary)

    def _drive_open_recorded(self, sc: Scenario, plan: Any, show: _OpenLoopView, log: Any) -> Any:
        """The robot's open-loop run of ``plan`` (its driver's outcome), recorded as ``robot run
        --log`` records it and kept for the MCAP download (a failed run's record too);
        :class:`_DriveFailed` from the driver's error."""
        import tempfile
        from pathlib import Path

        from mobipulator.logs.plan_run import PlanRunLog

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "run.mcap"
            record = PlanRunLog(path, sc, plan, self.config.robot.calibration)
            try:
                out = self.config.robot.run_open(self, plan, show, log, record)
            except Exception as exc:
                record.finish({"status": "failed", "reason": str(exc), "plan": sc.name}, str(exc))
                self.plan_run_mcap = path.read_bytes()
                raise _DriveFailed from exc
            record.finish_run(out, sc.name)
            self.plan_run_mcap = path.read_bytes()
        return out

    def _finish_open(self, sc: Scenario, out: Any, summary: dict[str, Any]) -> None:
        """The end of an open-loop robot run: done or stopped, how many segments ran, where the
        camera (if any) last saw the sheet [mm, deg from its goal] and the confirmed STOP."""
        from mobipulator.hardware.driver import DriveStatus

        st = out.final_status
        with self.lock:
            self.drive_result = summary
            ran = f"{out.started} of {out.wire_segments} segments ran open loop"
            seen = self.live.seen
            if self.config.robot.sensor is not None and seen and seen.get("sheet") is not None:
                dp, da = se2.distance(np.asarray(seen["sheet"], dtype=float), sc.sheet_goal)
                err = [float(dp), float(da)]
                self.goal_error = err
                where = (
                    f"the camera sees the sheet {err[0] * 1000:.2f} mm, "
                    f"{math.degrees(err[1]):.2f} deg from its goal"
                )
            else:
                where = "no camera: the sheet's pose is not measured"
            if self.stop_event.is_set() or out.status is DriveStatus.INTERRUPTED:
                self.status = ConsoleStatus.STOPPED
                info = dict(self.stop_info or {})
                info.update(stopped_at_s=self.live.time_s, end_time_s=self.live.time_s)
                self.stop_info = info
                self.message = f"{STOP_REASON}; {ran}; {where}"
            else:
                self.status = ConsoleStatus.DONE
                self.message = f"every segment ran ({ran}); {where}"
            self.message += f"; STOP confirmed, pulses {list(st.pulse_us)} us"
            self.note("run", f"{self.status.value}: {self.message}")

    def _finish_failed(self, message: str) -> None:
        with self.lock:
            self.status = ConsoleStatus.FAILED
            self.message = message
            self.note("error", message)

    def _finish(
        self,
        sc: Scenario,
        result: Any,
        goal_error: list[float],
        stopped_at: float | None,
        end_time: float,
    ) -> None:
        from mobipulator.control.result import RunStatus

        with self.lock:
            self.result = result
            self.result_scenario = sc
            self.run_version += 1
            self.goal_error = goal_error
            summary = (
                f"the sheet ends {goal_error[0] * 1000:.2f} mm, "
                f"{math.degrees(goal_error[1]):.2f} deg from its goal"
            )
            if self.stop_event.is_set():
                self.status = ConsoleStatus.STOPPED
                info = dict(self.stop_info or {})
                info.update(stopped_at_s=stopped_at, end_time_s=end_time)
                self.stop_info = info
                self.message = f"{STOP_REASON}; {summary}"
            elif result is not None and result.status is RunStatus.EXACT:
                self.status = ConsoleStatus.DONE
                self.message = result.reason
            else:
                self.status = ConsoleStatus.FAILED
                self.message = result.reason if result is not None else summary
            self.note("run", f"{self.status.value}: {self.message}")
            told = self.observer.events if self.observer is not None else 0
            if result is not None:
                for e in result.events[told:]:  # those the observer did not log as they came
                    self.log.append(
                        {"time": None, "world_time": e.time, "kind": e.kind, "text": e.detail}
                    )
                del self.log[:-MAX_LOG]
            self.estimate_doc = estimate_view(result) if result is not None else None
            if result is not None:
                st = result.final
                self.show_state(end_time, st, np.zeros(4), None, sc)
                if self.plan_doc is None and result.plans:
                    self._show_executor_plan(sc, result)

    def _show_executor_plan(self, sc: Scenario, result: Any) -> None:
        """Draw the executor's first plan (it planned itself: Go without Plan)."""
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
        self.plan_doc = doc
        self.plan_version += 1

    # -- stopping -----------------------------------------------------------------------------

    def stop(self, client: str | None) -> None:
        """Stop what runs (from any client)."""
        with self.lock:
            if self.status not in (ConsoleStatus.RUNNING, ConsoleStatus.PLANNING):
                return
            self._request_stop(f"Stop from {client or 'a client'}")

    def _request_stop(self, why: str) -> None:
        world = None
        with self.lock:
            self.stop_info = {
                "why": why,
                "requested_at_s": self.live.time_s,
                "requested_wall": time.time(),
            }
            self.stop_event.set()
            was_running = self.status is ConsoleStatus.RUNNING
            self.status = ConsoleStatus.STOPPING
            self.message = f"stopping: {why}"
            self._bump()
            world = self.config.robot if was_running else None
        if world is not None:
            # STOP goes out from a thread of its own: at once, whoever asked (an HTTP handler,
            # the event loop when a page closed) and whatever lock the caller holds.
            threading.Thread(
                target=world.stop_now, args=(self,), name="console-stop", daemon=True
            ).start()

    def shutdown(self, timeout_s: float = 10.0) -> str | None:
        """Stop whatever runs and wait for it (the server is going down); how it ended (the
        status and message), or None when nothing ran."""
        with self.lock:
            busy = self.status in BUSY
        if busy:
            self._request_stop("the console is shutting down")
        w = self.worker
        if w is not None:
            w.join(timeout_s)
        with self.lock:
            if busy:  # (the server's shutdown and the command's both call this: keep the first)
                self.ended_at_shutdown = f"{self.status.value}: {self.message}"
            return self.ended_at_shutdown
