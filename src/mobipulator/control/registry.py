"""The registry of sensors: name -> factory ``(scenario, physics) -> Sensor``, imported when used.

Kept apart from :mod:`mobipulator.control.sensor` (numpy, the Physics interface, the simulated
camera) so that whatever only lists or checks the names (``mobipulator info``, the
``--camera`` choices) imports no sensor. :mod:`mobipulator.control.sensor` re-exports
:data:`SENSORS`; a new sensor is one module with its class and factory and one
``SENSORS.register`` call (docs/extending.md).
"""

from __future__ import annotations

from typing import Any

from mobipulator.registry import Registry

#: The sensors of a simulated run (``mobipulator run --camera NAME``).
SENSORS: Registry[Any] = Registry("sensor")
SENSORS.register(
    "sim",
    "mobipulator.control.sensor:simulated_camera",
    "true poses with the [sensing] table's noise, latency and dropout",
)
SENSORS.register(
    "render",
    "mobipulator.control.rendered_camera:rendered_camera",
    "frames rendered from the true state and tracked by the real tracker (the whole chain, "
    "slower), with the [sensing] table's rate, latency and dropout",
    requires=("cv2",),
    extra="camera",
)

__all__ = ["SENSORS"]
