"""The one plain-text progress bar on stderr (no third-party dependency).

Animation renders count frames with :meth:`ProgressBar.update`; a robot run shows its fraction
with :meth:`ProgressBar.show`.
"""

from __future__ import annotations

import os
import sys
import time
from types import TracebackType
from typing import TextIO


class ProgressBar:
    """``label [#######.......]  45%  90/200 frames  1.2 s`` redrawn in place with ``\\r``.

    Redraws at most every ``interval`` seconds (and always at the end) so that a fast loop is not
    slowed by its own bar; when ``stream`` is not a terminal, only the final line is written, so
    that logs get one line instead of hundreds. Use it as a context manager or call
    :meth:`close`.
    """

    def __init__(
        self,
        total: int,
        label: str,
        *,
        unit: str = "frames",
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 30,
        interval: float = 0.1,
    ) -> None:
        self.total = max(int(total), 0)
        self.label = label
        self.unit = unit
        chosen = stream if stream is not None else sys.stderr
        # sys.stderr is None when the process started with it closed (``2>&-``).
        self.stream: TextIO = chosen if chosen is not None else open(os.devnull, "w")
        self.enabled = enabled and chosen is not None
        self.width = width
        self.interval = interval
        self.count = 0
        self._start = time.perf_counter()
        self._last_draw = -1.0
        self._closed = False
        self._shown = ""  # the last line drawn by show()
        try:
            self._live = bool(self.stream.isatty())
        except (OSError, ValueError, AttributeError):
            self._live = False

    def line(self) -> str:
        """The bar as it stands now."""
        frac = self.count / self.total if self.total else 1.0
        filled = round(frac * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        elapsed = time.perf_counter() - self._start
        return (
            f"{self.label} [{bar}] {frac * 100:3.0f}%  {self.count}/{self.total} {self.unit}  "
            f"{elapsed:.1f} s"
        )

    def show(self, fraction: float, detail: str) -> None:
        """Draw ``fraction`` (0..1) done with ``detail`` after the bar, in place (any stream)."""
        frac = min(max(float(fraction), 0.0), 1.0)
        filled = round(frac * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        line = f"{self.label} [{bar}] {frac * 100:3.0f}% {detail}"
        if self.enabled and line != self._shown:
            self._write("\r" + line)
            self._shown = line

    def update(self, n: int = 1) -> None:
        """Count ``n`` more items done."""
        self.count = min(self.count + n, self.total)
        if not (self.enabled and self._live):
            return
        now = time.perf_counter()
        if now - self._last_draw >= self.interval or self.count == self.total:
            self._last_draw = now
            self._write("\r" + self.line())

    def close(self) -> None:
        """Write the final state and end the line."""
        if self._closed:
            return
        self._closed = True
        if self._shown:  # a bar driven by show(): end its line
            if self.enabled:
                self._write("\n")
            return
        if self.enabled:
            self._write(("\r" if self._live else "") + self.line() + "\n")

    def _write(self, text: str) -> None:
        """Draw; a stream that cannot be written (closed, a full disk) turns the bar off."""
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError, AttributeError):
            self.enabled = False

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
