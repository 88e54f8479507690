"""Write the example plans in plans/ from the generators.

Run: .venv/bin/python examples/make_plans.py   (tests/test_examples.py checks they are current)
"""

from __future__ import annotations

import sys
from pathlib import Path

from mobipulator.maneuvers import centre, parallel_park, sheet_parallel_park, sweep
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.schedule import Plan, Segment, save_plan

ROOT = Path(__file__).resolve().parent.parent


def example_plans() -> dict[str, Plan]:
    r = DEFAULT_ROBOT
    return {
        "parallel-park": Plan(
            r,
            parallel_park(r, w=2.0, T=1.0, d=-0.03),
            {"description": "robot parallel park: sideways shift, sheet still"},
        ),
        "sweep": Plan(
            r, sweep(r, w=2.0, T1=1.0, d=0.0), {"description": "sweep: re-align robot and sheet"}
        ),
        "sheet-parallel-park": Plan(
            r,
            sheet_parallel_park(r, w=2.0, psi=0.15, s=0.03),
            {"description": "sheet parallel park, robot still"},
        ),
        "carry-and-turn": Plan(
            r,
            (
                Segment([0.0, 0.0, 3.0, 3.0], 2.0, "carry"),
                Segment([0.0, 0.0, 1.0, 3.0], 1.5, "carry and turn left"),
                *centre(r, 0.01, 2.0),
                Segment([0.0, 0.0, 3.0, 3.0], 1.0, "carry"),
            ),
            {"description": "carry the sheet forward and turn"},
        ),
    }


def main() -> int:
    for name, plan in example_plans().items():
        save_plan(plan, ROOT / "plans" / f"{name}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
