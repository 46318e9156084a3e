"""Iterative Heuristic Dynamic Programming of the paper's reference [17]: the critic outputs V."""

from __future__ import annotations

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.networks import ActionNet, CriticNet, ModelNet


class HDP(ADPAlgorithm):
    """Scalar critic V̂(x(k)) trained towards V_{i+1}(x(k)) = U(k) + V̂_i(x̂(k+1)), eq. (12),

    with U(k) = x(k)ᵀQx(k) + u_i(k)ᵀRu_i(k) − γ² x(k−τ)ᵀx(k−τ). The action target is the same
    as DHP's with λ̂_i(x̂(k+1)) = ∂V̂_i/∂x̂(k+1) by autograd.
    """

    name = "hdp"
    change_name = "value_change"

    def critic_dim(self, n: int) -> int:
        return 1

    def costate(self, critic: CriticNet | None, x: torch.Tensor) -> torch.Tensor:
        if critic is None:
            return torch.zeros_like(x)
        x = x.detach().requires_grad_(True)
        with torch.enable_grad():
            (lam,) = torch.autograd.grad(critic(x).sum(), x)
        return lam.detach()

    def critic_target(
        self,
        critic: CriticNet | None,
        model: ModelNet,
        action: ActionNet,
        x: torch.Tensor,
        x_del: torch.Tensor,
    ) -> torch.Tensor:
        with torch.no_grad():
            u = action(x, x_del)
            V_next = 0.0 if critic is None else critic(model(x, x_del, u)).squeeze(-1)
            return (self.stage_cost(x, u, x_del) + V_next).unsqueeze(-1)  # eq. (12)

    def value(self, critic: CriticNet, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return critic(x).squeeze(-1)
