"""Recordings made rather than read: a plant of equations under random inputs, or a Gymnasium env's
rollouts (``DHP.from_env``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dhp_torch.config import ConfigError, random_seed
from dhp_torch.core.constants import DTYPE
from dhp_torch.data.columns import recording
from dhp_torch.data.recording import Recording
from dhp_torch.dynamics.delays import HistoryBuffer


def record_plant(
    plant, delay, episodes: int, steps: int, seed: int = 0, box_x: Any = None, box_u: Any = None
) -> Recording:
    """Record a plant of equations under random inputs: what a user with a real plant would have.

    Each episode starts from a constant history φ(s) = x0 with x0 uniform in ±``box_x`` (default the
    plant's box), applies u(k) uniform in ±``box_u`` for ``steps`` steps and records x(0) … x(steps)
    (``steps + 1`` rows, the last without input). The plant's step k runs 0 … steps−1 in every
    episode (F(k), τ(k) are functions of k). All episodes are one batch (:meth:`Plant.step`).
    """
    g = torch.Generator().manual_seed(int(seed))
    bx = plant.box_x if box_x is None else torch.as_tensor(box_x, dtype=DTYPE).expand(plant.n)
    bu = plant.box_u if box_u is None else torch.as_tensor(box_u, dtype=DTYPE).expand(plant.m)
    x0 = (2 * torch.rand(episodes, plant.n, generator=g, dtype=DTYPE) - 1) * bx
    buffer = HistoryBuffer(x0.unsqueeze(1).expand(episodes, delay.bound + 1, plant.n))
    xs, us = [buffer.current()], []
    with torch.no_grad():
        for k in range(steps):
            u = (2 * torch.rand(episodes, plant.m, generator=g, dtype=DTYPE) - 1) * bu
            x_next = plant.step(buffer.current(), buffer.delayed(delay(k)), u, torch.full((episodes,), k))
            buffer.push(x_next)
            xs.append(x_next)
            us.append(u)
    us.append(torch.full((episodes, plant.m), float("nan"), dtype=DTYPE))
    x = torch.stack(xs, 1).reshape(-1, plant.n).numpy()
    u = torch.stack(us, 1).reshape(-1, plant.m).numpy()
    episode = np.repeat(np.arange(episodes), steps + 1)
    k = np.tile(np.arange(steps + 1), episodes)
    names = [f"x{i + 1}" for i in range(plant.n)], [f"u{i + 1}" for i in range(plant.m)]
    return Recording(f"{plant.name} (recorded)", episode, k, x, u, *names)


def collect_env(env, samples: int, seed: int = 0, box: Any = None, steps: int | None = None) -> Recording:
    """Roll a Gymnasium env out under random inputs into a :class:`Recording` (``from_env``'s data).

    The observation must be x(k) itself (``(n,)``). Inputs are uniform in the action box (or in
    ±``box``, clipped to the action box); episodes start from the env's own resets, the first with
    ``env.reset(seed=seed)``, the next with ``env.reset()`` (the env's generator goes on), and end at
    its termination or truncation or after ``steps`` steps. Collection stops once ``samples`` steps
    are recorded. The env's reward is kept beside each row.
    """
    space = _check_env(env)
    lo, hi = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
    if box is not None:
        half = _half_width(box, lo.shape)
        lo, hi = np.maximum(lo, -half), np.minimum(hi, half)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ConfigError(
            "box", "the action space is unbounded: give box= (the half-width of the random inputs)"
        )
    seed = random_seed(seed, "seed")
    rng = np.random.default_rng(seed)
    space_shape = space.shape
    rows: dict[str, list] = {"episode": [], "k": [], "x": [], "u": [], "reward": []}
    obs = _reset(env, seed)
    n = _state(obs).size
    episode, k, total = 0, 0, 0
    while True:
        x = _state(obs)
        if x.size != n:
            raise ConfigError("env", f"the observation must be x(k) of {n} numbers, got {x.size}")
        stop = total >= samples
        if stop:
            u = np.full(lo.size, np.nan)
            r = np.nan
        else:
            action = rng.uniform(lo, hi).reshape(space_shape).astype(space.dtype)
            u = action.astype(np.float64).reshape(-1)  # the u the env applies, in its dtype
            obs, r, terminated, truncated = _step(env, action)
            total += 1
        rows["episode"].append(episode)
        rows["k"].append(k)
        rows["x"].append(x)
        rows["u"].append(u)
        rows["reward"].append(r)
        if stop:
            break
        k += 1
        if terminated or truncated or (steps is not None and k >= steps):
            x_last = _state(obs)
            for key, v in (("episode", episode), ("k", k), ("x", x_last), ("u", np.full(lo.size, np.nan))):
                rows[key].append(v)
            rows["reward"].append(np.nan)
            if not np.all(np.isfinite(x_last)):  # a diverged episode: its last state is no data
                for key in rows:
                    rows[key].pop()
                rows["u"][-1] = np.full(lo.size, np.nan)
            episode, k = episode + 1, 0
            if total >= samples:
                break
            obs = _reset(env)
    x, u = np.array(rows["x"]), np.array(rows["u"])
    names = [f"x{i + 1}" for i in range(x.shape[1])], [f"u{i + 1}" for i in range(u.shape[1])]
    table = {
        "episode": np.array(rows["episode"], dtype=np.float64),
        "k": np.array(rows["k"], dtype=np.float64),
    }
    table.update({a: x[:, i] for i, a in enumerate(names[0])})
    table.update({a: u[:, i] for i, a in enumerate(names[1])})
    rec = recording(table, f"env {(getattr(env, 'spec', None) and env.spec.id) or type(env).__name__}")
    rec.reward = np.array(rows["reward"], dtype=np.float64)[np.lexsort((rows["k"], rows["episode"]))]
    return rec


def _check_env(env: Any):
    """``env`` is a Gymnasium env with a Box action space (and a Box observation space if it says one)."""
    import gymnasium as gym

    if not all(callable(getattr(env, name, None)) for name in ("reset", "step")) or not hasattr(
        env, "action_space"
    ):
        raise ConfigError(
            "env", f"expected a Gymnasium env (reset, step, action_space), got a {type(env).__name__}"
        )
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ConfigError("env", f"needs a Box action space (continuous u), got {type(space).__name__}")
    seen = getattr(env, "observation_space", None)
    if seen is not None and not isinstance(seen, gym.spaces.Box):
        raise ConfigError(
            "env", f"needs a Box observation space (x(k) as n numbers), got {type(seen).__name__}"
        )
    return space


def _half_width(box: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``box``: one positive finite half-width, or one per input."""
    try:
        half = np.broadcast_to(np.asarray(box, dtype=np.float64), shape)
    except (TypeError, ValueError):
        raise ConfigError("box", f"expected one half-width or {shape[0]} of them, got {box!r}") from None
    if not np.all(np.isfinite(half) & (half > 0)):
        raise ConfigError("box", f"half-widths must be finite and > 0, got {box!r}")
    return half


OLD_API = "as Gymnasium's API does (the old Gym API's reset → obs and step → 4 values is not read)"


def _reset(env: Any, seed: int | None = None) -> Any:
    out = env.reset() if seed is None else env.reset(seed=seed)
    if not (isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], dict)):
        raise ConfigError("env", f"reset() must return (observation, info) {OLD_API}")
    return out[0]


def _step(env: Any, action: np.ndarray) -> tuple[Any, float, bool, bool]:
    out = env.step(action)
    if not (isinstance(out, tuple) and len(out) == 5):
        raise ConfigError(
            "env", f"step() must return (observation, reward, terminated, truncated, info) {OLD_API}"
        )
    obs, reward, terminated, truncated, _ = out
    try:
        return obs, float(reward), bool(terminated), bool(truncated)
    except (TypeError, ValueError):
        raise ConfigError("env", f"step()'s reward must be a number, got {reward!r}") from None


def _state(obs: Any) -> np.ndarray:
    """An observation as x(k), float64 ``(n,)``; anything but numbers is refused."""
    try:
        return np.asarray(obs, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(
            "env", f"the observation must be x(k), numbers, got a {type(obs).__name__}"
        ) from None
