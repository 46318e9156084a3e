"""Iterative Dual Heuristic Programming (Sections 3-4): the critic outputs λ = ∂V/∂x."""

from __future__ import annotations

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm, derivative_mode
from dhp_torch.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import Plant


class DHP(ADPAlgorithm):
    """Critic λ̂(x(k)) ≈ ∂V/∂x(k), eq. (25), trained towards eq. (26):

        λ_{i+1}(x(k)) = 2Q x(k) + (∂x̂(k+1)/∂x(k))ᵀ λ̂_i(x̂(k+1)),

    with x̂(k+1) = model(x(k), x(k−τ), u_i(k)). The γ² term does not depend on x(k) and drops out.

    Parameters
    ----------
    derivative
        ``partial`` (default, eq. (26) as printed: u_i held fixed, exact when u_i minimises the
        Hamiltonian) or ``total`` (adds 2(∂u/∂x)ᵀRu and the path through u into the model).
    """

    name = "dhp"
    change_name = "lambda_change"

    def __init__(self, plant: Plant, derivative: str = "partial") -> None:
        super().__init__(plant)
        self.derivative = derivative_mode(derivative, "algo.derivative")

    def critic_dim(self, n: int) -> int:
        return n

    def costate(self, critic: CriticNet | None, x: torch.Tensor) -> torch.Tensor:
        if critic is None:
            return torch.zeros_like(x)
        with torch.no_grad():
            return critic(x)

    def critic_target(
        self,
        critic: CriticNet | None,
        model: ModelNet,
        action: ActionNet,
        x: torch.Tensor,
        x_del: torch.Tensor,
    ) -> torch.Tensor:
        x = x.detach().requires_grad_(True)
        with torch.enable_grad():
            u = action(x, x_del)
            if self.derivative == "partial":
                u = u.detach()
            x_next = model(x, x_del, u)
            lam_next = self.costate(critic, x_next.detach())
            # (∂x̂(k+1)/∂x(k))ᵀ λ̂_i as one batched vector-Jacobian product (rows are independent)
            s = (x_next * lam_next).sum()
            if self.derivative == "total":
                s = s + ((u @ self.R) * u).sum()
            (vjp,) = torch.autograd.grad(s, x)
        return (2.0 * x @ self.Q.T + vjp).detach()  # eq. (26)
