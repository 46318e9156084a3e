"""Iterative Dual Heuristic Programming (Sections 3-4): the critic outputs λ = ∂V/∂(its input)."""

from __future__ import annotations

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.config import ConfigError, one_of
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.state import WindowState, delayed, shift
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

    ``costate`` (``algo.costate``) says what the critic learns. ``window`` (the window view's default):
    ∂V/∂z(k), all n(b+1) entries, by the window target above. ``current`` (the paper's view's, and an
    option of the window view): ∂V/∂x(k) only, towards eq. (26) as printed; in the window view the critic
    still reads z(k), and its target is block 0 of the window target with λ̂_i zero on the older states.
    ``lookahead``: ∂V/∂x(k) with what eq. (26) leaves out, x(k)'s later use as the delayed state of step
    m = k + τ(k):

        λ_{i+1}(k) = (26) + [τ(k) ≥ 1] (−2γ² x(k) + (∂x̂(m+1)/∂x(m−τ))ᵀ λ̂_i(m+1)),

    with z(m) from a τ(k)-step look-ahead of u_i on the model (the delay taken to stay τ(k), u_i and the
    look-ahead's own states held fixed: the partial derivative of eq. (26)). In the window view this is
    block 0 of the window's exact target, its older blocks unrolled along the trajectory
    (λ_j(z(k)) = λ_{j+1}(z(k+1)) for 1 ≤ j < τ) instead of learned.
    """

    name = "dhp"
    change_name = "lambda_change"

    def __init__(self, plant: Plant, delay: DelaySchedule, *, costate: str | None = None, **settings) -> None:
        super().__init__(plant, delay, **settings)
        key, window_view = "algo.costate", isinstance(self.view, WindowState)
        own = "window" if window_view else "current"  # the view's own costate, the default
        self.costate_of = one_of(costate or own, key, ("window", "current", "lookahead"))
        if self.costate_of == "window" and not window_view:
            raise ConfigError(key, "window is the window view's costate (algo.state=window); use current")
        if self.view.phase and self.costate_of != own:
            raise ConfigError(
                key, f"needs algo.phase=0 (no clock in a costate of x(k)), got {self.view.phase}"
            )
        if self.lookahead:
            mode = self.planning.mode
            if self.planning.active:
                raise ConfigError(
                    key, f"lookahead plans on the model network alone: needs uncertainty=none, got {mode}"
                )
            if self.derivative != "partial":
                raise ConfigError(
                    key, "lookahead holds u_i fixed along the look-ahead: needs derivative=partial"
                )

    @property
    def lookahead(self) -> bool:
        """Whether the target adds x(k)'s later use as a delayed state (``algo.costate=lookahead``)."""
        return self.costate_of == "lookahead"

    @property
    def critic_dim(self) -> int:
        if self.costate_of != "window" and isinstance(self.view, WindowState):
            return self.view.n  # ∂V/∂x(k), read off the window
        return self.view.critic_in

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
        if self.lookahead:
            return self._lookahead_target(critic, model, action, batch)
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

    def ahead(self, model: ModelNet, action: ActionNet | None, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """The look-ahead of each state, τ(k) steps of u_i on the model under τ(k), detached:
        its window z(k+τ(k)) ``(E, B, L, n)`` (where x(k) sits at entry τ(k)) and the largest |x| it
        visits, over x̂(k+1) … x̂(k+τ(k)) ``(E, B, n)`` (zeros for τ(k) = 0)."""
        window, tau = batch.window.detach(), batch.tau
        with torch.no_grad():
            w, at_m, peak = window, window, torch.zeros_like(window[..., 0, :])
            for j in range(1, int(tau.max()) + 1):
                x_next = self.step(model, action, w, tau).x_next
                w = shift(w, x_next)
                at_m = torch.where((tau == j)[..., None, None], w, at_m)
                peak = torch.where((tau >= j)[..., None], torch.maximum(peak, x_next.abs()), peak)
        return at_m, peak

    def reach(self, model: ModelNet, action: ActionNet | None, batch) -> torch.Tensor | None:
        """The largest |x| of the look-ahead's x̂(k+1) … x̂(m+1) per state (``None`` without a look-ahead)."""
        if not self.lookahead:
            return None
        at_m, peak = self.ahead(model, action, batch)
        with torch.no_grad():
            x_end = self.step(model, action, at_m, batch.tau).x_next  # x̂(m+1), whose λ̂_i the target reads
        return torch.maximum(peak, x_end.abs())

    def _lookahead_target(
        self, critic: CriticNet | None, model: ModelNet, action: ActionNet | None, batch
    ) -> torch.Tensor:
        """∂/∂x(k) of U(k) + ⟨z(k+1), λ̂_i⟩ + [τ ≥ 1](U(m) + ⟨z(m+1), λ̂_i⟩), x(k) held in its two places
        (its own step's x(k), and the delayed state of step m = k + τ(k)) and everything else fixed."""
        window, tau = batch.window.detach(), batch.tau
        at_m, _ = self.ahead(model, action, batch)
        x = window[..., 0, :].clone().requires_grad_(True)
        slot = (torch.arange(window.shape[-2]) == tau[..., None]).to(x.dtype)[..., None]  # entry τ(k) of z(m)
        later = (tau >= 1).to(x.dtype)  # τ(k) = 0: x(k) is its own step's delayed state, in (26) already
        with torch.enable_grad():
            total = x.new_zeros(())
            for w, weight in (
                (torch.cat((x.unsqueeze(-2), window[..., 1:, :]), dim=-2), torch.ones_like(later)),
                (at_m + slot * (x - x.detach()).unsqueeze(-2), later),  # x(k) where z(m) holds it
            ):
                u = self.policy(action, w.detach(), delayed(w.detach(), tau), tau)  # u_i fixed (partial)
                s = self.step(model, action, w, tau, u=u)
                lam = self.costate(critic, s.next_input.detach(), tau)
                use = self.stage_cost(s.x, s.u, s.x_del) + (s.next_input * lam).sum(-1)
                total = total + (weight * use).sum()
            (grad,) = torch.autograd.grad(total, x)
        return grad.detach()
