"""The console's coordinator: the scenario edited, its plan, the run, who drives, the live view.

One :class:`Console` serves every page and script. It is the only place that starts work, and
it starts at most one thing at a time (a plan or a run, in a worker thread, never on the web
server's event loop), so two pages can never start two runs. Everything it runs is the
library's: the scenario reader and the planners' checks for validity
(:mod:`mobipulator.console.document`), the planner registry
(:func:`mobipulator.planning.base.make_planner`), the exact simulator to draw a plan
(:func:`mobipulator.sim.simulate`), the executor (:mod:`mobipulator.control.executor`) over the
world of :func:`mobipulator.sim.physics_for` and the simulated camera, or over the robot link.

:class:`Console` coordinates; each part has one job and shares its lock:
:class:`~mobipulator.console.clients.Clients` (who watches, who drives),
:class:`~mobipulator.console.document.Document` (the scenario edited and its validity),
:class:`~mobipulator.console.planning.Planning` (the page's plan and its worker),
:class:`~mobipulator.console.runs.Runs` (a run in its world, its ending, its products) and
:class:`~mobipulator.console.live_view.LiveView` (the live state, the sockets' wake-ups). The
console keeps the status machine: the status, its message, the stop, the log.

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

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator.console.camera_view import CameraView
from mobipulator.console.clients import Clients
from mobipulator.console.document import Document, Validity, check, parse_edit
from mobipulator.console.live_view import LiveState, LiveView, pose_list
from mobipulator.console.planning import Planning
from mobipulator.console.runs import LiveObserver, Runs
from mobipulator.console.status import BUSY, MAX_LOG, ConsoleConflict, ConsoleStatus
from mobipulator.control.sensor import Measurement
from mobipulator.physics import StepSlip
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Default planning budget [s] when neither the console nor the scenario gives one.
DEFAULT_TIME_BUDGET = 5.0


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
        #: The scenario edited, where it came from, and its validity.
        self.document = Document(data, source)
        self.status = ConsoleStatus.IDLE
        self.message = ""
        #: The page's plan, and its worker.
        self.plans = Planning(self)
        #: The runs' workers and the last run's products.
        self.runs = Runs(self)
        self.goal_error: list[float] | None = None
        self.stop_event = threading.Event()
        self.stop_info: dict[str, Any] | None = None
        self.worker: threading.Thread | None = None
        #: Who watches and who drives.
        self.clients = Clients(self.lock, self._bump, self.note, self._controller_left)
        self.log: list[dict[str, Any]] = []
        self.ended_at_shutdown: str | None = None
        self.status_version = 0
        #: What the pages see live, and their sockets' wake-ups.
        self.view = LiveView(self.lock)
        if self.config.robot is not None:
            self.config.robot.attach_camera(self.camera.offer)
        self._reset_live()

    # -- reading ----------------------------------------------------------------------------

    @property
    def scenario(self) -> Scenario | None:
        return self.document.validity.scenario

    @property
    def data(self) -> dict[str, Any]:
        """The scenario table edited (:class:`Document`'s)."""
        return self.document.data

    @property
    def source(self) -> str:
        return self.document.source

    @property
    def validity(self) -> Validity:
        return self.document.validity

    @property
    def planning(self) -> Any:
        """The PlanningResult of the last Plan (:class:`Planning`'s), or None."""
        return self.plans.result

    @property
    def plan_doc(self) -> dict[str, Any] | None:
        """The page's plan as drawn (:func:`plan_view`), or None."""
        return self.plans.doc

    @property
    def plan_started(self) -> float | None:
        return self.plans.started

    @property
    def result(self) -> Any:
        """The RunResult of the last run (:class:`Runs`'s), or None."""
        return self.runs.result

    @property
    def run_log(self) -> str:
        """The last run's JSON-lines log."""
        return self.runs.run_log

    @property
    def plan_run_mcap(self) -> bytes | None:
        """An open-loop robot run's MCAP log, or None."""
        return self.runs.plan_run_mcap

    @property
    def drive_result(self) -> dict[str, Any] | None:
        return self.runs.drive_result

    @property
    def estimate_doc(self) -> dict[str, Any] | None:
        return self.runs.estimate_doc

    @property
    def live(self) -> LiveState:
        """The latest state of the world the page shows (:class:`LiveView`'s)."""
        return self.view.state

    @property
    def live_version(self) -> int:
        return self.view.version

    @property
    def watchers(self) -> set[Callable[[], None]]:
        return self.view.watchers

    @property
    def camera(self) -> CameraView:
        """The camera's latest frame (:class:`~mobipulator.console.camera_view.CameraView`)."""
        return self.view.camera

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
        state = self.document.start_state()
        if state is not None:
            self.show_state(0.0, state, np.zeros(4), None, self.scenario)

    def show_state(
        self,
        t: float,
        state: State,
        w: FloatArray,
        slip: StepSlip | None,
        sc: Scenario | None = None,
    ) -> None:
        """The world at world time ``t`` [s] (see :meth:`LiveView.show_state`), on the desk of
        ``sc`` (default the scenario edited)."""
        self.view.show_state(t, state, w, slip, sc or self.scenario)

    def desk_size(self) -> tuple[float, float] | None:
        """[m] the desk of the scenario (or of the table the reader refused), or None."""
        return self.document.desk_size()

    def wake(self) -> None:
        """Tell the sockets that the status or the live state changed (from any thread)."""
        self.view.wake()

    def live_dict(self) -> dict[str, Any]:
        """The live state message (``type`` "state")."""
        return self.view.to_dict()

    def status_dict(self, client: str | None) -> dict[str, Any]:
        """``GET /api/status``: everything a page shows but the live state and the plan."""
        with self.lock:
            data = self.data
            st = self.live.state
            goal = data.get("sheet", {}).get("goal")
            progress = self.plans.progress() if self.status is ConsoleStatus.PLANNING else None
            return {
                "type": "status",
                "version": self.status_version,
                "status": self.status.value,
                "message": self.message,
                "goal": goal,
                "robot_start": data.get("robot", {}).get("start"),
                "sheet_start": data.get("sheet", {}).get("start"),
                "sheet": None if st is None else pose_list(st.T_desk_sheet),
                "robot": None if st is None else pose_list(st.T_desk_robot),
                "goal_error": self.goal_error,
                "controller": client is not None and client == self.clients.controller,
                "controlled_by": self.clients.controller,
                "clients": self.clients.count(),
                **self.validity.to_dict(),
                "scene": self.document.scene(),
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
                    None if self.plans.cancelled is None else self.plans.cancelled.to_dict()
                ),
                "tube_m": self.executor_options().tube_position_m,
                "plan_version": self.plans.version,
                "has_plan": self.plan_doc is not None,
                "run_version": self.runs.version,
                "has_estimate": self.runs.estimate_doc is not None,
                "stop": self.stop_info,
                "drive": self.live.drive,
                "drive_result": self.runs.drive_result,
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
        return self.runs.replay_html()

    def run_log_mcap(self) -> bytes | None:
        """The last run as an MCAP log (mobipulator.logs.recorder.record_result), or None."""
        return self.runs.run_log_mcap()

    def scenario_text(self) -> str:
        with self.lock:
            return self.document.text()

    # -- control ------------------------------------------------------------------------------

    def connect(self, client: str) -> None:
        """A page's live socket opened: it takes control when nobody holds it."""
        self.clients.connect(client)

    def disconnect(self, client: str) -> None:
        """A page's live socket closed: the controller's last page gone frees control and stops
        a run under way."""
        self.clients.disconnect(client)

    def _controller_left(self) -> None:
        if self.status in (ConsoleStatus.RUNNING, ConsoleStatus.PLANNING):
            self.note("stop", "the controlling page closed: stopping the run")
            self._request_stop("the controlling page closed")

    def take_control(self, client: str) -> None:
        self.clients.take(client)

    def release_control(self, client: str) -> None:
        self.clients.release(client)

    def _require_control(self, client: str, what: str) -> None:
        self.clients.require(client, what)
        if self.status in BUSY:
            raise ConsoleConflict(f"cannot {what} while {self.status.value}")

    # -- editing ------------------------------------------------------------------------------

    def check_edit(self, edit: Any) -> Validity:
        """The validity the scenario would have with ``edit`` (nothing changes)."""
        changes = parse_edit(edit)
        with self.lock:
            data = self.document.with_edit(changes)
        return self.document.check(data)

    def edit(self, client: str, edit: Any) -> None:
        """Apply ``edit`` (see :func:`~mobipulator.console.document.parse_edit`); the plan, made
        for the scenario before, is dropped."""
        changes = parse_edit(edit)
        with self.lock:
            self._require_control(client, "edit the scenario")
            data = self.document.with_edit(changes)
        validity = self.document.check(data)
        with self.lock:
            if self.status in BUSY:
                raise ConsoleConflict(f"cannot edit the scenario while {self.status.value}")
            self.document.replace(data, validity)
            self._forget_plan()
            self._reset_live()
            self._bump()

    def load(self, client: str, data: Mapping[str, Any], source: str) -> None:
        """Replace the scenario by an uploaded one (already read by the scenario reader)."""
        validity = check(data, source)
        with self.lock:
            self._require_control(client, "load a scenario")
            self.document.replace(dict(data), validity, source)
            self._forget_plan()
            self._reset_live()
            self.note("scenario", f"loaded {source}")

    def _forget_plan(self) -> None:
        self.plans.forget()
        self.goal_error = None
        self.stop_info = None
        self.status = ConsoleStatus.IDLE
        self.message = "" if self.validity.ok else self.validity.reason

    # -- planning -----------------------------------------------------------------------------

    def start_plan(self, client: str) -> None:
        """Plan in a worker thread with the chosen planner and budget."""
        with self.lock:
            self._require_control(client, "plan")
            sc = self.document.require_valid("plan")
            self.stop_event.clear()
            self.status = ConsoleStatus.PLANNING
            self.message = ""
            self.plans.begin(self.time_budget())
            self.goal_error = None
            self.stop_info = None
            self._bump()
            self._start(self.plans.work, sc, self.planner_name(), self.plans.budget)

    def _start(self, target: Callable[..., None], *args: Any) -> None:
        self.worker = threading.Thread(target=target, args=args, name="console-worker", daemon=True)
        self.worker.start()

    def executor_options(self) -> Any:
        """The executor's options of a run: its defaults (those of `mobipulator run`), planning
        with the console's planner."""
        from mobipulator.control.executor import ExecutorOptions

        return ExecutorOptions(**{"planner_name": self.planner_name(), **self.config.executor})

    # -- running ------------------------------------------------------------------------------

    def start_run(self, client: str) -> None:
        """Go: run the plan (or, without one, let the executor plan) in the chosen world."""
        with self.lock:
            self._require_control(client, "start a run")
            sc = self.document.require_valid("start a run")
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
            self.runs.begin()
            self.live.estimate = None
            self.live.drive = None
            self._bump()
            self._start(self.runs.worker(), sc, plan)

    def live_observer(self, sc: Scenario, page_plan: bool) -> LiveObserver:
        """The executor's observer of the run that starts (:meth:`Runs.live_observer`)."""
        return self.runs.live_observer(sc, page_plan)

    def show_measurement(self, m: Measurement) -> None:
        self.view.show_measurement(m)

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
            # STOP is written from this thread (an HTTP handler, the event loop: a page's Stop
            # on its socket or its page closed), before the request returns; only its
            # confirmation, which waits for the link, has a thread of its own.
            world.stop_now(self)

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
