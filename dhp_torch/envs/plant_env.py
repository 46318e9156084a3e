"""The Gymnasium env of a plant with state delay: one step of the env is one step k of the simulator."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from omegaconf import DictConfig

from dhp_torch.config import ConfigError, integer, one_of
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.builders import load_delay, load_plant
from dhp_torch.dynamics.delays import DelaySchedule, HistoryBuffer
from dhp_torch.dynamics.simulate import DIVERGENCE_LIMIT, divergence_limit
from dhp_torch.plants import Plant

OBSERVATIONS = ("window", "current")
INITIAL = ("paper", "random")
RESET_OPTIONS = ("initial",)
"""The keys ``reset(options=…)`` reads; any other is refused."""


def observation(window: torch.Tensor, x_del: torch.Tensor, kind: str, length: int) -> np.ndarray:
    """The observation of each batch member, ``(batch, obs_dim)`` float32.

    ``window`` ``(batch, ≥length, n)`` newest first, ``x_del`` ``(batch, n)``. ``kind="window"``:
    [x(k), x(k−1), …, x(k−length+1)] flattened; ``kind="current"``: [x(k), x(k−τ(k))].
    """
    if kind == "window":
        obs = window[:, :length].flatten(1)
    else:
        obs = torch.cat((window[:, 0], x_del), dim=1)
    obs = np.nan_to_num(obs.numpy(), nan=DIVERGENCE_LIMIT, posinf=DIVERGENCE_LIMIT, neginf=-DIVERGENCE_LIMIT)
    return np.clip(obs, -DIVERGENCE_LIMIT, DIVERGENCE_LIMIT).astype(np.float32)


def check_action(action: object, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a float64 array of ``shape``; None, NaN, inf or a wrong size is a ValueError.

    A NaN action would give a NaN reward, and a wrong size numpy's reshape error; both are a bug of
    the agent that the env names instead.
    """
    size = int(np.prod(shape))
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if action is None or a is None or a.size != size:
        got = "None" if action is None else (f"shape {a.shape}" if a is not None else repr(action))
        raise ValueError(
            f"the action must be {size} number{'s' * (size != 1)} (u of shape {shape}), got {got}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"the action must be finite, got {a.tolist()}")
    return a.reshape(shape)


class DelayedPlantEnv(gym.Env):
    """A plant with state delay under a delay schedule, as a Gymnasium env.

    Step k applies u(k) to x(k+1) = plant.step(x(k), x(k−τ(k)), u(k), k), the simulator's update;
    the reward is −U(k) = −(x(k)ᵀQx(k) + u(k)ᵀRu(k) − γ² x(k−τ(k))ᵀx(k−τ(k))) of eq. (2), so the
    return of an episode from φ is −J. k restarts at 0 on every reset (F(k) and τ(k) are functions
    of k). An episode is truncated at the plant's horizon N and terminated when a state becomes
    non-finite or exceeds the simulator's divergence limit of its start,
    :func:`~dhp_torch.dynamics.simulate.divergence_limit` (1e6 × ‖φ‖∞, at most
    :data:`~dhp_torch.dynamics.simulate.DIVERGENCE_LIMIT`), in magnitude: the step where a simulation
    diverges.

    Parameters
    ----------
    plant
        A ``configs/plant/`` name (``"example2"``), a plant config with ``_target_``, or a Plant.
    delay
        A ``configs/delay/`` name (``"rand1_5"``), a delay config, a :class:`DelaySchedule`, or
        ``None`` for the paper's constant τ = 2.
    obs
        ``"window"``: the observation is [x(k), x(k−1), …, x(k−w)] flattened, ``(w+1)·n`` floats;
        ``"current"``: [x(k), x(k−τ(k))], ``2n`` floats.
    window
        w, the number of past states in a window observation: at least the delay's bound b
        (default b).
    initial
        ``"paper"``: reset to the plant's history φ (``plant.initial_history``); ``"random"``: a
        constant history φ(s) = x0 with x0 uniform in the operating box ±``plant.box_x``, drawn from
        the env's seeded ``np_random``. ``reset(options={"initial": ...})`` overrides it per episode
        (``initial`` is the one reset option; any other key is refused).
    render_mode
        ``None`` or ``"ansi"`` (``render()`` gives k, τ(k) and x(k) as a line of text); any other
        mode is refused, as Gymnasium's ``metadata["render_modes"]`` lists only these.

    Notes
    -----
    The action is u(k) itself, a Box over the plant's input box [−box_u, box_u] (float32); an action
    outside it is clipped to it before it is applied (``info["u"]`` is the applied one), and the
    reward uses the clipped u. Gymnasium's checker recommends a [−1, 1] action box and warns about
    this one; it is kept on purpose, so that an action is the u of eq. (2) and a controller's output
    is an action as it is (SAC and TD3 of SB3 rescale a Box internally; wrap the env in
    ``gymnasium.wrappers.RescaleAction`` for a normalised box).

    Observations are float32 inside ±DIVERGENCE_LIMIT. The last observation of a diverged episode
    is clipped into that box (NaN read as the limit); ``info["window"]`` keeps the float64 states.

    ``info`` (reset and step): ``k``, the step the next action is applied at; ``tau``, τ(k) of that
    step; ``x_del``, x(k−τ(k)) of that step (float64); ``window``, x(k−j) for j = 0 … L−1, newest
    first, ``(w+1, n)`` float64. After a step also ``u``, the applied action.
    """

    # render_fps: Gymnasium's checker asks for one; a text line per step has no frame rate of its own
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"], "render_fps": 1}

    def __init__(
        self,
        plant: str | Mapping | DictConfig | Plant = "example1",
        delay: str | Mapping | DictConfig | DelaySchedule | None = None,
        obs: str = "window",
        window: int | None = None,
        initial: str = "paper",
        render_mode: str | None = None,
    ) -> None:
        modes = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:  # Gymnasium's convention
            raise ConfigError(
                "render_mode", f"unknown option {render_mode!r}; allowed: None, {', '.join(modes)}"
            )
        self.render_mode = render_mode
        self.plant = load_plant(plant)
        self.delay = load_delay(delay, self.plant)
        self.obs = one_of(obs, "obs", OBSERVATIONS)
        b = self.delay.bound
        self.window = b if window is None else integer(window, "window", minimum=b)
        self.initial = one_of(initial, "initial", INITIAL)
        self.length = self.window + 1  # L: the buffer also serves x(k−τ(k)), τ ≤ b ≤ w
        self.plant.initial_history(self.length - 1)  # a too short plant.history fails here, not in reset
        n, box_u = self.plant.n, self.plant.box_u.numpy().astype(np.float32)
        dim = (self.window + 1) * n if self.obs == "window" else 2 * n
        self.observation_space = gym.spaces.Box(-DIVERGENCE_LIMIT, DIVERGENCE_LIMIT, (dim,), np.float32)
        self.action_space = gym.spaces.Box(-box_u, box_u, dtype=np.float32)
        self.k = 0
        self.buffer: HistoryBuffer | None = None
        self._done = False

    @property
    def horizon(self) -> int:
        """N, the episode length (the plant's horizon)."""
        return self.plant.horizon

    @property
    def tau(self) -> int:
        """τ(k) of the next step."""
        return self.delay(self.k)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise ConfigError("options", f"expected a dict such as {{'initial': 'random'}}, got {options!r}")
        unknown = sorted(set(options or {}) - set(RESET_OPTIONS), key=str)
        if unknown:
            raise ConfigError(
                f"options.{unknown[0]}", f"is not a reset option; allowed: {', '.join(RESET_OPTIONS)}"
            )
        initial = one_of(dict(options or {}).get("initial", self.initial), "initial", INITIAL)
        if initial == "random":
            box = self.plant.box_x.numpy()
            x0 = torch.as_tensor(self.np_random.uniform(-box, box), dtype=DTYPE)
            phi = x0.expand(self.length, self.plant.n)
        else:
            phi = self.plant.initial_history(self.length - 1)
        self.buffer = HistoryBuffer(phi)
        self.limit = float(divergence_limit(phi.unsqueeze(0))[0])  # the simulator's, relative to φ
        self.k = 0
        self._done = False
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.buffer is None or self._done:
            raise RuntimeError("call reset() first: the episode has not started or is over")
        low, high = self.action_space.low, self.action_space.high
        u = torch.as_tensor(np.clip(check_action(action, low.shape), low, high))
        u = u.to(DTYPE).unsqueeze(0)
        x, x_del = self.buffer.current(), self.buffer.delayed(self.tau)
        with torch.no_grad():
            x_next = self.plant.step(x, x_del, u, torch.full((1,), self.k))
        reward = -float(self.plant.cost_terms(x, u, x_del)[0])  # −U(k), eq. (2)
        self.buffer.push(x_next)
        self.k += 1
        terminated = not bool(torch.isfinite(x_next).all() and (x_next.abs() <= self.limit).all())
        truncated = not terminated and self.k >= self.horizon
        self._done = terminated or truncated
        info = self._info()
        info["u"] = u[0].numpy()
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> str | None:
        """``render_mode="ansi"``: the step k, τ(k) and x(k) as one line of text; else nothing."""
        if self.render_mode != "ansi" or self.buffer is None:
            return None
        x = ", ".join(f"{v:.6g}" for v in self.buffer.current()[0].tolist())
        return f"k={self.k} tau={self.tau} x=[{x}]"

    def _observation(self) -> np.ndarray:
        return observation(self.buffer.window, self.buffer.delayed(self.tau), self.obs, self.length)[0]

    def _info(self) -> dict:
        tau = self.tau
        return {
            "k": self.k,
            "tau": tau,
            "x_del": self.buffer.delayed(tau)[0].numpy().copy(),
            "window": self.buffer.window[0].numpy().copy(),
        }
