"""Helpers of the viewer tests: paths, the browser rule, a scenario with an obstacle, the truth."""

from __future__ import annotations

import time
import tomllib
from pathlib import Path

import numpy as np

from mobipulator.scenario import Scenario, scenario_from_dict
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import SimResult, simulate
from support import CHROMIUM_ARGS, chromium_path, skip_or_fail

__all__ = ["CHROMIUM_ARGS", "chromium_path"]

ROOT = Path(__file__).resolve().parents[2]
PLANS = ROOT / "plans"


def require_tool(ok: bool, what: str) -> None:
    """Fail when CI is set and a tool the project installs is missing; skip otherwise."""
    if not ok:
        skip_or_fail(f"{what} not available (make system-deps / pip install -e '.[test]')")


def obstacle_scenario() -> Scenario:
    """The default task with a box in the way of the carry-and-turn plan's sheet."""
    data = tomllib.loads((ROOT / "scenarios" / "a4-carry.toml").read_text())
    data["obstacles"] = [
        {"name": "box", "polygon": [[0.40, 0.50], [0.46, 0.50], [0.46, 0.56], [0.40, 0.56]]}
    ]
    return scenario_from_dict(data, "obstacle-test")


def state_at(result: SimResult, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The simulator's own state at time ``t``: the plan cut at ``t``, simulated again.

    Independent of the viewers' interpolation; returns (T_desk_robot, T_sheet_robot,
    T_desk_sheet).
    """
    segs: list[Segment] = []
    left = t
    for s in result.plan.segments:
        if left <= 0:
            break
        d = min(s.duration, left)
        segs.append(Segment(s.wheel_speeds, d, s.label))
        left -= d
    plan = Plan(result.plan.robot, tuple(segs))
    r = simulate(result.scenario, plan, check_constraints=False)
    return r.final.T_desk_robot, r.final.T_sheet_robot, r.final.T_desk_sheet


class Page:
    """A loaded replay page with everything it logged and requested."""

    def __init__(self, browser, path, fake_clock=False):
        self.page = browser.new_page(viewport={"width": 1200, "height": 760})
        if fake_clock:  # the page's clock (performance.now, animation frames) moves on request
            self.page.clock.install()
        self.problems: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", self._console)
        self.page.on("pageerror", lambda e: self.problems.append(f"pageerror: {e}"))
        self.page.on("request", lambda q: self.requests.append(q.url))
        self.url = path.resolve().as_uri()
        self.page.goto(self.url)
        self.wait_until("!!(window.mobipulatorReplay && window.mobipulatorReplay.ready)")

    def _console(self, msg):
        if msg.type in ("error", "warning"):
            self.problems.append(f"{msg.type}: {msg.text}")

    def wait_until(self, expr, timeout=5.0):
        """Poll ``expr`` from here: the page's CSP forbids the eval that wait_for_function uses."""
        end = time.monotonic() + timeout
        while not self.page.evaluate(expr):
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {expr}")
            time.sleep(0.02)

    def js(self, expr, arg=None):
        return self.page.evaluate(expr, arg)

    def state(self):
        return self.js("window.mobipulatorReplay.state()")

    def close(self) -> None:
        self.page.close()
