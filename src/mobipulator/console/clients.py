"""Who watches the console and who drives it.

Any number of clients watch (each page's live socket is counted); one, the *controller*, may
edit, plan and run. A client that asks while nobody holds control gets it; another can take it
over (the page asks first). When the controller's last page closes, control is free again and
the console is told (it stops a run under way: a page that is gone can no longer stop it).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from mobipulator.console.status import ConsoleConflict


class Clients:
    """The pages' clients and the one that holds control (module docstring).

    Args:
        lock: the console's lock (every change here holds it).
        changed: called (under the lock) after who watches or drives changed (the status's
            version moves).
        note: adds a line to the console's event log (kind, text).
        controller_left: called (under the lock) when the controller's last page closed.
    """

    def __init__(
        self,
        lock: threading.RLock,
        changed: Callable[[], None],
        note: Callable[[str, str], None],
        controller_left: Callable[[], None],
    ) -> None:
        self.lock = lock
        self.changed = changed
        self.note = note
        self.controller_left = controller_left
        self.controller: str | None = None
        #: Open live sockets per client id.
        self.sockets: dict[str, int] = {}

    def connect(self, client: str) -> None:
        """A page's live socket opened: it takes control when nobody holds it."""
        with self.lock:
            self.sockets[client] = self.sockets.get(client, 0) + 1
            if self.controller is None:
                self.controller = client
            self.changed()

    def disconnect(self, client: str) -> None:
        """A page's live socket closed: the controller's last page gone frees control."""
        with self.lock:
            n = self.sockets.get(client, 0) - 1
            if n > 0:
                self.sockets[client] = n
            else:
                self.sockets.pop(client, None)
                if self.controller == client:
                    self.controller = None
                    self.controller_left()
            self.changed()

    def take(self, client: str) -> None:
        """``client`` takes control (from whoever held it)."""
        with self.lock:
            if self.controller != client:
                previous = self.controller
                self.controller = client
                self.note(
                    "control", f"{client} took control" + (f" from {previous}" if previous else "")
                )
            self.changed()

    def release(self, client: str) -> None:
        """``client`` gives control up (nobody holds it then)."""
        with self.lock:
            if self.controller == client:
                self.controller = None
                self.changed()

    def require(self, client: str, what: str) -> None:
        """:class:`ConsoleConflict` unless ``client`` may ``what`` (it drives, or nobody does:
        then it takes control)."""
        with self.lock:
            if self.controller is None:
                self.controller = client  # nobody drives: the first to ask does
                self.changed()
            elif self.controller != client:
                raise ConsoleConflict(
                    f"cannot {what}: {self.controller} holds control (take control first)"
                )

    def count(self) -> int:
        """The open live sockets, all clients together."""
        with self.lock:
            return sum(self.sockets.values())
