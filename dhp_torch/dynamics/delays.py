"""Delay schedules τ(k) with their bound b, and the history buffer that serves x(k−τ(k)).

Every schedule satisfies 0 ≤ τ(k) ≤ b (Section 2); the buffer keeps the last b+1 states, starting
from the initial history φ(s), −b ≤ s ≤ 0.
"""

from __future__ import annotations

import inspect
import math
from abc import ABC, abstractmethod

import numpy as np
import torch

from dhp_torch.config import (
    ConfigError,
    affordable,
    instantiate_checked,
    integer,
    number,
    one_of,
    random_seed,
    target_class,
)
from dhp_torch.core.constants import TAU_STEPS


class DelaySchedule(ABC):
    """τ(k) for integer steps k ≥ 0; ``bound`` is b.

    ``key`` is the config group the schedule was built from (``delay`` or ``eval.delay``) and
    ``bound_name`` the field that sets b, so that a later check can name the key a user wrote.
    """

    bound: int
    key: str = "delay"
    bound_name: str = "b"
    config: dict | None = None
    """The config the schedule was built from (:func:`build_delay`), else ``None``."""

    @property
    def bound_key(self) -> str:
        """The config key that sets b, e.g. ``delay.tau`` or ``eval.delay.b``."""
        return f"{self.key}.{self.bound_name}"

    @abstractmethod
    def __call__(self, k: int) -> int:
        """τ(k) ∈ [0, b]."""

    def sequence(self, horizon: int) -> np.ndarray:
        """τ(0), …, τ(horizon−1) as an int array (e.g. for Figure 3)."""
        return np.array([self(k) for k in range(horizon)], dtype=np.int64)

    def label(self) -> str:
        """Short name used in tables and figure titles."""
        return type(self).__name__

    def values(self) -> list[int]:
        """The distinct delays τ(k) takes over the training's steps k < TAU_STEPS, in increasing order."""
        return sorted({int(t) for t in self.sequence(TAU_STEPS)})


class ConstantDelay(DelaySchedule):
    """τ(k) = τ for every k; b = τ."""

    bound_name = "tau"

    def __init__(self, tau: int = 2) -> None:
        self.tau = integer(tau, "delay.tau", minimum=0)
        self.bound = self.tau

    def __call__(self, k: int) -> int:
        return self.tau

    def label(self) -> str:
        return f"tau={self.tau}"


class RandomDelay(DelaySchedule):
    """Rand[a, b]: an independent uniform integer in [a, b] at every step, from ``seed``.

    τ(k) is a fixed function of k for a given seed, so two runs with the same seed see the same draw.
    """

    def __init__(self, a: int = 1, b: int = 5, seed: int = 0) -> None:
        self.a = integer(a, "delay.a", minimum=0)
        self.bound = integer(b, "delay.b", minimum=0)
        if self.a > self.bound:
            raise ConfigError("delay.a", f"must be ≤ delay.b={self.bound}, got {self.a}")
        self.seed = random_seed(seed, "delay.seed")
        self._table = np.zeros(0, dtype=np.int64)

    def __call__(self, k: int) -> int:
        if k >= self._table.size:
            size = max(k + 1, 2 * self._table.size, 1024)  # PCG64 draws are prefix-stable
            self._table = np.random.default_rng(self.seed).integers(self.a, self.bound + 1, size=size)
        return int(self._table[k])

    def label(self) -> str:
        return f"Rand[{self.a},{self.bound}]"


class TimeVaryingDelay(DelaySchedule):
    """A deterministic periodic delay sweeping [a, b]:

    τ(k) = a + round((b − a) · (1 + sin(2πk / period + phase)) / 2).
    """

    def __init__(self, a: int = 1, b: int = 4, period: int = 20, phase: float = 0.0) -> None:
        self.a = integer(a, "delay.a", minimum=0)
        self.bound = integer(b, "delay.b", minimum=0)
        if self.a > self.bound:
            raise ConfigError("delay.a", f"must be ≤ delay.b={self.bound}, got {self.a}")
        self.period = integer(period, "delay.period", minimum=1)
        self.phase = number(phase, "delay.phase")

    def __call__(self, k: int) -> int:
        s = (1 + math.sin(2 * math.pi * (k % self.period) / self.period + self.phase)) / 2
        return self.a + round((self.bound - self.a) * s)

    def label(self) -> str:
        return f"sin[{self.a},{self.bound}]"


class EstimatedDelay(ConstantDelay):
    """``delay=estimate``: a constant τ chosen from recorded data (:mod:`dhp_torch.models.delay_estimate`).

    Until estimated, b = ``max`` (every candidate τ = 0 … max fits the history) and τ(k) is not
    defined; :meth:`choose` fixes τ. A given ``tau`` skips the estimate (a run folder's record).
    """

    bound_name = "max"

    def __init__(self, max: int = 5, tolerance: float = 0.1, tau: int | None = None) -> None:
        self.max = integer(max, "delay.max", minimum=0)
        self.tolerance = number(tolerance, "delay.tolerance", minimum=0.0)
        self.tau = None
        self.bound = self.max
        self.scores: list[float] | None = None
        self.identifiable: bool | None = None
        if tau is not None:
            self.choose(integer(tau, "delay.tau", minimum=0, maximum=self.max))

    def choose(self, tau: int, scores: list[float] | None = None, identifiable: bool | None = None) -> None:
        """Fix τ (and b = τ) from the estimate; the candidates' validation errors are kept."""
        self.tau, self.bound = int(tau), int(tau)
        self.bound_name = "tau"
        self.scores, self.identifiable = scores, identifiable
        if self.config is not None:
            self.config = {**self.config, "tau": self.tau}

    def __call__(self, k: int) -> int:
        if self.tau is None:
            raise RuntimeError("delay=estimate: τ is not estimated yet (it needs recorded data)")
        return self.tau

    def label(self) -> str:
        return f"tau={self.tau}" if self.tau is not None else f"estimate[0,{self.max}]"


SCHEDULES: tuple[type[DelaySchedule], ...] = (ConstantDelay, RandomDelay, TimeVaryingDelay)


class ConstantDelays(DelaySchedule):
    """Several constant delays at once, for training one controller over a delay range:

    τ(k) = taus[⌊k / block⌋ mod len(taus)], constant over blocks of ``block`` steps; b = max(taus).

    A training rollout of fewer than ``block`` steps from a random start then mostly sees one constant
    delay, so that its states are those of a plant with that delay (unlike Rand[a, b], whose τ(k)
    changes at every step), and the box states draw τ(k) uniformly from ``taus``.
    """

    bound_name = "taus"

    def __init__(self, taus: list[int] | tuple[int, ...] = (1, 2, 3, 4), block: int = 64) -> None:
        if isinstance(taus, str) or not hasattr(taus, "__len__") or len(taus) == 0:
            raise ConfigError("delay.taus", f"expected a non-empty list of delays, got {taus!r}")
        self.taus = [integer(t, "delay.taus", minimum=0) for t in taus]
        self.block = integer(block, "delay.block", minimum=1)
        self.bound = max(self.taus)

    def __call__(self, k: int) -> int:
        return self.taus[(k // self.block) % len(self.taus)]

    def label(self) -> str:
        return "tau∈{" + ",".join(map(str, self.taus)) + "}"


SCHEDULES: tuple[type[DelaySchedule], ...] = (ConstantDelay, RandomDelay, TimeVaryingDelay, ConstantDelays)
"""The schedules a ``delay/`` config without ``_target_`` may mean, told apart by their fields."""


def build_delay(cfg, dt: float | None = None, key: str = "delay", n: int = 1) -> DelaySchedule:
    """Instantiate a ``delay/`` config; ``unit: time`` converts τ, a, b from time to samples by dt.

    Without ``_target_`` the schedule is the one of :data:`SCHEDULES` whose settings are the
    config's fields, if exactly one fits (``tau`` alone is a :class:`ConstantDelay`). ``n``, the
    plant's state dimension, sizes the history of b+1 states the delay needs, checked against the
    machine's memory.
    """
    from omegaconf import DictConfig, OmegaConf

    cfg = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    unit = one_of(cfg.pop("unit", "steps"), f"{key}.unit", ("steps", "time"))
    if "_target_" not in cfg:
        cfg["_target_"] = _infer_schedule(cfg, key)
    target_class(cfg["_target_"], f"{key}._target_", DelaySchedule)
    record = {**cfg, "unit": unit}
    if unit == "time":
        if dt is None:
            raise ConfigError(f"{key}.unit", "'time' needs a plant with a sampling time dt; use 'steps'")
        for name in ("tau", "a", "b"):
            if name in cfg:
                cfg[name] = _samples(cfg[name], dt, f"{key}.{name}")
        if isinstance(cfg.get("taus"), list):
            cfg["taus"] = [_samples(t, dt, f"{key}.taus") for t in cfg["taus"]]
    try:
        schedule = instantiate_checked(cfg, key)
    except ConfigError as exc:
        if key != "delay" and exc.key.startswith("delay."):
            raise ConfigError(key + exc.key[len("delay") :], str(exc).split(": ", 1)[1]) from None
        raise
    schedule.key = key
    schedule.config = record
    b = schedule.bound
    affordable((b + 1) * n, schedule.bound_key, f"a history of b+1={b + 1} states of n={n}")
    return schedule


def _infer_schedule(cfg: dict, key: str) -> str:
    """The ``_target_`` of the one schedule whose settings include every field of ``cfg``."""
    fields = set(cfg)
    fits = [cls for cls in SCHEDULES if fields and fields <= set(inspect.signature(cls).parameters)]
    if len(fits) == 1:
        return f"{fits[0].__module__}.{fits[0].__name__}"
    names = ", ".join(f"{cls.__module__}.{cls.__name__}" for cls in SCHEDULES)
    raise ConfigError(
        f"{key}._target_",
        f"is missing and the fields {sorted(fields)} do not tell which schedule; it must name one of {names}",
    )


def _samples(value, dt: float, key: str) -> int:
    """A delay in time units as a whole number of samples of dt; anything else is an error."""
    samples = number(value, key) / dt
    whole = round(samples)
    if abs(samples - whole) > 1e-6 * max(1.0, abs(samples)):
        raise ConfigError(
            key,
            f"{value} is {samples:.6g} samples of plant.dt={dt}; a delay in time units must be a whole "
            f"multiple of dt",
        )
    return whole


class HistoryBuffer:
    """The last L = b+1 states of a batch of trajectories, newest first.

    ``window[:, j]`` is x(k−j), j = 0 … b. Built from the initial history φ; :meth:`push` shifts in
    x(k+1).

    Parameters
    ----------
    phi
        ``(batch, L, n)`` or ``(L, n)`` initial history, newest first (φ(0), φ(−1), …, φ(−b)).
    """

    def __init__(self, phi: torch.Tensor) -> None:
        if phi.ndim == 2:
            phi = phi.unsqueeze(0)
        self.window = phi.clone()

    @property
    def size(self) -> int:
        """L, the number of states kept (b+1)."""
        return self.window.shape[1]

    def current(self) -> torch.Tensor:
        """x(k), ``(batch, n)``."""
        return self.window[:, 0]

    def delayed(self, tau: int) -> torch.Tensor:
        """x(k−τ), ``(batch, n)``; τ must be within the buffer's bound."""
        if not 0 <= tau < self.size:
            raise IndexError(f"τ={tau} outside the buffer's bound b={self.size - 1}")
        return self.window[:, tau]

    def push(self, x_next: torch.Tensor) -> None:
        """Shift in x(k+1) ``(batch, n)``; the oldest state drops out."""
        self.window = torch.cat((x_next.unsqueeze(1), self.window[:, :-1]), dim=1)
