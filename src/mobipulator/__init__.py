"""mobipulator: model, plan, simulate, see and drive a robot that moves a sheet of paper."""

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
