"""The Gymnasium side of issue 21: making the envs without importing dhp_torch, agent.evaluate(env)."""

from __future__ import annotations

import copy
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import dhp_torch.envs as envs
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.delays import ConstantDelay, HistoryBuffer
from tests.helpers import known_answer_plant

KEYS = ("settling_time", "steady_state_error_pct", "cost")


def test_make_in_a_fresh_interpreter_without_importing_dhp_torch():
    """Gymnasium's "module:id" form imports dhp_torch.envs, which registers every id (idempotently)."""
    ids = sorted(envs.ENV_IDS)
    code = f"""
import sys, gymnasium
assert "dhp_torch" not in sys.modules
for env_id in {ids!r}:
    env = gymnasium.make("dhp_torch.envs:" + env_id, obs="current")
    obs, info = env.reset(seed=0)
    assert env.spec.id == env_id and obs.shape == (2 * env.unwrapped.plant.n,), env_id
env = gymnasium.make("dhp_torch/Example1-v0")  # registered now: the bare id works too
print(env.unwrapped.plant.name, env.observation_space.shape)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["example1", "(6,)"]  # window of b = 2: (2 + 1)·n


@pytest.fixture
def agent(tiny_agent):
    """The session's tiny DHP run on Example 1 at τ = 2 (Ad ≠ 0, F(k) = cos k, γ² = 0.1)."""
    return tiny_agent


@pytest.mark.parametrize("obs", ["current", "window"])
def test_evaluate_on_the_env_equals_the_evaluation_on_the_plant(agent, obs):
    """From φ = x0 the env's episode is the simulator's closed loop: the same t_s, e_ss and J of eq. (2),
    the env's return is −J, and the agent kept x(k−2) itself (the env hands it x(k) only)."""
    plant_metrics, plant_traj = agent.evaluate()
    env = gym.make("dhp_torch/Example1-v0", obs=obs, delay=2)
    metrics, traj = agent.evaluate(env)
    for key in KEYS:
        assert metrics[key] == pytest.approx(plant_metrics[key], rel=1e-9, abs=1e-12), key
    assert plant_metrics["cost"] > 0 and plant_metrics["settling_time"] is not None
    assert metrics["evaluated_on"] == "env" and metrics["env"] == "dhp_torch/Example1-v0"
    assert metrics["env_return"] == pytest.approx(-metrics["cost"], rel=1e-9)
    assert metrics["steps"] == agent.plant.horizon and metrics["truncated"] and not metrics["diverged"]
    np.testing.assert_allclose(traj.x_del.numpy(), plant_traj.x_del.numpy(), rtol=0, atol=1e-12)


def test_a_time_varying_delay_is_followed_step_by_step(agent):
    """Evaluated under a random schedule τ(k) ∈ {1, 2}, the agent reads x(k−τ(k)) at the env's k."""
    from dhp_torch.dynamics.delays import RandomDelay

    schedule = RandomDelay(1, 2, seed=3)
    assert len(set(schedule.sequence(agent.plant.horizon).tolist())) == 2
    want, _ = agent.evaluate(delay=schedule)
    shifted = copy.copy(agent)
    shifted.eval_delay = schedule
    metrics, _ = shifted.evaluate(gym.make("dhp_torch/Example1-v0", obs="current", delay=schedule))
    for key in KEYS:
        assert metrics[key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
    assert metrics["delay"] == schedule.label()


class StateOnlyEnv(gym.Env):
    """A foreign env of Example 1's nominal linear part at τ = 2: float64 observation x(k), no info.

    It keeps its own history (numpy, zero before k = 0 unlike the paper's φ = x0) so the test can
    tell whether the agent really fills its history with x(0)."""

    def __init__(self, plant, tau: int, before: float = 1.0, scale: float = 1.0) -> None:
        A, Ad, B = (M.numpy() for M in plant.nominal_linear())
        A = scale * A
        self.A, self.Ad, self.B, self.tau, self.before = A, Ad, B, tau, before
        self.x0 = plant.x0.numpy()
        n, m = B.shape
        self.observation_space = gym.spaces.Box(-1e6, 1e6, (n,), np.float64)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (m,), np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.xs = [self.x0 * self.before] * self.tau + [self.x0.copy()]
        return self.xs[-1].copy(), {}

    def step(self, action):
        x, x_del = self.xs[-1], self.xs[-1 - self.tau]
        self.xs.append(self.A @ x + self.Ad @ x_del + self.B @ np.asarray(action))
        return self.xs[-1].copy(), -1.0, False, False, {}


def test_evaluate_on_a_foreign_env_keeps_the_history_from_x0(agent):
    """On an env that reveals only x(k) the metrics equal the simulator's on the same linear plant with
    φ(s) = x(0), and differ when the env's own past was not x(0): the agent assumed it was."""
    from dhp_torch.dynamics.simulate import simulate

    plant = agent.plant
    nominal = known_answer_plant(horizon=plant.horizon)  # Example 1's A, Ad, B, x0, Q, R, γ²; F = 0, f = 0
    want = simulate(nominal, agent.controller, ConstantDelay(2)).metrics(nominal)
    metrics, _ = agent.evaluate(StateOnlyEnv(plant, 2), horizon=plant.horizon)
    for key in KEYS:
        assert metrics[key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
    assert metrics["env_return"] == -plant.horizon and metrics["env"] == "StateOnlyEnv"
    other, _ = agent.evaluate(StateOnlyEnv(plant, 2, before=0.0))
    assert other["cost"] != pytest.approx(want["cost"], rel=1e-6)  # the env's past was 0, not x(0)


def test_a_diverging_episode_stops_and_says_so(agent):
    """A = 5·A_nominal: the state leaves the simulator's divergence limit; the episode stops there."""
    metrics, traj = agent.evaluate(StateOnlyEnv(agent.plant, 2, scale=5.0))
    assert metrics["diverged"] and metrics["cost"] is None and metrics["settling_time"] is None
    assert metrics["steps"] < agent.plant.horizon and float(traj.x[0, -1].abs().max()) > 1e6


def test_an_ensemble_runs_one_episode_per_member(tiny_pair):
    """Two members: each member's episode is its own plant evaluation; the summary is theirs."""
    pair = tiny_pair
    want, _ = pair.evaluate()
    metrics, _ = pair.evaluate(gym.make("dhp_torch/Example1-v0", obs="current", delay=2))
    assert metrics["evaluated_on"] == "env" and len(metrics["members"]) == 2
    for got, member in zip(metrics["members"], want["members"], strict=True):
        assert got["seed"] == member["seed"]
        assert got["cost"] == pytest.approx(member["cost"], rel=1e-9)
        assert got["env_return"] == pytest.approx(-member["cost"], rel=1e-9)
    assert metrics["cost"] == pytest.approx(want["cost"], rel=1e-9)


def test_history_controller_reads_x_of_k_minus_tau_from_its_own_buffer():
    """u(k) = x(k−τ(k)) through the adapter: the x(0) repeated before the history fills, then the past."""
    from dhp_torch.algorithms.base import Controller

    class Echo(Controller):
        name, history_len = "echo", 0

        def __call__(self, k, x_del, window):
            return x_del[:, :1]

    adapter = envs.HistoryController(Echo(), ConstantDelay(2), 1)
    adapter.reset(torch.tensor([5.0], dtype=torch.float64))
    seen = []
    for k in range(4):
        seen.append(float(adapter.act()[0]))
        adapter.observe(torch.tensor([float(k)], dtype=torch.float64))
    assert seen == [5.0, 5.0, 5.0, 0.0]  # x(−2), x(−1) stand as x(0) = 5; x(1) = 0 is read at k = 3
    assert isinstance(adapter.buffer, HistoryBuffer) and adapter.buffer.size == 3


class _WideEnv(gym.Env):
    """An env whose observation is 3 numbers: not x(k) of Example 1 (n = 2)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float64)

    def reset(self, *, seed=None, options=None):
        return np.zeros(3), {}

    def step(self, action):
        return np.zeros(3), 0.0, False, False, {}


def test_a_wrong_env_is_named(agent):
    with pytest.raises(ConfigError, match=r"'env'.*observation has shape"):
        agent.evaluate(_WideEnv())
    with pytest.raises(TypeError, match="seed"):
        agent.evaluate(seed=3)  # an env's option without an env
