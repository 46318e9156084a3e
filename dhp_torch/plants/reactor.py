"""Example 3: the two-stage chemical reactor with delayed recycle streams, discretised."""

from __future__ import annotations

import torch

from dhp_torch.config import number
from dhp_torch.plants.base import Plant, UncertaintyStructure


class ReactorPlant(Plant):
    """Two-stage reactor, forward-Euler with step dt and t = k·dt (Example 3; docs/assumptions.md).

    Continuous time, with x_d = x(t−τ)::

        ẋ1 = −(1/θ1 + a1) x1 + (1−R2)/V1 · x2 + ρ sin(t) x_d2²
        ẋ2 = −(1/θ2 + a2) x2 + R1/V2 · x_d1 + R2/V2 · x_d2 + G/V2 · u + ρ sin(t) x_d1²

    and x(k+1) = x(k) + dt · ẋ(k). The paper prints "−a1 x1" in the second equation; the standard
    model, used here, has −a2 x2. Shapes: n = 2, m = 1; ``step`` maps ``(batch, 2), (batch, 2),
    (batch, 1), (batch,)`` to ``(batch, 2)``.
    """

    def __init__(
        self,
        theta1: float = 1.0,
        theta2: float = 1.0,
        a1: float = 1.0,
        a2: float = 1.0,
        R1: float = 0.5,
        R2: float = 0.5,
        V1: float = 1.0,
        V2: float = 1.0,
        G: float = 1.0,
        rho: float = 0.1,
        dt: float = 0.05,
        name: str = "reactor",
        **common,
    ) -> None:
        self.theta1 = number(theta1, "plant.theta1", 0.0, strict=True)
        self.theta2 = number(theta2, "plant.theta2", 0.0, strict=True)
        self.a1, self.a2 = number(a1, "plant.a1"), number(a2, "plant.a2")
        self.R1, self.R2 = number(R1, "plant.R1"), number(R2, "plant.R2")
        self.V1 = number(V1, "plant.V1", 0.0, strict=True)
        self.V2 = number(V2, "plant.V2", 0.0, strict=True)
        self.G = number(G, "plant.G")
        self.rho = number(rho, "plant.rho", minimum=0.0)
        self.dt = number(dt, "plant.dt", 0.0, strict=True)
        super().__init__(name=name, n=2, m=1, **common)
        # Continuous-time linear part ẋ = Ac x + Acd x_d + Bc u.
        self._Ac = torch.tensor(
            [[-(1 / self.theta1 + self.a1), (1 - self.R2) / self.V1], [0.0, -(1 / self.theta2 + self.a2)]],
            dtype=torch.float64,
        )
        self._Acd = torch.tensor([[0.0, 0.0], [self.R1 / self.V2, self.R2 / self.V2]], dtype=torch.float64)
        self._Bc = torch.tensor([[0.0], [self.G / self.V2]], dtype=torch.float64)

    def step(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        t = self._k(k, x.shape[0]).to(x.dtype) * self.dt
        delta = self.rho * torch.sin(t).unsqueeze(-1) * x_del.flip(-1) ** 2  # [δ1(x_d2), δ2(x_d1)]
        x_dot = x @ self._Ac.T + x_del @ self._Acd.T + u @ self._Bc.T + delta
        return x + self.dt * x_dot

    def info(self) -> dict:
        return {**super().info(), "rho": self.rho}

    def uncertainty_structure(self) -> UncertaintyStructure:
        """The ρ sin(t) x_d² terms as H F(k) g with F(k) = sin(k·dt) I₂ (|F| ≤ 1): H = dt·ρ·I₂ and
        g = [x_d2², x_d1²], the same form as eq. (1) with a nonlinear g."""
        H = self.dt * self.rho * torch.eye(2, dtype=torch.float64)
        return UncertaintyStructure(H, lambda x, x_del, u: x_del.flip(-1) ** 2)

    def nominal_linear(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        eye = torch.eye(2, dtype=torch.float64)
        return eye + self.dt * self._Ac, self.dt * self._Acd, self.dt * self._Bc
