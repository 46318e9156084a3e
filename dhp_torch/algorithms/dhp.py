"""Iterative Dual Heuristic Programming (Sections 3-4): the critic outputs λ = ∂V/∂(its input)."""

from __future__ import annotations

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.config import ConfigError
from dhp_torch.core.registry import Family
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.state import WindowState, delayed
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, at_delay
from dhp_torch.plants import Plant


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

    ``costate`` (``algo.costate``) says what the critic learns, a member of :data:`COSTATES`.
    ``window`` (the window view's default): ∂V/∂z(k), all n(b+1) entries, by the window target above.
    ``current`` (the paper's view's, and an option of the window view): ∂V/∂x(k) only, towards eq. (26)
    as printed; in the window view the critic still reads z(k), and its target is block 0 of the window
    target with λ̂_i zero on the older states. Research costates (``lookahead``) register from
    :mod:`dhp_torch.variants`.
    """

    name = "dhp"
    change_name = "lambda_change"

    def __init__(self, plant: Plant, delay: DelaySchedule, *, costate: str | None = None, **settings) -> None:
        super().__init__(plant, delay, **settings)
        own = "window" if isinstance(self.view, WindowState) else "current"  # the view's own, the default
        self.costate_of = costate or own
        self.costate_rule: Costate = COSTATES.get(self.costate_of)()
        self.costate_rule.check(self, own)

    @property
    def critic_dim(self) -> int:
        return self.costate_rule.critic_dim(self)

    def costate(
        self, critic: CriticNet | None, f: torch.Tensor, tau: torch.Tensor | None = None
    ) -> torch.Tensor:
        if critic is None:
            return torch.zeros_like(f)
        with torch.no_grad():
            return self.costate_graph(critic, f, tau)

    def costate_graph(
        self, critic: CriticNet, f: torch.Tensor, tau: torch.Tensor | None = None
    ) -> torch.Tensor:
        """λ̂_i(f) laid over the critic's input f: a window critic of ∂V/∂x(k) (``current``, ``lookahead``)
        fills f's first n entries and zeros the older states, which u(k) does not move (eq. (28) reads
        block 0 only)."""
        lam = at_delay(critic, f, tau)
        return torch.nn.functional.pad(lam, (0, f.shape[-1] - lam.shape[-1]))

    def critic_target(
        self, critic: CriticNet | None, model: ModelNet, action: ActionNet, batch
    ) -> torch.Tensor:
        return self.costate_rule.target(self, critic, model, action, batch)

    def reach(self, model: ModelNet, action: ActionNet | None, batch) -> torch.Tensor | None:
        return self.costate_rule.reach(self, model, action, batch)

    def window_target(
        self, critic: CriticNet | None, model: ModelNet, action: ActionNet | None, batch
    ) -> torch.Tensor:
        """The gradient of U(k) + ⟨z(k+1), λ̂_i(z(k+1))⟩ (λ̂_i held fixed) with respect to the window,
        as the critic reads it, ``(members, batch, critic_dim)``: eq. (26); ``current`` takes block 0."""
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
        return self.view.critic_input(grad).detach()[..., : self.critic_dim]  # eq. (26); current: block 0


COSTATES: Family[type[Costate]] = Family("algo.costate")
"""What a DHP critic learns (``algo.costate``): the core's ``window`` and ``current``; research
costates (``lookahead``) register from :mod:`dhp_torch.variants` (:mod:`dhp_torch.core.registry`)."""


class Costate:
    """A member of :data:`COSTATES`: the critic's output size, its regression target and how far the
    target reads beyond x̂(k+1). The base is the paper's: the window target read as the view gives it."""

    def check(self, algorithm: DHP, own: str) -> None:
        """Refuse settings this costate cannot serve (``own``: the view's own costate)."""
        algorithm.view.columns.check_costate(algorithm.view, algorithm.costate_of, own)

    def critic_dim(self, algorithm: DHP) -> int:
        """The critic's output size: λ̂ over all of the critic's input."""
        return algorithm.view.critic_in

    def target(
        self, algorithm: DHP, critic: CriticNet | None, model: ModelNet, action: ActionNet | None, batch
    ) -> torch.Tensor:
        """The regression target of critic_{i+1}, ``(members, batch, critic_dim)``, detached."""
        return algorithm.window_target(critic, model, action, batch)

    def reach(self, algorithm: DHP, model: ModelNet, action: ActionNet | None, batch) -> torch.Tensor | None:
        """Per state the largest |x| the target reads beyond x̂(k+1) (``None``: one step)."""
        return None


@COSTATES.register("window")
class WindowCostate(Costate):
    """∂V/∂z(k), all n(b+1) entries of the window view's z(k): the window view's own costate."""

    def check(self, algorithm: DHP, own: str) -> None:
        if not isinstance(algorithm.view, WindowState):
            raise ConfigError(
                "algo.costate", "window is the window view's costate (algo.state=window); use current"
            )
        super().check(algorithm, own)


@COSTATES.register("current")
class CurrentCostate(Costate):
    """∂V/∂x(k), eq. (26) as printed: the paper's view's own; a window critic reads z(k) and learns the
    window target's block 0."""

    def critic_dim(self, algorithm: DHP) -> int:
        return algorithm.view.n if isinstance(algorithm.view, WindowState) else algorithm.view.critic_in
