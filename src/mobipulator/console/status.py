"""What the console is doing (the page's ``run-status``) and its refusal of a command now.

Shared by the console's parts (:mod:`.session` and the parts it coordinates), so that none of
them imports the coordinator.
"""

from __future__ import annotations

import enum
from typing import Any

from mobipulator.errors import MobipulatorError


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


#: Most events kept in the console's log.
MAX_LOG = 500

#: The statuses with a worker under way: no edit, plan or run starts.
BUSY = (ConsoleStatus.PLANNING, ConsoleStatus.RUNNING, ConsoleStatus.STOPPING)


class ConsoleConflict(MobipulatorError):
    """A command that cannot be done now: another client drives, or a plan or run is under way
    (HTTP 409)."""


#: The console (:class:`mobipulator.console.session.Console`) a part works for, typed loosely:
#: the console imports its parts, and an import back (even for the type) would be a cycle.
ConsoleRef = Any
