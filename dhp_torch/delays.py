"""Delay schedules τ(k) with their bound b, and the history buffer that serves x(k−τ(k)).

Every schedule satisfies 0 ≤ τ(k) ≤ b (Section 2); the buffer keeps the last b+1 states, starting
from the initial history φ(s), −b ≤ s ≤ 0.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
import torch

from dhp_torch.config import ConfigError, instantiate_checked, integer, one_of


class DelaySchedule(ABC):
    """τ(k) for integer steps k ≥ 0; ``bound`` is b."""

    bound: int

    @abstractmethod
    def __call__(self, k: int) -> int:
        """τ(k) ∈ [0, b]."""

    def sequence(self, horizon: int) -> np.ndarray:
        """τ(0), …, τ(horizon−1) as an int array (e.g. for Figure 3)."""
        return np.array([self(k) for k in range(horizon)], dtype=np.int64)

    def label(self) -> str:
        """Short name used in tables and figure titles."""
        return type(self).__name__


class ConstantDelay(DelaySchedule):
    """τ(k) = τ for every k; b = τ."""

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
        self.seed = int(seed)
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
        self.phase = float(phase)

    def __call__(self, k: int) -> int:
        s = (1 + math.sin(2 * math.pi * (k % self.period) / self.period + self.phase)) / 2
        return self.a + round((self.bound - self.a) * s)

    def label(self) -> str:
        return f"sin[{self.a},{self.bound}]"


def build_delay(cfg, dt: float | None = None, key: str = "delay") -> DelaySchedule:
    """Instantiate a ``delay/`` config; ``unit: time`` converts τ, a, b from time to samples by dt."""
    cfg = dict(cfg)
    unit = one_of(cfg.pop("unit", "steps"), f"{key}.unit", ("steps", "time"))
    if unit == "time":
        if dt is None:
            raise ConfigError(f"{key}.unit", "'time' needs a plant with a sampling time dt; use 'steps'")
        for name in ("tau", "a", "b"):
            if name in cfg:
                cfg[name] = round(float(cfg[name]) / dt)
    try:
        return instantiate_checked(cfg, key)
    except ConfigError as exc:
        if key != "delay" and exc.key.startswith("delay."):
            raise ConfigError(key + exc.key[len("delay") :], str(exc).split(": ", 1)[1]) from None
        raise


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
