"""The look-ahead costate ``algo.costate=lookahead``: what eq. (26) leaves out of ∂V/∂x(k).

x(k) is used twice: at its own step, and as the delayed state of step m = k + τ(k). Eq. (26) as
printed keeps the first use only; the look-ahead adds the second:

    λ_{i+1}(k) = (26) + [τ(k) ≥ 1] (−2γ² x(k) + (∂x̂(m+1)/∂x(m−τ))ᵀ λ̂_i(m+1)),

with z(m) from a τ(k)-step look-ahead of u_i on the model (the delay taken to stay τ(k), u_i and the
look-ahead's own states held fixed: the partial derivative of eq. (26)). In the window view this is
block 0 of the window's exact target, its older blocks unrolled along the trajectory
(λ_j(z(k)) = λ_{j+1}(z(k+1)) for 1 ≤ j < τ) instead of learned. A member of
:data:`dhp_torch.algorithms.dhp.COSTATES`.
"""

from __future__ import annotations

import torch

from dhp_torch.algorithms.dhp import COSTATES, DHP, CurrentCostate
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.state import delayed, shift
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet


@COSTATES.register("lookahead")
class LookaheadCostate(CurrentCostate):
    """∂V/∂x(k) with x(k)'s later use as a delayed state; it plans on the model network alone."""

    def check(self, algorithm: DHP, own: str) -> None:
        super().check(algorithm, own)
        key, mode = "algo.costate", algorithm.planning.mode
        if algorithm.planning.active:
            raise ConfigError(
                key, f"lookahead plans on the model network alone: needs uncertainty=none, got {mode}"
            )
        if algorithm.derivative != "partial":
            raise ConfigError(key, "lookahead holds u_i fixed along the look-ahead: needs derivative=partial")

    def reach(self, algorithm: DHP, model: ModelNet, action: ActionNet | None, batch) -> torch.Tensor:
        """The largest |x| of the look-ahead's x̂(k+1) … x̂(m+1) per state."""
        at_m, peak = ahead(algorithm, model, action, batch)
        with torch.no_grad():
            x_end = algorithm.step(model, action, at_m, batch.tau).x_next  # x̂(m+1), whose λ̂_i is read
        return torch.maximum(peak, x_end.abs())

    def target(
        self, algorithm: DHP, critic: CriticNet | None, model: ModelNet, action: ActionNet | None, batch
    ) -> torch.Tensor:
        """∂/∂x(k) of U(k) + ⟨z(k+1), λ̂_i⟩ + [τ ≥ 1](U(m) + ⟨z(m+1), λ̂_i⟩), x(k) held in its two places
        (its own step's x(k), and the delayed state of step m = k + τ(k)) and everything else fixed."""
        window, tau = batch.window.detach(), batch.tau
        at_m, _ = ahead(algorithm, model, action, batch)
        x = window[..., 0, :].clone().requires_grad_(True)
        slot = (torch.arange(window.shape[-2]) == tau[..., None]).to(x.dtype)[..., None]  # entry τ(k) of z(m)
        later = (tau >= 1).to(x.dtype)  # τ(k) = 0: x(k) is its own step's delayed state, in (26) already
        with torch.enable_grad():
            total = x.new_zeros(())
            for w, weight in (
                (torch.cat((x.unsqueeze(-2), window[..., 1:, :]), dim=-2), torch.ones_like(later)),
                (at_m + slot * (x - x.detach()).unsqueeze(-2), later),  # x(k) where z(m) holds it
            ):
                u = algorithm.policy(action, w.detach(), delayed(w.detach(), tau), tau)  # u_i fixed (partial)
                s = algorithm.step(model, action, w, tau, u=u)
                lam = algorithm.costate(critic, s.next_input.detach(), tau)
                use = algorithm.stage_cost(s.x, s.u, s.x_del) + (s.next_input * lam).sum(-1)
                total = total + (weight * use).sum()
            (grad,) = torch.autograd.grad(total, x)
        return grad.detach()


def ahead(
    algorithm: DHP, model: ModelNet, action: ActionNet | None, batch
) -> tuple[torch.Tensor, torch.Tensor]:
    """The look-ahead of each state, τ(k) steps of u_i on the model under τ(k), detached: its window
    z(k+τ(k)) ``(E, B, L, n)`` (where x(k) sits at entry τ(k)) and the largest |x| it visits, over
    x̂(k+1) … x̂(k+τ(k)) ``(E, B, n)`` (zeros for τ(k) = 0)."""
    window, tau = batch.window.detach(), batch.tau
    with torch.no_grad():
        w, at_m, peak = window, window, torch.zeros_like(window[..., 0, :])
        for j in range(1, int(tau.max()) + 1):
            x_next = algorithm.step(model, action, w, tau).x_next
            w = shift(w, x_next)
            at_m = torch.where((tau == j)[..., None, None], w, at_m)
            peak = torch.where((tau >= j)[..., None], torch.maximum(peak, x_next.abs()), peak)
    return at_m, peak
