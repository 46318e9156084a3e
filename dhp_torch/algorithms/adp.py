"""What DHP and HDP share: the action target (28)/(11) and the interface the trainer iterates.

The trainer (:mod:`dhp_torch.trainer`) runs one loop for both algorithms; an algorithm says only
what the paper makes it differ in: what the critic outputs, how its target is formed, and how the
costate λ̂_i = ∂V̂_i/∂(critic input) at the next state is read off it.

Both work on a :class:`~dhp_torch.sampling.StateBatch` (windows of the trajectory with the delay
τ(k) of each state) through a :class:`~dhp_torch.state.StateView` (``algo.state``): the paper's
x(k) / [x(k), x(k−τ(k))], or the delay window z(k) = [x(k), …, x(k−b)]. Inside the targets the next
state is x̂(k+1) = model(x(k), x(k−τ(k)), u(k)) shifted into the window (eq. (24)). Every tensor has a
leading member dimension (``(members, batch, …)``) so that an ensemble is one batched computation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import torch

from dhp_torch.config import one_of
from dhp_torch.delays import DelaySchedule
from dhp_torch.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import Plant
from dhp_torch.state import build_state, delayed, shift


class Step(NamedTuple):
    """One step of the model from a batch of windows (all ``(members, batch, ·)``)."""

    x: torch.Tensor
    x_del: torch.Tensor
    u: torch.Tensor
    x_next: torch.Tensor
    next_input: torch.Tensor
    """The critic's input at the next state, read off z(k+1) = [x̂(k+1), x(k), …]."""


class ADPAlgorithm(ABC):
    """An iterative ADP algorithm on a frozen model network.

    Parameters
    ----------
    plant
        Gives Q, R, γ² and the stage cost U(k) of eq. (2) (:meth:`Plant.cost_terms`).
    delay
        The training delay schedule: its bound b sizes the window.
    state
        ``current`` (the paper) or ``window`` (:mod:`dhp_torch.state`).
    window
        b of the window view; default the training delay's bound.
    derivative
        ``partial`` (eq. (26) as printed: u_i held fixed, exact when u_i minimises the Hamiltonian) or
        ``total`` (adds the path through u_i = û(x(k)) into U and the model).

    Required
    --------
    ``critic_dim``: the critic's output size. ``costate(critic, f)``: λ̂ = ∂V̂/∂f at critic inputs f,
    detached. ``critic_target(critic, model, action, batch)``: the regression target of the next critic
    from the current one (``critic=None`` stands for V_0 = 0).

    Optional
    --------
    ``value(critic, f)``: V̂(f) where the critic gives it (HDP), else ``None``. ``change_name``: how the
    trainer labels ‖critic_{i+1} − critic_i‖. ``fit_offset``: the critic fit has a free output constant
    that the next iteration drops (relative value iteration, HDP).
    """

    name: str
    change_name: str = "critic_change"
    fit_offset: bool = False

    def __init__(
        self,
        plant: Plant,
        delay: DelaySchedule,
        state: str = "current",
        window: int | None = None,
        derivative: str = "partial",
    ) -> None:
        self.Q, self.R, self.gamma2 = plant.Q, plant.R, plant.gamma2
        self.R_inv = torch.linalg.inv(plant.R)
        self.stage_cost = plant.cost_terms  # U(k) of eq. (2): the one place that computes it
        self.box_u = plant.box_u
        self.view = build_state(state, plant.n, delay.bound, window)
        self.derivative = one_of(derivative, "algo.derivative", ("partial", "total"))
        self.window_len = max(self.view.history_len, delay.bound) + 1
        """L, the length of the training windows: the view's and x(k−τ(k))'s for every τ(k) ≤ b."""

    @property
    @abstractmethod
    def critic_dim(self) -> int: ...

    @abstractmethod
    def costate(self, critic: CriticNet | None, f: torch.Tensor) -> torch.Tensor:
        """λ̂_i(f) ``(..., critic_in)``, detached; zero for ``critic=None`` (V_0 = 0)."""

    @abstractmethod
    def critic_target(
        self, critic: CriticNet | None, model: ModelNet, action: ActionNet, batch
    ) -> torch.Tensor:
        """Target of critic_{i+1} at the batch's states, ``(members, batch, critic_dim)``, detached."""

    def value(self, critic: CriticNet, f: torch.Tensor) -> torch.Tensor | None:
        return None

    def step(
        self, model: ModelNet, action: ActionNet | None, window: torch.Tensor, tau: torch.Tensor, u=None
    ) -> Step:
        """x(k), x(k−τ(k)), u(k) = û (or the given ``u``; u_0 = 0 for ``action=None``), x̂(k+1) and the
        critic's next input."""
        x, x_del = window[..., 0, :], delayed(window, tau)
        if u is None and action is None:
            u = x.new_zeros(*x.shape[:-1], model.m)
        elif u is None:
            u = action(self.view.action_input(window, x_del))
            if self.derivative == "partial":
                u = u.detach()
        x_next = model(x, x_del, u)
        return Step(x, x_del, u, x_next, self.view.critic_input(shift(window, x_next)))

    def costate_graph(self, critic: CriticNet, f: torch.Tensor) -> torch.Tensor:
        """λ̂_i(f) as a differentiable function of f (for Newton steps on eq. (28)); DHP: the critic."""
        return critic(f)

    def action_solution(
        self, critic: CriticNet | None, model: ModelNet, batch, u: torch.Tensor, steps: int = 5
    ) -> torch.Tensor:
        """u_i(k) solving eq. (28) at every state: u = −½ R⁻¹ (∂x̂(k+1)/∂u)ᵀ λ̂_i(x̂(k+1; u)).

        The right-hand side depends on u through x̂(k+1), so u_i is the root of
        g(u) = u + ½ R⁻¹ (∂x̂/∂u)ᵀ λ̂_i(x̂(k+1; u)), the stationarity condition of
        uᵀRu + V̂_i(x̂(k+1; u)) (eq. (11)). ``steps`` Newton steps from ``u`` (the action network's
        output), batched over members and states: each state's m × m Jacobian of g comes from m
        backward passes. Where that Jacobian is not safely invertible (a non-convex V̂_i) the step
        is the plain fixed-point step u ← u − g(u). The solution is kept in the input box
        ±``plant.box_u`` where the model network was identified: beyond it x̂(k+1) is extrapolation, and
        a step that leaves it would feed the critic and the action from states the model never saw.
        V_0 = 0 gives u_0 = 0 (eq. (8)).
        """
        if critic is None:
            return torch.zeros_like(u)
        window, tau = batch.window.detach(), batch.tau
        u = u.detach()
        m = u.shape[-1]
        eye = torch.eye(m, dtype=u.dtype)
        for _ in range(steps):
            u = u.requires_grad_(True)
            with torch.enable_grad():
                s = self.step(model, None, window, tau, u=u)
                lam_next = self.costate_graph(critic, s.next_input)
                (dxdu_T_lam,) = torch.autograd.grad(s.next_input, u, grad_outputs=lam_next, create_graph=True)
                g = u + 0.5 * dxdu_T_lam @ self.R_inv.T
                rows = [torch.autograd.grad(g[..., j].sum(), u, retain_graph=j < m - 1)[0] for j in range(m)]
            Jg = torch.stack(rows, dim=-2).detach()  # (…, m, m): ∂g_j/∂u
            g = g.detach()
            if m == 1:
                step = g / Jg[..., 0].clamp_min(1.0)  # Jg ≥ 1 where V̂_i is convex
            else:
                step = torch.linalg.solve(Jg + 1e-9 * eye, g.unsqueeze(-1)).squeeze(-1)
                step = torch.where(torch.isfinite(step).all(-1, keepdim=True), step, g)
            u = torch.maximum(torch.minimum(u - step, self.box_u), -self.box_u).detach()
        return u

    def action_target(
        self, critic: CriticNet | None, model: ModelNet, batch, u: torch.Tensor
    ) -> torch.Tensor:
        """u_i(k) = −½ R⁻¹ (∂x̂(k+1)/∂u(k))ᵀ λ̂_i(x̂(k+1)), eqs. (11), (28), ``(members, batch, m)``.

        B + ΔB is unknown to the controller: ∂x̂(k+1)/∂u comes from the model by one batched
        vector-Jacobian product, at the action's current output ``u``. In the window view only the
        newest block of z(k+1) depends on u(k).
        """
        u = u.detach().requires_grad_(True)
        with torch.enable_grad():
            s = self.step(model, None, batch.window.detach(), batch.tau, u=u)
            lam_next = self.costate(critic, s.next_input.detach())
            (dxdu_T_lam,) = torch.autograd.grad(s.next_input, u, grad_outputs=lam_next)
        return (-0.5 * dxdu_T_lam @ self.R_inv.T).detach()  # eq. (28)
