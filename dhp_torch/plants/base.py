"""The interface every plant implements, and the cost-and-history data it carries."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import torch

from dhp_torch.config import ConfigError, integer, matrix, number, positive_definite, vector
from dhp_torch.paths import check_name


class Plant(ABC):
    """A discrete-time plant with state delay, x(k+1) = step(x(k), x(k−τ(k)), u(k), k).

    Subclasses implement :meth:`step` and :meth:`nominal_linear`; this base class holds what every
    plant config carries besides its dynamics: the cost (2) weights Q, R, γ², the initial history
    φ(s), the evaluation horizon N and the operating box used to sample identification data.

    Attributes
    ----------
    n, m : int
        State and input dimensions.
    dt : float or None
        Sampling time of a discretised continuous plant, ``None`` for a native discrete plant.
    """

    n: int
    m: int
    dt: float | None = None

    def __init__(
        self,
        name: str,
        n: int,
        m: int,
        x0: Sequence[float],
        Q: Sequence,
        R: Sequence,
        gamma2: float,
        horizon: int,
        history: Sequence[Sequence[float]] | None = None,
        box: dict | None = None,
    ) -> None:
        self.name = check_name(name, "plant.name")  # it names cache entries and report files
        self.n, self.m = n, m
        self.x0 = vector(x0, "plant.x0", n)
        self.Q = positive_definite(matrix(Q, "plant.Q", (n, n)), "plant.Q")
        self.R = positive_definite(matrix(R, "plant.R", (m, m)), "plant.R")
        self.gamma2 = number(gamma2, "plant.gamma2", minimum=0.0)
        self.horizon = integer(horizon, "plant.horizon", minimum=1)
        self.history = None if history is None else matrix(history, "plant.history", (None, n))
        box = dict(box or {})
        self.box_x = vector(box.get("x", 1.5), "plant.box.x").expand(n).clone()
        self.box_u = vector(box.get("u", 2.0), "plant.box.u").expand(m).clone()
        for key, b in (("plant.box.x", self.box_x), ("plant.box.u", self.box_u)):
            if (b <= 0).any():
                raise ConfigError(key, "half-widths of the operating box must be > 0")

    @abstractmethod
    def step(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """x(k+1) from x(k) ``(batch, n)``, x(k−τ(k)) ``(batch, n)``, u(k) ``(batch, m)``, k ``(batch,)``."""

    @abstractmethod
    def nominal_linear(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(A, Ad, B) of the nominal linear part: F = 0, f dropped (its Jacobian at 0)."""

    def initial_history(self, b: int) -> torch.Tensor:
        """φ(s) for s = 0, −1, …, −b as a ``(b+1, n)`` tensor, newest first.

        ``plant.history`` lists states oldest first (s = −L+1 … 0) and must hold at least b+1 of
        them; without it φ(s) = x0 for every s (the paper's examples).
        """
        if self.history is None:
            return self.x0.expand(b + 1, self.n).clone()
        if self.history.shape[0] < b + 1:
            raise ConfigError(
                "plant.history",
                f"has {self.history.shape[0]} states but the delay bound b={b} needs b+1={b + 1}",
            )
        return self.history.flip(0)[: b + 1].clone()

    def info(self) -> dict:
        """JSON-ready facts about the plant for metrics.json (what a table's rows may vary)."""
        return {"name": self.name, "n": self.n, "m": self.m, "dt": self.dt}

    @staticmethod
    def _k(k: torch.Tensor | int, batch: int) -> torch.Tensor:
        k = torch.as_tensor(k)
        return k.expand(batch) if k.ndim == 0 else k

    def cost_terms(self, x: torch.Tensor, u: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        """Stage cost of eq. (2), xᵀQx + uᵀRu − γ² x(k−τ)ᵀx(k−τ), shape ``(batch,)``."""
        return ((x @ self.Q) * x).sum(-1) + ((u @ self.R) * u).sum(-1) - self.gamma2 * (x_del * x_del).sum(-1)
