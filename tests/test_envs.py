"""Gymnasium envs of the plants: the env checker, reward −U(k), agreement with the simulator, adapters."""

from __future__ import annotations

import importlib
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import dhp_torch.envs as envs
from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.dynamics.simulate import DIVERGENCE_LIMIT, simulate
from dhp_torch.envs import ControllerPolicy, DelayedPlantEnv, PolicyController, rollout
from tests.helpers import known_answer_plant, nan_nonlinearity

ACTION_BOX_WARNING = "For Box action spaces, we recommend using a symmetric and normalized space"


def _messages(caught) -> list[str]:
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("obs", ["window", "current"])
@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS))
def test_env_checker_passes_with_only_the_action_box_warning(env_id: str, obs: str) -> None:
    # The action box is u's own box on purpose (see DelayedPlantEnv's Notes); nothing else may warn.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(
            env_id, obs=obs, delay={"_target_": "dhp_torch.dynamics.delays.RandomDelay", "a": 1, "b": 3}
        )
        check_env(env.unwrapped)
    others = [m for m in _messages(caught) if ACTION_BOX_WARNING not in m]
    assert others == []
    assert any(ACTION_BOX_WARNING in m for m in _messages(caught))
    n = env.unwrapped.plant.n
    assert env.observation_space.shape == ((3 + 1) * n if obs == "window" else 2 * n,)


def test_reimport_registers_once_and_make_takes_any_plant_and_delay() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(envs)
    assert set(envs.ENV_IDS) <= set(gym.registry)
    env = gym.make("dhp_torch/Example2-v0", plant="example1", delay="tau3")
    assert env.unwrapped.plant.name == "example1" and env.unwrapped.delay.bound == 3
    assert env.observation_space.shape == (4 * 2,)
    plant_cfg = {
        "_target_": "dhp_torch.plants.DelayedLinearPlant",
        "A": [[0.5]],
        "Ad": [[0.1]],
        "B": [[1.0]],
        "x0": [1.0],
        "Q": [[1.0]],
        "R": [[1.0]],
        "gamma2": 0.1,
        "horizon": 7,
    }
    env = gym.make(
        "dhp_torch/Reactor-v0", plant=plant_cfg, delay={"_target_": "dhp_torch.dynamics.delays.ConstantDelay"}
    )
    assert env.observation_space.shape == (3,) and env.unwrapped.horizon == 7


def _stage_cost(plant, x: np.ndarray, u: np.ndarray, x_del: np.ndarray) -> float:
    """U(k) of eq. (2), written out here so that the env's reward is checked against numbers."""
    Q, R = plant.Q.numpy(), plant.R.numpy()
    return float(x @ Q @ x + u @ R @ u - plant.gamma2 * x_del @ x_del)


def test_reward_is_minus_the_stage_cost_with_the_delayed_state() -> None:
    env = DelayedPlantEnv("example2", RandomDelay(1, 4, seed=1), initial="random")
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=5)
    checked_delayed = 0
    for _ in range(30):
        u = rng.uniform(-1.5, 1.5, size=1).astype(np.float32)
        x, x_del = info["window"][0], info["x_del"]
        _, reward, terminated, truncated, info = env.step(u)
        assert reward == pytest.approx(-_stage_cost(env.plant, x, u.astype(np.float64), x_del), rel=1e-12)
        checked_delayed += not np.allclose(x, x_del)
        assert not (terminated or truncated)
    assert checked_delayed > 20  # x(k−τ) ≠ x(k): the γ² term is really tested


def test_actions_outside_the_box_are_clipped_before_they_act() -> None:
    env = DelayedPlantEnv("example1")
    _, info = env.reset()
    x, x_del = info["window"][0], info["x_del"]
    _, reward, *_, info = env.step(np.array([50.0], dtype=np.float32))
    assert info["u"].tolist() == [2.0]
    assert reward == pytest.approx(-_stage_cost(env.plant, x, np.array([2.0]), x_del), rel=1e-12)


def test_info_observation_and_window_layout() -> None:
    delay = RandomDelay(0, 3, seed=2)
    win = DelayedPlantEnv("example2", delay, obs="window", window=5, initial="random")
    cur = DelayedPlantEnv("example2", delay, obs="current", initial="random")
    assert win.observation_space.shape == (6 * 3,)
    obs_w, info_w = win.reset(seed=1)
    obs_c, info_c = cur.reset(seed=1)
    rng = np.random.default_rng(1)
    for k in range(25):
        for info in (info_w, info_c):
            assert info["k"] == k and info["tau"] == delay(k)
            assert np.array_equal(info["x_del"], info["window"][delay(k)])
        assert info_w["window"].shape == (6, 3)
        assert np.array_equal(obs_w, info_w["window"].reshape(-1).astype(np.float32))
        assert np.array_equal(
            obs_c, np.concatenate((info_c["window"][0], info_c["x_del"])).astype(np.float32)
        )
        assert obs_w.dtype == obs_c.dtype == np.float32
        u = rng.uniform(-1, 1, size=1).astype(np.float32)
        previous = info_w["window"]
        obs_w, _, _, _, info_w = win.step(u)
        obs_c, _, _, _, info_c = cur.step(u)
        assert np.array_equal(info_w["window"][1:], previous[:-1])  # the window shifts by one


def _assert_same_episode(env: DelayedPlantEnv, ep, traj) -> None:
    metrics = traj.metrics(env.plant)
    assert ep.truncated and not ep.terminated and len(ep.rewards) == env.horizon
    np.testing.assert_allclose(ep.x, traj.x[0].numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ep.u, traj.u[0].numpy(), rtol=0, atol=1e-12)
    assert ep.episode_return == pytest.approx(-metrics["cost"], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("delay", [ConstantDelay(2), RandomDelay(1, 5, seed=3)], ids=["tau2", "rand1_5"])
@pytest.mark.parametrize("plant", ["example1", "example2", "reactor"])
def test_lqr_episode_equals_the_simulator(plant: str, delay) -> None:
    env = DelayedPlantEnv(plant, delay)
    lqr = AugmentedLQR(env.plant, delay)
    traj = simulate(env.plant, lqr, delay)
    assert traj.u.abs().max() < env.plant.box_u.min()  # no clipping: the same law on both sides
    for _ in range(2):  # a second episode: k and the history restart on reset
        _assert_same_episode(env, rollout(env, lqr), traj)
    # Through the SB3-like adapter the controller reads the float32 observation: J to float32 precision.
    ep = rollout(env, ControllerPolicy(lqr, env))
    assert ep.episode_return == pytest.approx(-traj.metrics(env.plant)["cost"], rel=1e-5)


class _HalfCurrent(Controller):
    """u = −0.5·(x1(k) + x3(k−τ)): reads only x(k) and x(k−τ(k)), so it runs on obs='current'."""

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        return -0.5 * (window[:, 0, :1] + x_del[:, 2:3])


@pytest.mark.parametrize("obs", ["window", "current"])
def test_controller_policy_reads_x_del_from_the_observation(obs: str) -> None:
    delay = RandomDelay(1, 4, seed=0)
    env = DelayedPlantEnv("example2", delay, obs=obs)
    ctrl = _HalfCurrent()
    traj = simulate(env.plant, ctrl, delay)
    ep = rollout(env, ControllerPolicy(ctrl, env))
    assert not ep.terminated
    np.testing.assert_allclose(ep.x, traj.x[0].numpy(), rtol=0, atol=1e-5)  # float32 observations


def test_controller_policy_refuses_a_law_that_needs_more_history() -> None:
    delay = ConstantDelay(2)
    with pytest.raises(ValueError, match="past states"):
        env = DelayedPlantEnv("example2", delay, obs="current")
        ControllerPolicy(AugmentedLQR(env.plant, delay), env)
    env = DelayedPlantEnv("example2", delay, obs="window")
    with pytest.raises(ValueError, match="window ≥ 3"):
        ControllerPolicy(AugmentedLQR(env.plant, tau=3), env)


def test_truncation_at_the_horizon() -> None:
    env = DelayedPlantEnv(known_answer_plant(horizon=5), ConstantDelay(1))
    env.reset()
    flags = [env.step(np.zeros(1, dtype=np.float32))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, dtype=np.float32))


def test_termination_on_divergence_beyond_the_limit() -> None:
    plant = known_answer_plant(
        A=[[3.0, 0.0], [0.0, 3.0]], Ad=[[0.0, 0.0], [0.0, 0.0]], x0=[1.0, 1.0], horizon=100
    )
    env = DelayedPlantEnv(plant, ConstantDelay(0))
    traj = simulate(plant, _Zero(), ConstantDelay(0))
    first_out = int(np.argmax(np.isnan(traj.x[0].numpy()).any(-1)))  # the simulator NaNs it
    ep = rollout(env, _Zero())
    assert ep.terminated and not ep.truncated and bool(traj.diverged[0])
    assert 3**12 <= DIVERGENCE_LIMIT < 3**13
    assert len(ep.rewards) == first_out == 13
    assert np.all(np.isfinite(ep.rewards))
    env.reset()
    for _ in range(13):
        obs, *_ = env.step(np.zeros(1, dtype=np.float32))
    assert env.observation_space.contains(obs)  # the last observation is clipped into the box


def test_a_small_start_terminates_where_the_simulator_diverges() -> None:
    """‖φ‖∞ = 1e-3: the limit is 1e6 × 1e-3 = 1e3 in both, a growth of 1e6, so 3ᵏ ends at step 13
    (3¹² < 1e6 < 3¹³), where the absolute limit 1e6 would wait until step 20 (3¹⁹ < 1e9 < 3²⁰)."""
    plant = known_answer_plant(
        A=[[3.0, 0.0], [0.0, 3.0]], Ad=[[0.0, 0.0], [0.0, 0.0]], x0=[1e-3, 1e-3], horizon=100
    )
    traj = simulate(plant, _Zero(), ConstantDelay(0))
    first_out = int(np.argmax(np.isnan(traj.x[0].numpy()).any(-1)))
    ep = rollout(DelayedPlantEnv(plant, ConstantDelay(0)), _Zero())
    assert ep.terminated and bool(traj.diverged[0])
    assert len(ep.rewards) == first_out == 13


def test_termination_on_a_non_finite_state() -> None:
    plant = known_answer_plant(x0=[1.2, 0.0])
    plant.f = nan_nonlinearity  # NaN as soon as x1 > 1
    env = DelayedPlantEnv(plant, ConstantDelay(1))
    env.reset()
    obs, reward, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
    assert terminated and not truncated and np.isfinite(reward)
    assert np.isnan(info["window"][0]).all() and env.observation_space.contains(obs)


class _Zero(Controller):
    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        return window.new_zeros(window.shape[0], 1)


def test_seeded_reset_is_deterministic_and_random_histories_lie_in_the_box() -> None:
    env = DelayedPlantEnv("reactor", ConstantDelay(3), initial="random")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    c, _ = env.reset(seed=12)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    box = env.plant.box_x.numpy()
    x0s = []
    for _ in range(200):
        _, info = env.reset()
        window = info["window"]
        assert np.all(window == window[0])  # a constant history φ(s) = x0
        x0s.append(window[0])
    x0s = np.array(x0s)
    assert np.all(np.abs(x0s) <= box) and np.all(np.abs(x0s).max(0) > 0.9 * box)
    # per-episode option on a paper env, and back
    paper = DelayedPlantEnv("reactor", ConstantDelay(3))
    _, info = paper.reset(seed=0, options={"initial": "random"})
    assert not np.allclose(info["window"][0], paper.plant.x0.numpy())
    _, info = paper.reset(seed=0)
    np.testing.assert_array_equal(info["window"], paper.plant.initial_history(3).numpy())


class _BigActions:
    """A policy with an SB3-like predict whose actions leave the box (the clipping path)."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        return -6.0 * (obs[..., :1] + obs[..., 2:3]), state


@pytest.mark.parametrize("obs", ["window", "current"])
def test_policy_controller_reproduces_the_env_episode(obs: str) -> None:
    from stable_baselines3 import TD3

    delay = RandomDelay(1, 3, seed=4)
    env = DelayedPlantEnv("example2", delay, obs=obs, window=4)
    model = TD3("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [16]})
    for policy in (model, _BigActions()):
        ep = rollout(env, policy)
        traj = simulate(env.plant, PolicyController(policy, env), delay)
        T = len(ep.rewards)
        np.testing.assert_allclose(ep.x[:T], traj.x[0, :T].numpy(), rtol=0, atol=1e-12)
        assert ep.terminated == bool(traj.diverged[0])  # the untrained TD3 diverges on 'current'
        if not ep.terminated:
            assert ep.episode_return == pytest.approx(-traj.metrics(env.plant)["cost"], rel=1e-12)
    assert np.abs(rollout(env, _BigActions()).u).max() == pytest.approx(2.0)  # clipping happened
    other = DelayedPlantEnv("example1", delay, obs=obs, window=4)
    with pytest.raises(ValueError, match="observes shape"):
        PolicyController(model, other)


def test_sb3_smoke_sac_learns_200_steps_and_is_evaluated_by_simulate() -> None:
    from stable_baselines3 import SAC

    env = DelayedPlantEnv("example1", ConstantDelay(2), initial="random")
    model = SAC(
        "MlpPolicy",
        env,
        seed=0,
        device="cpu",
        learning_starts=50,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
    )
    model.learn(total_timesteps=200)
    assert model.num_timesteps == 200
    metrics = simulate(env.plant, PolicyController(model, env), env.delay).metrics(env.plant)
    assert metrics["horizon"] == env.horizon and isinstance(metrics["diverged"], bool)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"plant": "nope"}, "plant"),
        ({"plant": 3}, "plant"),
        ({"delay": "nope"}, "delay"),
        ({"obs": "full"}, "obs"),
        ({"window": 1, "delay": "tau2"}, "window"),
        ({"initial": "zero"}, "initial"),
    ],
)
def test_bad_env_options_name_their_key(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        DelayedPlantEnv(**kwargs)
    assert exc.value.key == key


def test_bad_reset_option_names_its_key() -> None:
    env = DelayedPlantEnv("example1")
    with pytest.raises(ConfigError, match="'initial'"):
        env.reset(options={"initial": "zero"})


@pytest.mark.parametrize("options", [{"initial": "random", "seed": 3}, {"x0": [1.0, 0.0]}, "random"])
def test_an_unknown_reset_option_is_refused(options) -> None:
    env = DelayedPlantEnv("example1")
    with pytest.raises(ConfigError) as exc:
        env.reset(seed=0, options=options)
    assert exc.value.key.startswith("options") and ("initial" in str(exc.value))


@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS))
def test_make_takes_gymnasiums_render_modes(env_id: str) -> None:
    """``render_mode=None`` and ``"ansi"`` (listed in metadata["render_modes"]) work; any other mode
    is refused by name, not a TypeError of an unknown keyword."""
    env = gym.make(env_id, render_mode=None)
    env.reset(seed=0)
    assert env.render() is None
    env = gym.make(env_id, render_mode="ansi")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    text = env.render()
    assert text.startswith("k=1 tau=2 x=[") and "\n" not in text
    assert env.unwrapped.metadata["render_modes"] == ["ansi"]
    for mode in ("human", "rgb_array"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Gymnasium's own warning that the mode is not listed
            with pytest.raises(ConfigError, match=r"render_mode.*allowed: None, ansi"):
                gym.make(env_id, render_mode=mode)
