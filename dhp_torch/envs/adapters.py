"""Adapters between RL policies, envs and controllers (:mod:`dhp_torch.envs`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from dhp_torch.algorithms.base import Controller, control
from dhp_torch.config import ConfigError, integer
from dhp_torch.core.constants import DTYPE
from dhp_torch.core.metrics import summarize
from dhp_torch.dynamics.delays import DelaySchedule, HistoryBuffer
from dhp_torch.dynamics.simulate import Trajectory, divergence_limit
from dhp_torch.envs.plant_env import DelayedPlantEnv, observation
from dhp_torch.plants import Plant


class ControllerPolicy:
    """A :class:`Controller` as an SB3-like policy of a :class:`DelayedPlantEnv`.

    ``predict(obs)`` rebuilds the window (or x(k) and x(k−τ(k))) from the observation in float64 and
    reads k and τ(k) from the env, which an observation does not carry. The controller sees the
    float32-rounded states of the observation; :func:`rollout` gives it the env's float64 states.
    """

    def __init__(self, controller: Controller, env: gym.Env) -> None:
        self.controller = controller
        self.env: DelayedPlantEnv = env.unwrapped
        if self.env.obs == "current" and controller.history_len > 0:
            raise ValueError(
                f"{controller.name} reads {controller.history_len} past states; "
                "an obs='current' observation holds only x(k) and x(k−τ(k))"
            )
        if self.env.obs == "window" and controller.history_len > self.env.window:
            raise ValueError(
                f"{controller.name} reads {controller.history_len} past states; the window holds "
                f"{self.env.window}: make the env with window ≥ {controller.history_len}"
            )

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """(action, state) for an observation ``(obs_dim,)`` or a batch ``(batch, obs_dim)``."""
        obs = torch.as_tensor(np.asarray(observation), dtype=DTYPE)
        single = obs.ndim == 1
        obs = obs.reshape(-1, obs.shape[-1])
        n, tau = self.env.plant.n, self.env.tau
        if self.env.obs == "window":
            window = obs.reshape(obs.shape[0], -1, n)
            x_del = window[:, tau]
        else:
            window, x_del = obs[:, None, :n], obs[:, n:]
        with torch.no_grad():
            u = control(self.controller, self.env.k, x_del, window, tau).numpy()
        u = np.clip(u, self.env.action_space.low, self.env.action_space.high).astype(np.float32)
        return (u[0] if single else u), state


class PolicyController(Controller):
    """A policy with an SB3 ``predict`` (e.g. a trained SAC) as a :class:`Controller`.

    The observation is built from the simulator's window exactly as ``env`` builds it, the action is
    the deterministic ``predict`` clipped to the plant's input box as the env clips it, so that
    ``simulate(plant, PolicyController(model, env), delay)`` reproduces an episode of the env from
    the same history.

    Parameters
    ----------
    model
        Anything with ``predict(obs, deterministic=True) -> (action, state)``; SB3 models qualify.
    env
        The env (or a wrapper of it) the policy acts on: its observation kind and window length.
    name
        The label in tables and metrics.json.
    """

    def __init__(self, model: Any, env: gym.Env, name: str = "rl_policy") -> None:
        env = env.unwrapped
        space = getattr(model, "observation_space", None)
        if space is not None and tuple(space.shape) != tuple(env.observation_space.shape):
            raise ValueError(
                f"the model observes shape {tuple(space.shape)}, the env gives "
                f"{tuple(env.observation_space.shape)} (obs={env.obs!r}, window={env.window})"
            )
        self.model = model
        self.name = name
        self.obs, self.length = env.obs, env.window + 1
        self.history_len = env.window if env.obs == "window" else 0
        self.low, self.high = env.action_space.low, env.action_space.high

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        obs = observation(window, x_del, self.obs, self.length)
        action, _ = self.model.predict(obs, deterministic=True)
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(obs.shape[0], -1), self.low, self.high)
        return torch.as_tensor(action, dtype=DTYPE)


@dataclass
class Rollout:
    """One episode of an env.

    Attributes
    ----------
    x : (T+1, n)
        x(0) … x(T) in float64 (from ``info["window"]``), T the number of steps taken.
    u : (T, m)
        The applied actions.
    rewards : (T,)
        −U(0) … −U(T−1).
    terminated, truncated : bool
        How the episode ended.
    """

    x: np.ndarray
    u: np.ndarray
    rewards: np.ndarray
    terminated: bool
    truncated: bool

    @property
    def episode_return(self) -> float:
        """Σ rewards, = −J of eq. (2) over the episode."""
        return float(self.rewards.sum())


def rollout(
    env: gym.Env, policy: Controller | Any, seed: int | None = None, options: dict | None = None
) -> Rollout:
    """Run one episode of ``env`` under ``policy`` from ``reset(seed=seed, options=options)``.

    A :class:`Controller` gets u(k) = controller(k, x(k−τ(k)), window) from the env's float64 ``info``,
    the very arguments :func:`~dhp_torch.dynamics.simulate.simulate` passes; anything else is asked
    ``predict(obs, deterministic=True)`` on the float32 observation.
    """
    obs, info = env.reset(seed=seed, options=options)
    xs, us, rewards = [info["window"][0]], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        if isinstance(policy, Controller):
            window = torch.as_tensor(info["window"]).unsqueeze(0)
            x_del = torch.as_tensor(info["x_del"]).unsqueeze(0)
            with torch.no_grad():
                action = control(policy, info["k"], x_del, window, info["tau"])[0].numpy()
        else:
            action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        xs.append(info["window"][0])
        us.append(info["u"])
        rewards.append(reward)
    return Rollout(np.array(xs), np.array(us), np.array(rewards), terminated, truncated)


class HistoryController:
    """A :class:`Controller` fed one state x(k) at a time: it keeps the history it reads itself.

    An env whose observation is x(k) alone does not hand a controller x(k−τ(k)) or the window
    z(k) = [x(k), …, x(k−b)]. This adapter keeps the last L = max(b, history_len) + 1 states in a
    :class:`~dhp_torch.dynamics.delays.HistoryBuffer` and takes τ(k) from ``delay`` (the delay the controller
    assumes, not one the env reveals). Before the history fills, the episode's first state stands
    for the states before it: φ(s) = x(0) for −b ≤ s ≤ 0, the paper's initial history.

    Parameters
    ----------
    controller
        One controller (one ensemble member: ``controller.members`` == 1).
    delay
        τ(k) the controller assumes.
    n
        The state dimension.
    """

    def __init__(self, controller: Controller, delay: DelaySchedule, n: int) -> None:
        assert getattr(controller, "members", 1) == 1, "one member at a time"
        self.controller, self.delay, self.n = controller, delay, n
        self.length = max(delay.bound, controller.history_len) + 1
        self.buffer: HistoryBuffer | None = None
        self.k = 0

    def reset(self, x0: torch.Tensor) -> None:
        """Start an episode at x(0) ``(n,)``, the history φ(s) = x(0)."""
        self.buffer = HistoryBuffer(x0.reshape(1, 1, self.n).expand(1, self.length, self.n))
        self.k = 0

    def act(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(u(k), x(k−τ(k))), each ``(1, ·)``, for the newest state."""
        tau = int(self.delay(self.k))
        x_del = self.buffer.delayed(tau)
        with torch.no_grad():
            u = control(self.controller, self.k, x_del, self.buffer.window, tau)
        return u, x_del

    def observe(self, x_next: torch.Tensor) -> None:
        """Shift in x(k+1) ``(n,)`` after a step."""
        self.buffer.push(x_next.reshape(1, self.n))
        self.k += 1


def env_state(env: gym.Env, obs: Any, info: dict, n: int) -> torch.Tensor:
    """x(k) ``(n,)`` float64 of an env step: a :class:`DelayedPlantEnv`'s own float64 state
    (``info["window"][0]``, in any observation mode), else the observation itself, which must be n
    numbers."""
    if isinstance(env.unwrapped, DelayedPlantEnv):
        return torch.as_tensor(info["window"][0], dtype=DTYPE)
    x = np.asarray(obs, dtype=np.float64)
    if x.size != n:
        raise ConfigError(
            "env",
            f"its observation has shape {x.shape}; evaluate(env) needs an env whose observation is "
            f"x(k), n={n} numbers (or a DelayedPlantEnv in any observation mode)",
        )
    return torch.as_tensor(x.reshape(n), dtype=DTYPE)


def evaluate_on_env(
    controller: Controller,
    plant: Plant,
    delay: DelaySchedule,
    env: gym.Env,
    *,
    seed: int | None = None,
    options: dict | None = None,
    horizon: int | None = None,
) -> tuple[dict, Trajectory]:
    """Roll ``controller`` out for one episode of ``env``; (metrics, trajectory) as the simulator's.

    The controller acts through :class:`HistoryController`. The action is u(k) itself, clipped into
    a Box action space; the metrics use the applied u (``info["u"]`` where the env reports it).
    The episode ends when the env terminates or truncates, after ``horizon`` steps (default the
    plant's horizon N), or when the state diverges as the simulator judges it
    (:func:`~dhp_torch.dynamics.simulate.divergence_limit` of x(0)).

    Returns
    -------
    metrics
        t_s, e_ss and J of eq. (2) with the plant's Q, R, γ² and the assumed x(k−τ(k))
        (:func:`~dhp_torch.core.metrics.summarize`), ``evaluated_on: "env"``, ``env_return`` (the sum of
        the env's own rewards), ``steps``, ``terminated``, ``truncated``, the env's id, the delay.
    trajectory
        x ``(1, T+1, n)``, u ``(1, T, m)``, x(k−τ(k)) ``(1, T, n)``, τ(0 … T−1).
    """
    N = plant.horizon if horizon is None else integer(horizon, "horizon", minimum=1)
    space = env.action_space
    if getattr(space, "shape", None) != (plant.m,):
        raise ConfigError("env", f"its action space is {space}; the controller gives u of shape ({plant.m},)")
    box = isinstance(space, gym.spaces.Box)
    agent = HistoryController(controller, delay, plant.n)
    obs, info = env.reset(seed=seed, options=options)
    x = env_state(env, obs, info, plant.n)
    agent.reset(x)
    limit = float(divergence_limit(x.reshape(1, 1, -1))[0])
    xs, us, x_dels, rewards = [x], [], [], []
    terminated = truncated = diverged = False
    while len(us) < N and not (terminated or truncated or diverged):
        u, x_del = agent.act()
        action = u[0].numpy()
        if box:
            action = np.clip(action, space.low, space.high)
        obs, reward, terminated, truncated, info = env.step(action)
        x = env_state(env, obs, info, plant.n)
        applied = np.asarray(info.get("u", action), dtype=np.float64).reshape(plant.m)
        xs.append(x)
        us.append(torch.as_tensor(applied, dtype=DTYPE))
        x_dels.append(x_del[0])
        rewards.append(float(reward))
        diverged = not bool(torch.isfinite(x).all() and (x.abs() <= limit).all())
        agent.observe(x)
    T = len(us)
    traj = Trajectory(
        x=torch.stack(xs).unsqueeze(0),
        u=torch.stack(us).reshape(1, T, plant.m),
        x_del=torch.stack(x_dels).reshape(1, T, plant.n),
        tau=delay.sequence(T),
        diverged=torch.tensor([diverged]),
    )
    metrics = summarize(
        traj.x[0].numpy(),
        traj.u[0].numpy(),
        traj.x_del[0].numpy(),
        plant.Q.numpy(),
        plant.R.numpy(),
        plant.gamma2,
        diverged,
    )
    spec = getattr(env, "spec", None)
    metrics.update(
        evaluated_on="env",
        env=getattr(spec, "id", None) or type(env.unwrapped).__name__,
        env_return=float(np.sum(rewards)),
        steps=T,
        terminated=bool(terminated),
        truncated=bool(truncated),
        plant=plant.name,
        controller=getattr(controller, "name", type(controller).__name__),
        delay=delay.label(),
        delay_bound=delay.bound,
    )
    return metrics, traj
