"""What DHP and HDP share: the action target (28)/(11) and the interface the trainer iterates.

The trainer (:mod:`dhp_torch.trainer`) runs one loop for both algorithms; an algorithm says only
what the paper makes it differ in: what the critic outputs, how its target is formed, and how the
costate λ̂_i(x̂(k+1)) = ∂V̂_i/∂x̂(k+1) is read off it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch

from dhp_torch.config import one_of
from dhp_torch.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import Plant


class ADPAlgorithm(ABC):
    """An iterative ADP algorithm on a frozen model network.

    Required
    --------
    ``critic_dim(n)``: the critic's output size. ``costate(critic, x)``: λ̂ = ∂V̂/∂x at x,
    ``(batch, n)``. ``critic_target(critic, model, action, x, x_del)``: the regression target of
    the next critic from the current one (``critic=None`` stands for V_0 = 0).

    Optional
    --------
    ``value(critic, x)``: V̂(x) ``(batch,)`` where the critic gives it (HDP), else ``None``.
    ``change_name``: how the trainer labels ‖critic_{i+1} − critic_i‖.
    """

    name: str
    change_name: str = "critic_change"

    def __init__(self, plant: Plant) -> None:
        self.Q, self.R, self.gamma2 = plant.Q, plant.R, plant.gamma2
        self.R_inv = torch.linalg.inv(plant.R)

    @abstractmethod
    def critic_dim(self, n: int) -> int: ...

    @abstractmethod
    def costate(self, critic: CriticNet | None, x: torch.Tensor) -> torch.Tensor:
        """λ̂_i(x) ``(batch, n)``, detached; zero for ``critic=None`` (V_0 = 0)."""

    @abstractmethod
    def critic_target(
        self,
        critic: CriticNet | None,
        model: ModelNet,
        action: ActionNet,
        x: torch.Tensor,
        x_del: torch.Tensor,
    ) -> torch.Tensor:
        """Target of critic_{i+1} at the states (x, x_del), ``(batch, critic_dim)``, detached."""

    def value(self, critic: CriticNet, x: torch.Tensor) -> torch.Tensor | None:
        return None

    def action_target(
        self, critic: CriticNet | None, model: ModelNet, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor
    ) -> torch.Tensor:
        """u_i(k) = −½ R⁻¹ (∂x̂(k+1)/∂u(k))ᵀ λ̂_i(x̂(k+1)), eqs. (11), (28), ``(batch, m)``.

        B + ΔB is unknown to the controller: ∂x̂(k+1)/∂u comes from the model by one batched
        vector-Jacobian product, at the action's current output ``u``.
        """
        u = u.detach().requires_grad_(True)
        with torch.enable_grad():
            x_next = model(x, x_del, u)
            lam_next = self.costate(critic, x_next.detach())
            (dxdu_T_lam,) = torch.autograd.grad(x_next, u, grad_outputs=lam_next)
        return (-0.5 * dxdu_T_lam @ self.R_inv.T).detach()  # eq. (28)

    def stage_cost(self, x: torch.Tensor, u: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        """U(k) = xᵀQx + uᵀRu − γ² x(k−τ)ᵀx(k−τ), eq. (2), ``(batch,)``."""
        return ((x @ self.Q) * x).sum(-1) + ((u @ self.R) * u).sum(-1) - self.gamma2 * (x_del * x_del).sum(-1)


def derivative_mode(value: str, key: str) -> str:
    """``partial`` (eq. (26) as printed: u held fixed) or ``total`` (adds the ∂u/∂x(k) path)."""
    return one_of(value, key, ("partial", "total"))
