"""Iterative Heuristic Dynamic Programming of the paper's reference [17]: the critic outputs V."""

from __future__ import annotations

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.state import delayed
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, at_delay
from dhp_torch.plants import Plant


class HDP(ADPAlgorithm):
    """Scalar critic V̂ trained towards V_{i+1} = U(k) + V̂_i(x̂(k+1)), eq. (12),

    with U(k) = x(k)ᵀQx(k) + u_i(k)ᵀRu_i(k) − γ² x(k−τ)ᵀx(k−τ). The action target is the same as
    DHP's with λ̂_i = ∂V̂_i/∂(critic input) by autograd.

    In the paper's view the critic sees x(k) only, but U(k) also depends on x(k−τ(k)): the regression
    then fits E[U | x(k)] + …, whose x(k−τ)-part (−γ² E‖x(k−τ)‖², the spread of uᵀRu and V̂_i over
    x(k−τ)) has a non-zero value at x(k) = 0 that the anchored critic (V̂(0) = 0) cannot represent.
    With ``offset=True`` (default) the fit has a free output constant c, V̂_{i+1} + c ≈ target, and
    the next iteration drops c: relative value iteration with V̂(0) = 0 as reference, which leaves the
    policy (it reads only ∂V̂/∂x) and the fixed point of the x-dependent part untouched.

    Parameters
    ----------
    offset
        Fit a free output constant (relative value iteration); ``False`` is the plain regression.
    planning
        ``uncertainty``, ``draws``, ``distribution``, ``adversary_steps``, ``draw_seed`` of
        :class:`~dhp_torch.algorithms.adp.ADPAlgorithm`: with ``expected`` the target is
        U + E_F[V̂_i(x̂(k+1; F))], with ``worst_case`` U + V̂_i(x̂(k+1; F*)) at the adversary's F*.
    """

    name = "hdp"
    change_name = "value_change"

    def __init__(
        self,
        plant: Plant,
        delay: DelaySchedule,
        state: str = "current",
        window: int | None = None,
        derivative: str = "partial",
        offset: bool = True,
        **planning,
    ) -> None:
        super().__init__(plant, delay, state, window, derivative, **planning)
        self.fit_offset = bool(offset)

    @property
    def critic_dim(self) -> int:
        return 1

    def costate(
        self, critic: CriticNet | None, f: torch.Tensor, tau: torch.Tensor | None = None
    ) -> torch.Tensor:
        if critic is None:
            return torch.zeros_like(f)
        f = f.detach().requires_grad_(True)
        with torch.enable_grad():
            (lam,) = torch.autograd.grad(at_delay(critic, f, tau).sum(), f)
        return lam.detach()

    def costate_graph(
        self, critic: CriticNet, f: torch.Tensor, tau: torch.Tensor | None = None
    ) -> torch.Tensor:
        (lam,) = torch.autograd.grad(at_delay(critic, f, tau).sum(), f, create_graph=True)
        return lam

    def critic_target(
        self, critic: CriticNet | None, model: ModelNet, action: ActionNet, batch
    ) -> torch.Tensor:
        with torch.no_grad():
            u = self.policy(action, batch.window, delayed(batch.window, batch.tau), batch.tau)
            F, weights = self.plan(critic, model, batch.window, batch.tau, u)
            s = self.step(model, action, batch.window, batch.tau, u=u, F=F, weights=weights)
            V_next = 0.0 if critic is None else s.mean(at_delay(critic, s.next_input, s.tau).squeeze(-1))
            return (self.stage_cost(s.x, s.u, s.x_del) + V_next).unsqueeze(-1)  # eq. (12)

    def value(self, critic: CriticNet, f: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return critic(f).squeeze(-1)
