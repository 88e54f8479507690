"""A world for the closed loop on the simulated Uno: the firmware's pulses move a simulated desk.

:class:`VirtualWorld` runs the real firmware in libsimavr behind a pseudo-terminal
(:class:`~mobipulator.hardware.simavr.PtyBridge`, paced to the wall clock), turns the four model
servos (:class:`~mobipulator.hardware.virtual_robot.ServoModels`) by the pulse widths the firmware
*outputs on its pins*, and drives a :class:`~mobipulator.physics.Physics` world (the ideal model by
default, or the friction model) with those wheel speeds, in the simulator's time, every
``world_step_s`` of it (5 ms). A
:class:`~mobipulator.control.sensor.SimulatedCamera` (the scenario's ``[sensing]`` table: rate,
latency, noise, dropout, a blackout) watches that world; its frames are stamped with the
monotonic time they were taken and handed to a
:class:`~mobipulator.hardware.robot_link.ClockedSensor`, as the tracker's thread does with a real
camera. So ``robot run-closed`` and ``robot run`` drive it exactly as they drive the robot: over
the serial port, in wall time; and the world's TRUE state is known to judge them.

Give the model servos other gains than the calibration says, and the world shows a servo
mismatch that an open-loop run does not correct.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import TracebackType

import numpy as np

from mobipulator.control.sensor import SimulatedCamera
from mobipulator.hardware.robot_link import ClockedSensor
from mobipulator.hardware.simavr import PtyBridge, SimulatedUno
from mobipulator.hardware.virtual_robot import ServoModels, ServoModelSettings
from mobipulator.physics import Physics
from mobipulator.scenario import Scenario
from mobipulator.sensing import SensingConfig
from mobipulator.sim import KinematicPhysics
from mobipulator.state import State


class VirtualWorld:
    """The simulated Uno, its model servos, a Physics world they drive, a camera watching it.

    Args:
        elf_path, library_path: the firmware ELF and the simulator harness library
            (``firmware.build``, ``firmware.build_simulator_library``).
        scenario: the world starts in its start state (robot, sheet).
        servos: the model servos (their gains and stop pulses are the truth; the calibration
            the host uses may differ).
        physics: the world (default the ideal model at the scenario's start).
        sensing: the camera (default the scenario's ``[sensing]``).
        blackout: (start, end) [s] of world time in which every frame is lost.
        hide_robot: the camera never finds the robot's tag (its frames show the sheet only).
        faults: (kind, seconds after the first motion) as ``PtyBridge.schedule_fault``.
        keep_edges: keep every pin edge in ``uno.edges`` (a test reads the pulse trains);
            otherwise they are dropped once the servo models have read them.
        world_step_s: [s] the world is stepped when this much simulated time has passed (with
            the wheel speeds of that moment: the servos change speed at most once a 20 ms servo
            frame); the friction model costs about 0.03 s of CPU per second at 5 ms.
        max_lag_s: the bridge's (``PtyBridge.max_lag_s``): a simulator starved of CPU runs
            slow, it never races to catch up (a real board's clock never outpaces the wall's).
    """

    def __init__(
        self,
        elf_path: Path | str,
        library_path: Path | str,
        scenario: Scenario,
        *,
        servos: ServoModelSettings | None = None,
        physics: Physics | None = None,
        sensing: SensingConfig | None = None,
        blackout: tuple[float, float] | None = None,
        hide_robot: bool = False,
        faults: tuple[tuple[str, float], ...] = (),
        keep_edges: bool = False,
        world_step_s: float = 0.005,
        max_lag_s: float | None = 0.02,
    ) -> None:
        start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
        self.world: Physics = physics or KinematicPhysics(scenario.robot, start)
        self.sensing = sensing or scenario.sensing
        self.camera = SimulatedCamera(self.world, self.sensing, blackout)
        self.feed = ClockedSensor(self.sensing.position_noise_m, self.sensing.angle_noise_rad)
        self.hide_robot = hide_robot
        self.uno = SimulatedUno(elf_path, library_path)
        self.bridge = PtyBridge(self.uno, max_lag_s=max_lag_s)
        # The simulated camera runs on the board's clock: so is its silence measured. (The Uno,
        # not self, in the closure: no reference cycle through the world.)
        uno = self.uno
        self.feed.stall_clock = lambda: uno.time_s
        for kind, after in faults:
            self.bridge.schedule_fault(kind, after)
        self.models = ServoModels(self.uno, servos or ServoModelSettings(), trim=not keep_edges)
        self.bridge.on_step = self._on_step
        self._lock = threading.Lock()
        self._last_s: float | None = None
        self.world_step_s = world_step_s
        #: Largest wheel speed magnitude [rad/s] seen on each wheel (a test's evidence).
        self.peak_speeds = np.zeros(4)
        self.error: BaseException | None = None

    @property
    def port(self) -> str:
        return self.bridge.port

    def truth(self) -> State:
        """The world's true state now."""
        with self._lock:
            return self.world.state

    def speeds(self) -> np.ndarray:
        """(4,) [rad/s] the model wheels' speeds now."""
        return np.array(self.models.speeds())

    def _on_step(self) -> None:
        try:
            self._advance()
        except BaseException as exc:  # reported through .error; the bridge keeps running
            if self.error is None:
                self.error = exc

    def _advance(self) -> None:
        self.models.update()
        now_s = self.uno.time_s
        if self._last_s is None or now_s < self._last_s:
            self._last_s = now_s
            return
        dt = now_s - self._last_s
        if dt < self.world_step_s:
            return
        w = self.speeds()
        self.peak_speeds = np.maximum(self.peak_speeds, np.abs(w))
        with self._lock:
            self.world.step(w, dt)
        self._last_s = now_s
        frames = self.camera.poll()
        if frames:
            wall = time.monotonic()
            world_now = self.world.time
            for m in frames:
                taken = wall - (world_now - m.time)
                robot = None if self.hide_robot else m.robot
                reason = f"robot tag not seen (t={m.time:.2f} s)" if self.hide_robot else None
                self.feed.push(taken, wall, robot, m.sheet, reason)

    def start(self) -> VirtualWorld:
        self.bridge.start()
        return self

    def close(self) -> None:
        """Stop the bridge, power the Uno off and drop the bridge's hook into this world.

        The hook (``bridge.on_step``, this world's bound method or a wrapper of it) is the one
        reference cycle of a world: left in place, a closed world with everything its Uno
        recorded (every UART byte, message and edge of the run) waits for the garbage collector's
        next full pass, and a long-lived process (a soak, a test session) piles them up.
        The feed keeps its clock, read off the powered-off Uno (it no longer moves): the feed
        lives on in the caller's objects (a run's tracker hooks, themselves in cycles), and the
        Uno's records must not live on with it.
        """
        self.bridge.stop()
        self.bridge.on_step = None
        self.uno.close()
        stopped_s = self.uno.time_s
        self.feed.stall_clock = lambda: stopped_s

    def __enter__(self) -> VirtualWorld:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
