"""Iterative Dual Heuristic Programming (Sections 3-4): the critic outputs λ = ∂V/∂(its input)."""

from __future__ import annotations

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.networks import ActionNet, CriticNet, ModelNet, at_delay
from dhp_torch.state import delayed


class DHP(ADPAlgorithm):
    """Critic λ̂ ≈ ∂V/∂x(k) (eq. (25)) or ∂V/∂z(k) (window view), trained towards eq. (26):

        λ_{i+1}(x(k)) = 2Q x(k) + (∂x̂(k+1)/∂x(k))ᵀ λ̂_i(x̂(k+1)),

    with x̂(k+1) = model(x(k), x(k−τ(k)), u_i(k)). In the paper's view the γ² term does not depend on
    x(k) and drops out (unless τ(k) = 0, where x(k−τ) is x(k)). In the window view the target is taken on
    z(k) = [x(k), …, x(k−b)]:

        λ_{i+1}(z(k)) = ∂U/∂z(k) + (∂z(k+1)/∂z(k))ᵀ λ̂_i(z(k+1)),

    where ∂U/∂z holds 2Q x(k) in block 0 and −2γ² x(k−τ(k)) in block τ(k), and z(k+1) is the shifted
    window. Both are one batched vector-Jacobian product through the frozen model: the gradient of
    U + ⟨z(k+1), λ̂_i(z(k+1))⟩ (λ̂_i held fixed) with respect to the window.

    With ``uncertainty=expected`` the second term is E_F[(∂z(k+1)/∂z(k))ᵀ λ̂_i(z(k+1; F))], the weighted
    mean over the M next states z(k+1; F_j) (the VJP of U + Σ_j w_j ⟨z_j(k+1), λ̂_i(z_j(k+1))⟩); with
    ``worst_case`` it is taken at the adversary's F, held fixed (the envelope theorem).
    """

    name = "dhp"
    change_name = "lambda_change"

    @property
    def critic_dim(self) -> int:
        return self.view.critic_in

    def costate(
        self, critic: CriticNet | None, f: torch.Tensor, tau: torch.Tensor | None = None
    ) -> torch.Tensor:
        if critic is None:
            return torch.zeros_like(f)
        with torch.no_grad():
            return at_delay(critic, f, tau)

    def critic_target(
        self, critic: CriticNet | None, model: ModelNet, action: ActionNet, batch
    ) -> torch.Tensor:
        window = batch.window.detach().requires_grad_(True)
        with torch.enable_grad():
            u = self.policy(action, window, delayed(window, batch.tau), batch.tau)
            F, weights = self.plan(critic, model, window, batch.tau, u)
            s = self.step(model, action, window, batch.tau, u=u, F=F, weights=weights)
            lam_next = self.costate(critic, s.next_input.detach(), s.tau)
            inner = s.next_input * lam_next
            inner = inner.sum() if s.weights is None else s.mean(inner.sum(-1)).sum()
            total = self.stage_cost(s.x, s.u, s.x_del).sum() + inner
            (grad,) = torch.autograd.grad(total, window)
        return self.view.critic_input(grad).detach()  # eq. (26)
