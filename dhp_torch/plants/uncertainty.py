"""The scalar uncertainty F(k) of eq. (1): ΔA = H F(k) E1, ΔB = H F(k) E2, ΔAd = H F(k) Ed."""

from __future__ import annotations

import numpy as np
import torch

from dhp_torch.config import ConfigError, number, one_of, random_seed
from dhp_torch.core.constants import DTYPE

KINDS = ("cos", "sin", "zero", "constant", "random")


class Uncertainty:
    """F(k) as a function of the integer step k, with |F(k)| ≤ 1 (Remark 1: FᵀF ≤ I).

    Parameters
    ----------
    kind
        ``cos`` (Example 1), ``sin`` (Example 2), ``zero`` (nominal plant), ``constant`` (F = value)
        or ``random`` (independent uniform draws in [−1, 1], one per step k, from ``seed``).
    value
        The constant of ``kind=constant``, in [−1, 1].
    seed
        Seed of ``kind=random``, an integer in 0 … 2⁶⁴−1; F(k) is a fixed function of k for a given seed.
    """

    def __init__(self, kind: str = "zero", value: float = 1.0, seed: int = 0) -> None:
        self.kind = one_of(kind, "plant.uncertainty.kind", KINDS)
        self.value = number(value, "plant.uncertainty.value")
        if abs(self.value) > 1:
            raise ConfigError("plant.uncertainty.value", f"must be in [−1, 1], got {self.value}")
        self.seed = random_seed(seed, "plant.uncertainty.seed")
        self._table = torch.zeros(0, dtype=DTYPE)

    def __call__(self, k: torch.Tensor) -> torch.Tensor:
        """F(k) for integer steps ``k`` of shape ``(batch,)``; returns ``(batch,)`` float64."""
        kf = k.to(DTYPE)
        if self.kind == "cos":
            return torch.cos(kf)
        if self.kind == "sin":
            return torch.sin(kf)
        if self.kind == "zero":
            return torch.zeros_like(kf)
        if self.kind == "constant":
            return torch.full_like(kf, self.value)
        return self._random(k.long())

    def _random(self, k: torch.Tensor) -> torch.Tensor:
        if k.numel() and k.min() < 0:
            raise ValueError("random F(k) is defined for k ≥ 0")
        need = int(k.max()) + 1 if k.numel() else 0
        if need > self._table.numel():
            # PCG64 streams are prefix-stable: a longer table keeps every earlier F(k).
            size = max(need, 2 * self._table.numel(), 1024)
            draws = np.random.default_rng(self.seed).uniform(-1.0, 1.0, size=size)
            self._table = torch.as_tensor(draws, dtype=DTYPE)
        return self._table[k]

    def __repr__(self) -> str:
        return f"Uncertainty(kind={self.kind!r}, value={self.value}, seed={self.seed})"
