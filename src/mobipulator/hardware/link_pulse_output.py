"""The calibration dialog's servo output over the serial link (``PulseOutput`` on a real board).

Kept apart from the driver, which streams plans: the dialog drives one wheel at a time with raw
pulses while a person watches, then confirms STOP (``driver.stop_and_confirm``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from mobipulator.hardware import protocol as p
from mobipulator.hardware.driver import stop_and_confirm
from mobipulator.hardware.link import Link


class LinkPulseOutput:
    """``PulseOutput`` for the calibration dialog: SET_PULSES, SET_STOP_PULSES, STOP on the link.

    Use inside ``link.keepalive()`` so that the board's watchdog does not stop the wheel while the
    person is watching it; ``check`` (the keepalive's) is called before every SET_PULSES.

    Attributes:
        driven: whether any SET_PULSES was sent.
        confirmed: the STATUS that confirmed the last ``stop``; None if a SET_PULSES came after
            it, or no ``stop`` was confirmed yet.
    """

    def __init__(self, link: Link, check: Callable[[], None] = lambda: None) -> None:
        self.link = link
        self.check = check
        self.driven = False
        self.confirmed: p.Status | None = None

    def set_pulses(self, pulse_us: Sequence[int]) -> None:
        self.check()
        if not self.driven:
            # A board that knows no stop pulses outputs nothing and refuses SET_PULSES: start it
            # at provisional ones (the middle of its band) until the dialog has found the real.
            hello = self.link.hello
            mid = (hello.stop_min_us + hello.stop_max_us) // 2 if hello else 1500
            self.link.ack(p.SetStopPulses((mid, mid, mid, mid)))
        self.driven = True
        self.confirmed = None
        self.link.ack(p.SetPulses(tuple(int(x) for x in pulse_us)))  # type: ignore[arg-type]

    def stop(self, stop_pulse_us: Sequence[int]) -> None:
        """Make ``stop_pulse_us`` the board's stop pulses (its STOP and watchdog use them), send
        STOP and confirm it by STATUS (``stop_and_confirm``).

        Raises:
            HardwareError: the board did not confirm.
        """
        self.confirmed = stop_and_confirm(self.link, [int(x) for x in stop_pulse_us])
