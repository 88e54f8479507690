"""Benchmark of the Gymnasium environment ``mobipulator/SheetToGoal-v0``: step rate and baselines.

Run: .venv/bin/python benchmarks/gym_env.py [--steps N] [--episodes N] [--seed-episodes N]
[--before OTHER/src]

Measures, in one run:
1. env steps per second (CPU time of this process) with the friction physics and with the
   ideal one, on the default scenario driven back and forth by a fixed cycle of wheel speeds
   (carry, sheet turn under the robot, pivot, null-space slide; reset when an episode ends),
   against the peer: the bare ``Physics.step`` of the same model on the same actions (the
   floor the environment's own work - constraints, reward, observation - adds to). Goal:
   >= 2,000 env steps/s with the friction physics. With ``--before``, the environment of
   another source tree too (in a child process, interleaved with the others), so its rate
   and ratio to the peer come from the same run;
2. the baseline agents (``mobipulator.gym.agents.PlannerAgent``: the search planner with the
   executor's options, the same without its shortcut pass, and the seed paper's policy, each
   followed with the executor's tracking law) over seeded episodes of drawn tasks, both
   physics: success rate, mean return, violations, episodes without a plan.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np

import mobipulator.gym  # noqa: F401  (registers the environment)
from mobipulator.gym import ENV_ID
from mobipulator.gym.agents import PlannerAgent, evaluate
from mobipulator.scenario import default_scenario
from mobipulator.sim import physics_for

#: (wheel speeds [rad/s], steps of 50 ms): forward and back, so the robot stays on its desk.
CYCLE = [
    ((0, 0, 2, 2), 10),
    ((0, 0, -2, -2), 10),
    ((1, 0, 0, 0), 10),
    ((-1, 0, 0, 0), 10),
    ((0, 0, 0, 2), 6),
    ((0, 0, 0, -2), 6),
    ((2, 2, 2, 2), 5),
    ((-2, -2, -2, -2), 5),
]


def actions(n: int) -> np.ndarray:
    seq = [np.array(w, np.float32) for w, k in CYCLE for _ in range(k)]
    return np.array([seq[i % len(seq)] for i in range(n)])


def env_rate(model: str, acts: np.ndarray) -> tuple[float, int]:
    """(env steps per CPU second, resets) over ``acts``."""
    env = gymnasium.make(ENV_ID, physics=model, scenario=default_scenario())
    env.reset(seed=0)
    resets = 0
    t0 = time.process_time()
    for a in acts:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
            resets += 1
    return len(acts) / (time.process_time() - t0), resets


def env_rate_of(src: Path, model: str, steps: int) -> float:
    """Env steps per CPU second of the environment in another source tree ``src`` (a child
    process running this script's ``--rate-only``: only its stepping loop is timed)."""
    env = dict(os.environ, PYTHONPATH=str(src))
    done = subprocess.run(
        [sys.executable, __file__, "--rate-only", model, "--steps", str(steps)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    return float(done.stdout.split()[-1])


def physics_rate(model: str, acts: np.ndarray, dt: float = 0.05) -> float:
    """Bare ``Physics.step`` per CPU second over ``acts`` (the peer)."""
    physics = physics_for(default_scenario(), model)
    t0 = time.process_time()
    for a in acts:
        physics.step(a.astype(float), dt)
    return len(acts) / (time.process_time() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000, help="steps per rate measurement")
    ap.add_argument("--episodes", type=int, default=20, help="search planner episodes")
    ap.add_argument("--seed-episodes", type=int, default=10, help="seed policy episodes")
    ap.add_argument("--repeats", type=int, default=3, help="rate measurements (median)")
    ap.add_argument(
        "--before", type=Path, default=None, help="another tree's src/: its env's rate too"
    )
    ap.add_argument("--rate-only", metavar="MODEL", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    acts = actions(args.steps)
    if args.rate_only is not None:  # the child of env_rate_of
        print(env_rate(args.rate_only, acts)[0])
        return 0
    print(
        "| model | env steps/s (CPU, median) | bare Physics.step/s (peer) | env / peer | resets |"
    )
    print("|---|---|---|---|---|")
    for model in ("friction", "ideal"):
        runs, bare_runs, before_runs = [], [], []
        for _ in range(args.repeats):  # interleaved: a change of load hits all alike
            runs.append(env_rate(model, acts))
            bare_runs.append(physics_rate(model, acts))
            if args.before is not None:
                before_runs.append(env_rate_of(args.before, model, args.steps))
        env = float(np.median([r for r, _ in runs]))
        bare = float(np.median(bare_runs))
        print(f"| {model} | {env:,.0f} | {bare:,.0f} | {env / bare:.2f} | {runs[0][1]} |")
        if before_runs:
            old = float(np.median(before_runs))
            print(f"| {model}, before | {old:,.0f} | {bare:,.0f} | {old / bare:.2f} | |")
    print()
    print(
        "| agent | physics | episodes | success | mean return | violations | no plan | "
        "steps | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    agents = (
        ("search", "search", {}, args.episodes),
        ("search, no shortcut", "search", {"shortcut_checks": 0}, args.episodes),
        ("seed", "seed", {}, args.seed_episodes),
    )
    for label, planner, options, n in agents:
        if n <= 0:
            continue
        for model in ("ideal", "friction"):
            env = gymnasium.make(ENV_ID, physics=model)
            t0 = time.process_time()
            agent = PlannerAgent(planner, label=label, **options)
            ev = evaluate(env, agent, list(range(n)))
            cpu = time.process_time() - t0
            print(
                f"| {label} | {model} | {ev.episodes} | {100 * ev.success_rate:.0f} % | "
                f"{ev.mean_return:.1f} | {ev.violations} | {ev.no_plan} | {ev.steps} | "
                f"{cpu:.1f} |"
            )
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
