"""The whole camera chain in the loop: frames rendered from the true state, tracked for real.

:class:`RenderedCamera` keeps the frame timing of :class:`~mobipulator.control.sensor.
SimulatedCamera` (the scenario's ``[sensing]`` rate, latency and dropout) but measures each frame
by rendering the desk, the sheet and the robot's top plate with the synthetic camera of
:mod:`mobipulator.perception.render` and running the real tracker
(:class:`mobipulator.perception.tracker.Tracker`) on the image. A pose the tracker refuses
(too few tags seen, the robot covering the sheet's tags) is missing from the measurement, as
it would be on the desk. The image noise comes from the camera's seeded generator; the
measurement's standard deviations are the ``[sensing]`` table's (the tracker's accuracy,
docs/camera.md, is of that order).

:func:`scenario_layout` and :func:`scenario_camera` build a layout (desk tags in the desk's
corners and edge middles, one tag on the robot's plate, one near each corner of the sheet, or,
for the ``[sensing] sheet`` looks ``plain``, ``text`` and ``drawing``, no sheet tags: the sheet
is then tracked by its outline) and an overhead camera 1 m above the desk's centre for any
scenario. An outline gives the sheet's heading only modulo a half turn: the tracker picks the
candidate nearest the executor's estimate (:meth:`RenderedCamera.set_sheet_prior`, which the
closed loop calls), or the previous frame's. Needs the ``camera`` extra (OpenCV).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from mobipulator.control.sensor import Measurement, SimulatedCamera
from mobipulator.physics import Physics
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.sensing import SensingConfig
from mobipulator.state import State

#: Tag ids of the generated layout: desk 0.., robot 10, sheet 20...
DESK_IDS = (0, 1, 2, 3, 4, 5)
ROBOT_ID = 10
SHEET_IDS = (20, 21, 22, 23)


def scenario_layout(scenario: Scenario, family: str = "tag36h11", sheet: str = "tags") -> Any:
    """A camera layout for the scenario's desk, robot and sheet (see the module docstring);
    ``sheet`` is one of :data:`mobipulator.sensing.SHEET_LOOKS` (not ``"tags"``: no sheet
    tags)."""
    from mobipulator.perception.layout import Layout, SceneSize, TagSpec

    W, D = (float(v) for v in scenario.world.desk_size)
    s = 0.05
    inset = 0.035
    desk_centres = [
        (inset, inset),
        (W - inset, inset),
        (W - inset, D - inset),
        (inset, D - inset),
        (W / 2, inset),
        (W / 2, D - inset),
    ]
    desk = tuple(
        TagSpec(i, np.array(c, dtype=float), s) for i, c in zip(DESK_IDS, desk_centres, strict=True)
    )
    robot = scenario.robot
    plate = 2.0 * np.abs(robot.footprint()[0])
    robot_tag = TagSpec(ROBOT_ID, np.zeros(2), min(0.04, 0.8 * float(plate.min())), height=0.05)
    hx, hy = (0.5 * float(v) for v in scenario.world.sheet_size)
    st = min(0.035, 0.25 * min(hx, hy))
    m = 0.6 * st + 0.01
    sheet_tags = tuple(
        TagSpec(i, np.array(c, dtype=float), st)
        for i, c in zip(
            SHEET_IDS,
            [(hx - m, hy - m), (-hx + m, hy - m), (-hx + m, -hy + m), (hx - m, -hy + m)],
            strict=True,
        )
    )
    scene = SceneSize(
        desk_size=np.array([W, D]),
        sheet_size=np.asarray(scenario.world.sheet_size, dtype=float),
        robot_size=plate,
    )
    return Layout(family, desk, robot_tag, sheet_tags if sheet == "tags" else (), None, scene)


def scenario_camera(
    scenario: Scenario, size: tuple[int, int] = (1280, 960), height: float = 1.0
) -> Any:
    """An ideal overhead camera ``height`` [m] above the desk's centre that sees the whole desk."""
    from mobipulator.perception.camera import overhead_camera
    from mobipulator.perception.layout import CameraIntrinsics

    W, D = (float(v) for v in scenario.world.desk_size)
    # The desk (plus 10 %) fills the image along its tighter axis.
    focal = min(size[0] / (1.1 * W), size[1] / (1.1 * D)) * height
    intr = CameraIntrinsics.ideal(size, focal)
    return overhead_camera(intr, (W / 2, D / 2), height)


class RenderedCamera(SimulatedCamera):
    """Frames rendered from the world's true state and tracked by the real tracker.

    Args:
        physics: the world.
        config: the ``[sensing]`` table (timing; the standard deviations reported).
        layout, camera: the tags and the camera (:func:`scenario_layout`,
            :func:`scenario_camera`); the layout is given the camera's intrinsics.
        render_options: :class:`mobipulator.perception.render.RenderOptions` (default blur and
            noise, and the print of ``config.sheet``).
        blackout: as for :class:`SimulatedCamera`.
    """

    def __init__(
        self,
        physics: Physics,
        config: SensingConfig,
        layout: Any,
        camera: Any,
        render_options: Any = None,
        blackout: tuple[float, float] | None = None,
    ) -> None:
        from mobipulator.perception.render import RenderOptions, SyntheticCamera
        from mobipulator.perception.tracker import Tracker

        super().__init__(physics, config, blackout)
        layout = layout.with_camera(camera.intrinsics)
        if render_options is None:
            printed = {"text": "text", "drawing": "drawing"}.get(config.sheet, "none")
            render_options = RenderOptions(sheet_print=printed, texture_seed=config.seed)
        self.renderer = SyntheticCamera(layout, camera, render_options)
        self.tracker = Tracker(layout)
        self.refusals: list[str] = []
        #: Called with (world time [s], the rendered image) of every frame (a log's images).
        self.on_frame: Callable[[float, Any], None] | None = None
        #: Called with each tracked frame (a :class:`~mobipulator.perception.tracker.
        #: TrackedFrame`: image, fitted camera pose, the ``[sensing]`` latency), as the robot's
        #: camera feed's hook of the same name (a live view: the console's).
        self.on_tracked: Callable[[Any], None] | None = None

    def set_sheet_prior(self, source: Callable[[], FloatArray | None]) -> None:
        """Where the sheet probably is, asked before each frame's outline fit (the closed
        loop's estimate): it picks the outline's symmetric candidate."""
        self.tracker.prior_source = source

    def measure(self, now: float, state: State, noise: FloatArray) -> Measurement | None:
        image = self.renderer.render(state, self.rng)
        if self.on_frame is not None:
            self.on_frame(now, image)
        result = self.tracker.track(image, time=now)
        if result.reason:
            self.refusals.append(result.reason)
        if self.on_tracked is not None:
            from mobipulator.perception.tracker import TrackedFrame

            frame = TrackedFrame(now, image, result, self.tracker.layout, self.config.latency_s)
            self.on_tracked(frame)
        if result.robot is None and result.sheet is None:
            return None
        cfg = self.config
        return Measurement(
            time=now,
            robot=None if result.robot is None else np.asarray(result.robot, dtype=float),
            sheet=None if result.sheet is None else np.asarray(result.sheet, dtype=float),
            position_std_m=max(cfg.position_noise_m, 1e-4),
            angle_std_rad=max(cfg.angle_noise_rad, 1e-3),
        )


def rendered_camera(scenario: Scenario, physics: Physics) -> RenderedCamera:
    """The ``render`` sensor of :data:`~mobipulator.control.sensor.SENSORS`: the scenario's
    desk, robot and sheet rendered by an ideal overhead camera and tracked."""
    return RenderedCamera(
        physics,
        scenario.sensing,
        scenario_layout(scenario, sheet=scenario.sensing.sheet),
        scenario_camera(scenario),
    )
