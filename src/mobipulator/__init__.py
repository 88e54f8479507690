"""mobipulator: model, plan, simulate, see and drive a robot that moves a sheet of paper.

Packages (docs/layout.md draws how they depend on each other and what one ``run`` does):

- :mod:`~mobipulator.planning`: the planners, their budgets and registry;
- :mod:`~mobipulator.sim`: the simulators behind the Physics interface;
- :mod:`~mobipulator.control`: the executor (open or closed loop), estimator, sensors;
- :mod:`~mobipulator.perception`: the overhead camera: tags, poses, the synthetic camera;
- :mod:`~mobipulator.hardware`: the real robot and the simulated Uno;
- :mod:`~mobipulator.campaign`: seeded Monte Carlo campaigns;
- :mod:`~mobipulator.viz`: plots, animation, replay pages;
- :mod:`~mobipulator.logs`: run logs as MCAP for Foxglove and Rerun, read back and converted;
- :mod:`~mobipulator.gym`: the Gymnasium environment and its baseline agents;
- :mod:`~mobipulator.console`: the browser console;
- :mod:`~mobipulator.cli`: the ``mobipulator`` command line.

Modules at the top: :mod:`.se2` (rigid motions), :mod:`.geometry` (rectangles, polygons),
:mod:`.robot` (dimensions), :mod:`.world` (desk, sheet, obstacles, margins), :mod:`.state`
(robot and shape poses), :mod:`.kinematics` (KINEMATICS.md), :mod:`.constraints` (signed
clearances), :mod:`.schedule` (the plan as data), :mod:`.scenario` (scenario files),
:mod:`.sensing` (the ``[sensing]`` table), :mod:`.physics` (the Physics interface, the physics
and friction-solver registries), :mod:`.maneuvers` (the seed paper's maneuvers),
:mod:`.registry` (the one registry type), :mod:`.errors` (the exceptions and the option
validator), :mod:`.inputs` (reading users' files), :mod:`.atomic` (outputs written whole),
:mod:`.progress` (the progress bar).
"""

from mobipulator.errors import (
    InvalidValueError,
    MobipulatorError,
    PlanFormatError,
    ScenarioError,
)

__version__ = "0.1.0"

__all__ = [
    "InvalidValueError",
    "MobipulatorError",
    "PlanFormatError",
    "ScenarioError",
    "__version__",
]
