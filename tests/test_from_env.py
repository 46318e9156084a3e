"""DHP.from_env: random-input data of a Gymnasium env whose observation is x(k), then train as from data."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from dhp_torch.api import DHP, HDP, load
from dhp_torch.config import ConfigError
from dhp_torch.data import collect_env, transitions
from dhp_torch.dynamics.builders import make_plant
from dhp_torch.envs import DelayedPlantEnv

TINY = {
    "model.iterations": 4,
    "trainer.i_max": 2,
    "trainer.states": 16,
    "trainer.rollout_steps": 16,
    "trainer.newton_steps": 2,
    "trainer.fit_iterations": 2,
    "trainer.eval_states": 4,
    "trainer.progress": False,
    "verify.histories": 4,
}


class StateOnly(gym.ObservationWrapper):
    """The env's ``current`` observation [x(k), x(k−τ(k))] cut to x(k): the delay is not observed."""

    def __init__(self, env: DelayedPlantEnv) -> None:
        super().__init__(env)
        self.n = env.plant.n
        low, high = env.observation_space.low[: self.n], env.observation_space.high[: self.n]
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation[: self.n]


def _env(tau: int = 2) -> StateOnly:
    return StateOnly(DelayedPlantEnv("example1", delay=tau, obs="current", initial="random"))


def test_collected_steps_are_the_plants_and_the_reward_is_minus_U():
    """Known answer, Example 1 with F = cos k, Ad ≠ 0, γ² > 0, τ = 2: each sample is the plant's step
    (observations are float32) and the env's reward beside it is −U(k) of eq. (2)."""
    rec = collect_env(_env(2), samples=300, seed=0, steps=12)
    assert rec.reward is not None and rec.n == 2 and rec.m == 1
    assert rec.episodes == 25 and (np.bincount(rec.episode) == 13).all()  # 12 steps: 13 rows each
    t = transitions(rec, 2)
    plant = make_plant("example1")
    k = torch.as_tensor(rec.k[t.rows])
    assert torch.allclose(plant.step(t.x, t.x_del, t.u, k), t.x_next, atol=1e-5, rtol=1e-5)
    U = plant.cost_terms(t.x, t.u, t.x_del).numpy()
    assert np.allclose(rec.reward[t.rows], -U, atol=1e-4, rtol=1e-4)
    assert np.isnan(rec.u[rec.k == 12]).all()  # an episode's last row has no input


def test_collection_is_seeded():
    a, b = (collect_env(_env(), samples=60, seed=s, steps=10) for s in (3, 3))
    c = collect_env(_env(), samples=60, seed=4, steps=10)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u, equal_nan=True)
    assert not np.array_equal(a.x, c.x)


def test_a_discrete_action_space_is_refused():
    class Discrete(gym.Env):
        action_space = gym.spaces.Discrete(2)
        observation_space = gym.spaces.Box(-1, 1, (1,))

    with pytest.raises(ConfigError, match=r"Box action space"):
        collect_env(Discrete(), samples=30)


@pytest.mark.parametrize("cls", [DHP, HDP])
def test_from_env_trains_verifies_and_reports_the_env_reward(tmp_path, cls):
    agent = cls.from_env(_env(2), delay=2, seed=0, samples=400, steps=20, x0=[1.0, -1.0], **TINY).learn()
    metrics, _ = agent.evaluate(unverified=True)
    assert metrics["evaluated_on"] == "model" and metrics["plant"] == "from_env"
    data = metrics["data"]
    assert data["transitions"] == 20 * (20 - 2) and data["dropped"] == 20 * 2
    assert data["env_reward_mean"] == pytest.approx(-data["cost_U_mean"], rel=1e-4)  # the same U
    assert metrics["model"]["samples"] == data["transitions"]
    assert metrics["training"]["verified"] is not None
    agent.save(tmp_path / "run")
    again = load(tmp_path / "run")  # no data file and no env: the model comes from the run folder
    assert again.plant.recording is None
    assert again.evaluate(unverified=True)[0]["cost"] == pytest.approx(metrics["cost"], rel=1e-12)


def test_from_env_estimates_the_delay():
    """Example 1's F(k) = cos k enters B + ΔB at full size and the model cannot see k: short episodes
    and the default identification iterations keep the true τ's score clear of its neighbours'."""
    estimate = {"_target_": "dhp_torch.dynamics.delays.EstimatedDelay", "max": 3}
    settings = {**TINY, "model.iterations": 50}
    agent = DHP.from_env(_env(2), delay=estimate, seed=0, samples=1000, steps=10, **settings)
    assert agent.delay.tau == 2 and agent.run_settings.data_metrics["delay_identifiable"] is True
    assert agent.cfg.delay.tau == 2 and len(agent.run_settings.data_model["delay_scores"]) == 4


def test_the_uncertainty_ensemble_trains_from_env_data():
    """algo.uncertainty=ensemble identifies its K members on the same recorded transitions."""
    agent = DHP.from_env(
        _env(2), delay=2, seed=0, samples=300, steps=15, uncertainty="ensemble", models=2, **TINY
    ).learn()
    metrics, _ = agent.evaluate(unverified=True)
    assert metrics["model"]["ensemble"]["models"] == 2 and metrics["model"]["samples"] == 20 * 13
    assert metrics["evaluated_on"] == "model" and metrics["cost"] is not None


def test_bad_data_on_the_command_line_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    from tests.test_bad_input import _main

    bad = tmp_path / "bad.csv"
    bad.write_text("episode,k,x1,u1\n0,0,1.0,0.1\n0,1,nan,0.2\n")
    args = ["plant=from_data", f"plant.data={bad}", f"hydra.run.dir={tmp_path}/r"]
    code, err, _ = _main("dhp_torch.train", args, monkeypatch, capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "plant.data" in err and str(bad) in err and "NaN or inf in the states" in err


class _OldGym:
    """An env of the old Gym API: reset → obs, step → (obs, reward, done, info)."""

    action_space = gym.spaces.Box(-1.0, 1.0, (1,))
    observation_space = gym.spaces.Box(-5.0, 5.0, (1,))

    def reset(self, seed=None):
        return np.zeros(1)

    def step(self, action):
        return np.ones(1), 0.0, False, {}


class _OldStep(_OldGym):
    """reset as Gymnasium's, step still of the old API."""

    def reset(self, seed=None, options=None):
        return np.zeros(1), {}


class _DictObservation(gym.Env):
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))
    observation_space = gym.spaces.Dict({"x": gym.spaces.Box(-1.0, 1.0, (1,))})


@pytest.mark.parametrize(
    ("env", "settings", "key", "match"),
    [
        ("example1", {}, "env", "expected a Gymnasium env"),
        (None, {}, "env", "expected a Gymnasium env"),
        (_DictObservation(), {}, "env", "needs a Box observation space"),
        (_OldGym(), {}, "env", r"reset\(\) must return \(observation, info\)"),
        (_OldStep(), {}, "env", r"step\(\) must return \(observation, reward, terminated"),
        (_env(), {"box": -1}, "box", "must be finite and > 0"),
        (_env(), {"box": [1.0, 2.0, 3.0]}, "box", "one half-width or 1 of them"),
    ],
)
def test_every_misuse_of_from_env_is_one_config_error(env, settings, key, match):
    with pytest.raises(ConfigError, match=match) as info:
        DHP.from_env(env, delay=2, samples=40, **settings)
    assert info.value.key == key and "\n" not in str(info.value)
