"""`mobipulator/SheetToGoal-v0`: Gymnasium's checker passes; resets are reproducible; the
observation, the reward and the ends of an episode are what docs/gym.md says; the baseline
agents reach the goal; the benchmark script runs at a tiny size."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mobipulator.gym
from mobipulator import geometry, se2
from mobipulator.errors import InvalidValueError
from mobipulator.gym.agents import PlannerAgent, evaluate, state_from_observation
from mobipulator.gym.env import desk_sheet
from mobipulator.scenario import default_scenario

ENV = mobipulator.gym.ENV_ID
ROOT = Path(__file__).resolve().parents[2]


def make(**kwargs):  # type: ignore[no-untyped-def]
    return gymnasium.make(ENV, **kwargs)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("physics", ["ideal", "friction"])
def test_gymnasium_check_env_passes(physics: str) -> None:
    env = make(physics=physics, categories=("edge",))
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space.shape == (4,) and env.observation_space.shape == (12,)
    limit = default_scenario().robot.max_wheel_speed
    np.testing.assert_allclose(env.action_space.high, limit, rtol=1e-6)


def test_reset_with_a_seed_draws_the_same_task_and_world() -> None:
    sc = default_scenario()
    noisy = dataclasses.replace(sc, physics=dataclasses.replace(sc.physics, slip_noise=0.05))
    runs = []
    for _ in range(2):
        env = make(physics="friction", scenario=noisy)
        obs, _ = env.reset(seed=7)
        seq = [obs]
        for _ in range(20):
            seq.append(env.step(np.array([0, 0, 2, 2], np.float32))[0])
        runs.append(np.array(seq))
    np.testing.assert_array_equal(runs[0], runs[1])
    other = make(physics="friction", scenario=noisy)
    other.reset(seed=8)
    moved = [other.step(np.array([0, 0, 2, 2], np.float32))[0] for _ in range(20)]
    assert not np.array_equal(np.array(moved), runs[0][1:])  # another seed, other slip noise
    drawn = make(categories=("open", "edge"))
    names = {drawn.reset(seed=s)[1]["task"] for s in (1, 1, 2, 3)}
    again = drawn.reset(seed=1)[1]["task"]
    assert again in names and len(names) == 3


def test_the_observation_is_the_poses_in_the_goals_frame_and_the_wheels_surfaces() -> None:
    env = make(physics="friction", scenario=default_scenario())
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs = env.step(rng.uniform(-1, 1, 4).astype(np.float32))[0]
    state = env.unwrapped.state()
    goal = np.asarray(default_scenario().sheet_goal, float)
    for T, part in ((state.T_desk_robot, obs[0:4]), (state.T_desk_sheet, obs[4:8])):
        rel = se2.relative(goal, T)
        np.testing.assert_allclose(
            part, [rel[0], rel[1], math.cos(rel[2]), math.sin(rel[2])], atol=1e-6
        )
    wheels = se2.apply(state.T_sheet_robot, default_scenario().robot.wheel_positions())
    inside = geometry.inside_box(wheels, default_scenario().world.sheet_half_extent) > 0
    np.testing.assert_array_equal(obs[8:], inside.astype(np.float32))
    assert list(obs[8:]) == [1, 1, 0, 0]  # hands on the sheet, feet on the desk
    back = state_from_observation(obs, goal)
    np.testing.assert_allclose(back.T_desk_sheet, state.T_desk_sheet, atol=1e-5)


def test_the_steps_scalar_sheet_pose_is_the_states() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        T = rng.uniform([-2, -2, -10], [2, 2, 10])
        S = rng.uniform([-0.3, -0.3, -10], [0.3, 0.3, 10])
        np.testing.assert_allclose(
            desk_sheet(list(T), list(S)), se2.compose(T, se2.inverse(S)), atol=1e-12
        )
    env = make(physics="friction", scenario=default_scenario())
    env.reset(seed=3)
    goal = np.asarray(default_scenario().sheet_goal, float)
    for _ in range(20):
        info = env.step(rng.uniform(-2, 2, 4).astype(np.float32))[4]
        P = env.unwrapped.state().T_desk_sheet
        assert info["goal_error_m"] == pytest.approx(math.hypot(*(P[:2] - goal[:2])), abs=1e-12)
        angle = abs(math.remainder(P[2] - goal[2], math.tau))
        assert info["goal_error_rad"] == pytest.approx(angle, abs=1e-12)


def test_the_return_is_the_documented_reward_and_the_goal_ends_the_episode() -> None:
    env = make(physics="ideal", scenario=default_scenario())
    agent = PlannerAgent("search")
    obs, info = env.reset(seed=0)
    d0 = info["goal_error_m"] + 0.1 * info["goal_error_rad"]
    assert agent.begin(env)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(agent.act(obs, info["time_s"]))
        total += reward
        steps += 1
        if terminated or truncated:
            break
    assert terminated and not truncated and info["reached"] and info["violation"] is None
    tp, ta = default_scenario().tolerance
    assert info["goal_error_m"] <= tp and info["goal_error_rad"] <= ta
    d_end = info["goal_error_m"] + 0.1 * info["goal_error_rad"]
    # Progress telescopes: 100 per metre of the sheet's distance gained, plus the bonus of 10.
    assert total == pytest.approx(100.0 * (d0 - d_end) + 10.0, abs=1e-9)
    assert steps * 0.05 == pytest.approx(info["time_s"])


def test_a_violation_terminates_with_the_penalty_and_the_time_limit_truncates() -> None:
    env = make(physics="ideal", scenario=default_scenario())
    env.reset(seed=0)
    rewards = []
    for _ in range(2000):  # the feet drive the robot (and the sheet) off the desk's edge
        _, r, terminated, truncated, info = env.step(np.array([4.5, 4.5, 4.5, 4.5], np.float32))
        rewards.append(r)
        if terminated or truncated:
            break
    assert terminated and info["violation"] is not None and not info["reached"]
    assert rewards[-1] < -9.0  # -10 and a few millimetres of progress
    short = make(physics="ideal", scenario=default_scenario(), max_time_s=0.5)
    short.reset(seed=0)
    ends = [short.step(np.zeros(4, np.float32))[2:4] for _ in range(10)]
    assert ends[-1] == (False, True) and all(e == (False, False) for e in ends[:-1])


def test_actions_are_clipped_to_the_wheel_limit_and_nan_is_refused() -> None:
    a, b = make(scenario=default_scenario()), make(scenario=default_scenario())
    a.reset(seed=0)
    b.reset(seed=0)
    fast = a.step(np.array([0, 0, 40, 40], np.float32))[0]
    limit = b.step(np.array([0, 0, 4.5, 4.5], np.float32))[0]
    np.testing.assert_array_equal(fast, limit)
    with pytest.raises(InvalidValueError, match="action"):
        a.step(np.array([0, np.nan, 0, 0], np.float32))
    with pytest.raises(InvalidValueError, match="physics"):
        make(physics="mujoco")


def test_the_baseline_agents_reach_the_goal() -> None:
    search = evaluate(make(physics="ideal"), PlannerAgent("search"), [0, 1])
    assert search.successes == 2 and search.violations == 0 and search.success_rate == 1.0
    assert all(r > 10 for r in search.returns)  # the bonus and some progress
    # Under slip, the plan without the shortcut pass (robot and sheet moved apart) holds.
    plain = PlannerAgent("search", label="plain", shortcut_checks=0)
    held = evaluate(make(physics="friction"), plain, [0, 1])
    assert held.successes == 2 and held.agent == "plain"
    seed = evaluate(make(physics="ideal", scenario=default_scenario()), PlannerAgent("seed"), [0])
    assert seed.successes == 1 and seed.no_plan == 0
    with pytest.raises(InvalidValueError, match="planner"):
        PlannerAgent("rrt")


def test_the_benchmark_runs_at_a_tiny_size(capsys) -> None:
    path = ROOT / "benchmarks" / "gym_env.py"
    spec = importlib.util.spec_from_file_location("benchmark_gym_env", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    argv = ["--steps", "100", "--episodes", "1", "--seed-episodes", "0", "--repeats", "1"]
    assert module.main([*argv, "--before", str(ROOT / "src")]) == 0
    out = capsys.readouterr().out
    assert "| friction |" in out and "| search | ideal | 1 | 100 % |" in out
    assert "| friction, before |" in out and "| ideal, before |" in out
    assert "| search, no shortcut | friction | 1 | 100 % |" in out
