"""What DHP and HDP share: the action target (28)/(11) and the interface the trainer iterates.

The trainer (:mod:`dhp_torch.training.trainer`) runs one loop for both algorithms; an algorithm says only
what the paper makes it differ in: what the critic outputs, how its target is formed, and how the
costate λ̂_i = ∂V̂_i/∂(critic input) at the next state is read off it.

Both work on a :class:`~dhp_torch.dynamics.sampling.StateBatch` (windows of the trajectory with the delay
τ(k) of each state) through a :class:`~dhp_torch.dynamics.state.StateView` (``algo.state``): the paper's
x(k) / [x(k), x(k−τ(k))], or the delay window z(k) = [x(k), …, x(k−b)]. Inside the targets the next
state is x̂(k+1) = model(x(k), x(k−τ(k)), u(k)) shifted into the window (eq. (24)). Every tensor has a
leading member dimension (``(members, batch, …)``) so that an ensemble is one batched computation.

With ``algo.uncertainty=expected|worst_case`` (:mod:`dhp_torch.algorithms.uncertainty`) the next state
inside the targets adds the plant's structured term H F g(x(k), x(k−τ), u(k)) to the model's, with F
drawn (expected: the targets are averaged over M values of F per state) or chosen by an adversary
(worst case); ``none`` is the paper's certainty equivalence. With ``ensemble`` the next states are the
sigma points of the model ensemble's predictive law (:mod:`dhp_torch.models.ensemble`), averaged as F's are.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from typing import NamedTuple

import torch

from dhp_torch.algorithms.uncertainty import PlanningUncertainty, average
from dhp_torch.config import one_of
from dhp_torch.core.registry import Family
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.state import build_state, delayed, given_omega, shift
from dhp_torch.models.ensemble import ModelEnsemble
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, at_delay
from dhp_torch.models.parts import ONE
from dhp_torch.plants import Plant


class Step(NamedTuple):
    """One step of the model from a batch of windows (all ``(members, batch, ·)``)."""

    x: torch.Tensor
    x_del: torch.Tensor
    u: torch.Tensor
    x_next: torch.Tensor
    next_input: torch.Tensor
    """The critic's input at the next state, read off z(k+1) = [x̂(k+1), x(k), …]."""
    weights: torch.Tensor | None = None
    """With F: the M weights of the next states, which are folded into the batch, ``(members, batch·M, ·)``
    (state-major); ``None``: one next state per state."""
    tau: torch.Tensor | None = None
    """τ at the next states, ``(members, batch[·M])``: the state's own τ(k), the delay a critic with a
    linear part per delay continues under (a plant whose delay stays what it is)."""

    def mean(self, values: torch.Tensor) -> torch.Tensor:
        """The weighted mean over the M next states of each state, ``(E, B·M, …)`` → ``(E, B, …)``."""
        return values if self.weights is None else average(values, self.weights)


WEIGHINGS: Family[type[Weighing]] = Family("algo.critic.per_delay")
"""Where the action's u(k) is weighed in eq. (28) beside a critic with a linear part per delay
(``algo.critic.per_delay``): the variant :mod:`dhp_torch.variants.per_delay` registers ``over_delays``."""


class Weighing:
    """Where eq. (28) weighs u(k): at the states themselves, each under its own τ(k) (the paper's)."""

    def states(self, window: torch.Tensor, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The windows and delays at which u(k) is weighed."""
        return window, tau

    def spread(self, u: torch.Tensor) -> torch.Tensor:
        """u of each state at each of its weighed rows."""
        return u

    def mean(self, lam: torch.Tensor) -> torch.Tensor:
        """λ̂ at the weighed next states, scaled so that a VJP with it sums to the mean over the rows
        of a state."""
        return lam


def weighed(critic: CriticNet | None, batch, knows: bool) -> tuple[Weighing, torch.Tensor, torch.Tensor]:
    """The weighing of eq. (28) and the batch's windows and delays it weighs u(k) at, as the critic's
    linear parts (:data:`~dhp_torch.models.parts.LINEAR_PARTS`) weigh beside an action that knows τ(k)
    or not: each state at its own τ(k) (:class:`Weighing`, the core's), or, for a critic with a linear
    part per delay beside an action that does not know τ(k), each state under every one of the
    critic's delays (:data:`WEIGHINGS` ``over_delays``). A user's critic module has one linear part."""
    over = getattr(critic, "parts", ONE).weighing(knows) or Weighing()
    return over, *over.states(batch.window.detach(), batch.tau)


def knows_delay(algorithm: ADPAlgorithm, action: ActionNet | None = None) -> bool:
    """Whether the action knows τ(k) at run time: it reads x(k−τ(k)) (the view's, ``algo.action_delayed``)
    or its linear parts are scheduled on τ(k) (their member of
    :data:`~dhp_torch.models.parts.LINEAR_PARTS` reads the delay, ``algo.action.per_delay``); eq. (28) is
    then solved at each state's own τ(k). A user's action module, or none, has one linear part."""
    return algorithm.view.reads.knows_delay or getattr(action, "parts", ONE).reads_delay


class ADPAlgorithm(ABC):
    """An iterative ADP algorithm on a frozen model network.

    Parameters
    ----------
    plant
        Gives Q, R, γ² and the stage cost U(k) of eq. (2) (:meth:`Plant.cost_terms`).
    delay
        The training delay schedule: its bound b sizes the window.
    state
        ``current`` (the paper) or ``window`` (:mod:`dhp_torch.dynamics.state`).
    window
        b of the window view; default the training delay's bound.
    derivative
        ``partial`` (eq. (26) as printed: u_i held fixed, exact when u_i minimises the Hamiltonian) or
        ``total`` (adds the path through u_i = û(x(k)) into U and the model).
    uncertainty, draws, distribution, adversary_steps, draw_seed, models
        Planning under uncertainty (:class:`PlanningUncertainty`): ``none`` (the paper), ``expected``
        (targets averaged over ``draws`` values of F from ``distribution``), ``worst_case`` (F
        maximises V̂_i(x̂(k+1)) by ``adversary_steps`` conditional-gradient steps), both with the
        plant's structure H, E, or ``ensemble`` (targets averaged over the sigma points of a model
        ensemble of ``models`` members; the model is a :class:`~dhp_torch.models.ensemble.ModelEnsemble`).
    action_delayed
        The window view's action also reads x(k−τ(k)) (:mod:`dhp_torch.dynamics.state`): it knows the delay at
        run time, and eq. (28) is then solved at each state's own τ(k), also beside a per-delay critic.
    phase, omega
        A phase-aware run's harmonics (``None``: none, or sized by the pipeline) and its clock's ω
        (``None``: learnt, then :meth:`bind_clock`): its windows are clocked, U(k) is taken on their
        state part (:mod:`dhp_torch.variants.phase`).

    Required
    --------
    ``critic_dim``: the critic's output size. ``costate(critic, f, tau)``: λ̂ = ∂V̂/∂f at critic inputs f
    (under delays ``tau``, read by a critic with a linear part per delay), detached.
    ``critic_target(critic, model, action, batch)``: the regression target of the next critic from the
    current one (``critic=None`` stands for V_0 = 0).

    Optional
    --------
    ``value(critic, f)``: V̂(f) where the critic gives it (HDP), else ``None``. ``reach(model, action,
    batch)``: per state the largest |x| ``(members, batch, n)`` its target reads beyond x̂(k+1), kept in
    the training region as x̂(k+1) is (``None``: one step). ``change_name``: the label of the change
    ‖critic_{i+1} − critic_i‖. ``fit_offset``: the critic fit's free output constant, dropped next (HDP).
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
        uncertainty: str = "none",
        draws: int = 8,
        distribution: str = "scalar",
        adversary_steps: int = 3,
        draw_seed: int = 0,
        models: int = 5,
        action_delayed: bool = False,
        phase: int | None = None,
        omega: float | None = None,
    ) -> None:
        self.planning = PlanningUncertainty(
            plant, uncertainty, draws, distribution, adversary_steps, draw_seed, models
        )
        self.Q, self.R, self.gamma2 = plant.Q, plant.R, plant.gamma2
        self.R_inv = torch.linalg.inv(plant.R)
        self.box_u, self.m = plant.box_u, plant.m
        self.view = build_state(state, plant.n, delay.bound, window, action_delayed, phase or 0)
        self.omega = given_omega(omega, self.view.phase)  # algo.omega, or None: the model learns it
        self.stage_cost = stage_cost(plant, self.view, self.planning)  # U(k) of eq. (2)
        self.derivative = one_of(derivative, "algo.derivative", ("partial", "total"))
        self.schedule = delay
        self.window_len = max(self.view.history_len, delay.bound) + 1  # L: the view's and x(k−τ(k))'s, τ ≤ b

    def bind_clock(self, omega: tuple[float, ...] | None) -> None:
        """The view with the members' ω the identified model holds (:meth:`StateView.with_clock`)."""
        self.view = self.view.with_clock(omega)

    @functools.cached_property
    def delays(self) -> list[int]:
        """The training schedule's distinct delays, one block each of a per-delay linear part (lazy)."""
        return self.schedule.values()

    @property
    @abstractmethod
    def critic_dim(self) -> int: ...

    @abstractmethod
    def costate(
        self, critic: CriticNet | None, f: torch.Tensor, tau: torch.Tensor | None = None
    ) -> torch.Tensor:
        """λ̂_i(f) ``(..., critic_in)``, detached; zero for ``critic=None`` (V_0 = 0)."""

    @abstractmethod
    def critic_target(
        self, critic: CriticNet | None, model: ModelNet, action: ActionNet, batch
    ) -> torch.Tensor:
        """Target of critic_{i+1} at the batch's states, ``(members, batch, critic_dim)``, detached."""

    def value(self, critic: CriticNet, f: torch.Tensor) -> torch.Tensor | None:
        return None

    def reach(self, model: ModelNet, action: ActionNet | None, batch) -> torch.Tensor | None:
        return None

    def step(
        self,
        model: ModelNet,
        action: ActionNet | None,
        window: torch.Tensor,
        tau: torch.Tensor,
        u=None,
        F=None,
        weights=None,
    ) -> Step:
        """x(k), x(k−τ(k)), u(k) = û (or the given ``u``; u_0 = 0 for ``action=None``), x̂(k+1) and the
        critic's next input.

        With ``F`` ``(..., M, p, p)`` and its ``weights`` ``(M,)``: the M next states
        x̂(k+1; F_j) = model + H F_j g(x(k), x(k−τ), u(k)) of each state, folded into the batch.
        With ``weights`` alone (``ensemble``): the model ensemble's sigma points, folded so.
        """
        x, x_del = window[..., 0, :], delayed(window, tau)
        u = self.policy(action, window, x_del, tau) if u is None else u
        if weights is None:
            x_next = model(x, x_del, u)
            return Step(x, x_del, u, x_next, self.view.critic_input(shift(window, x_next)), tau=tau)
        if F is None:
            x_next = model.draws(x, x_del, u).flatten(1, 2)
        else:
            x_next = (model(x, x_del, u).unsqueeze(-2) + self.planning.delta(F, x, x_del, u)).flatten(1, 2)
        windows = window.repeat_interleave(weights.numel(), dim=1)
        taus = tau.repeat_interleave(weights.numel(), dim=1)
        return Step(x, x_del, u, x_next, self.view.critic_input(shift(windows, x_next)), weights, taus)

    def policy(
        self, action: ActionNet | None, window: torch.Tensor, x_del: torch.Tensor, tau: torch.Tensor
    ) -> torch.Tensor:
        """u_i(k) = û(input, τ(k)) (detached for ``derivative=partial``); u_0 = 0 for ``action=None``."""
        if action is None:
            return window.new_zeros(*window.shape[:-2], self.m)
        u = at_delay(action, self.view.action_input(window, x_del), tau)
        return u.detach() if self.derivative == "partial" else u

    def plan(
        self, critic: CriticNet | None, model: ModelNet, window: torch.Tensor, tau: torch.Tensor, u
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """F and its weights for the targets at these states under ``u``: ``(None, None)`` for ``none``;
        the M draws of E_F for ``expected``; the adversary's F (weight 1) for ``worst_case``; no F and the
        sigma points' weights for ``ensemble``."""
        if not self.planning.active:
            return None, None
        if self.planning.mode == "ensemble":
            if not isinstance(model, ModelEnsemble):
                raise TypeError(
                    "algo.uncertainty=ensemble plans on a ModelEnsemble, got a plain model network"
                )
            return None, model.weights()
        if self.planning.mode == "expected":
            return self.planning.sample(window.shape[0], window.shape[1])
        window, u = window.detach(), u.detach()
        x, x_del = window[..., 0, :], delayed(window, tau)

        def next_costate(x_next: torch.Tensor) -> torch.Tensor:  # ∂V̂_i/∂x(k+1)
            x_next = x_next.detach().requires_grad_(True)
            with torch.enable_grad():
                f = self.view.critic_input(shift(window, x_next))
                lam = self.costate(critic, f.detach(), tau)
                (grad,) = torch.autograd.grad(f, x_next, grad_outputs=lam)
            return grad

        with torch.no_grad():
            x_nominal = model(x, x_del, u)
        F = self.planning.worst(next_costate, x, x_del, u, x_nominal)
        return F, torch.ones(1, dtype=F.dtype)

    def costate_graph(
        self, critic: CriticNet, f: torch.Tensor, tau: torch.Tensor | None = None
    ) -> torch.Tensor:
        """λ̂_i(f) as a differentiable function of f (for Newton steps on eq. (28)); DHP: the critic."""
        return at_delay(critic, f, tau)

    def action_solution(
        self,
        critic: CriticNet | None,
        model: ModelNet,
        batch,
        u: torch.Tensor,
        steps: int = 5,
        knows: bool | None = None,
    ) -> torch.Tensor:
        """u_i(k) solving eq. (28) at every state: u = −½ R⁻¹ (∂x̂(k+1)/∂u)ᵀ λ̂_i(x̂(k+1; u)).

        The right-hand side depends on u through x̂(k+1), so u_i is the root of
        g(u) = u + ½ R⁻¹ (∂x̂/∂u)ᵀ λ̂_i(x̂(k+1; u)), the stationarity condition of
        uᵀRu + V̂_i(x̂(k+1; u)) (eq. (11)). ``steps`` Newton steps from ``u`` (the action network's
        output), batched over members and states: each state's m × m Jacobian of g comes from m
        backward passes. With ``algo.uncertainty=expected`` the right-hand side is the mean over the
        M draws of F (drawn once per call, the same at every Newton step); with ``worst_case`` the
        adversary's F is chosen again at every step's u and held fixed in it (Danskin: the gradient of
        max_F is the gradient at the maximiser), so that u_i is the minimax action. Where that
        Jacobian is not safely invertible (a non-convex V̂_i) the step is the plain fixed-point step
        u ← u − g(u). The solution is kept in the input box ±``plant.box_u`` where the model network was
        identified (:func:`newton_step`). ``knows``: whether the action knows τ(k) at run time, which
        decides where a critic with a linear part per delay weighs u(k) (:func:`knows_delay` of the
        action; ``None``: of the view alone, whose action may read x(k−τ(k))).
        V_0 = 0 gives u_0 = 0 (eq. (8)).
        """
        if critic is None:
            return torch.zeros_like(u)
        over, window, tau = weighed(critic, batch, knows_delay(self) if knows is None else knows)
        u = u.detach()
        m = u.shape[-1]
        F, weights = self.plan(critic, model, window, tau, over.spread(u))
        for step_j in range(steps):
            if self.planning.mode == "worst_case" and step_j > 0:
                F, weights = self.plan(critic, model, window, tau, over.spread(u))
            u = u.requires_grad_(True)
            with torch.enable_grad():
                s = self.step(model, None, window, tau, u=over.spread(u), F=F, weights=weights)
                lam_next = over.mean(weighted(s, self.costate_graph(critic, s.next_input, s.tau)))
                (dxdu_T_lam,) = torch.autograd.grad(s.next_input, u, grad_outputs=lam_next, create_graph=True)
                g = u + 0.5 * dxdu_T_lam @ self.R_inv.T
                rows = [torch.autograd.grad(g[..., j].sum(), u, retain_graph=j < m - 1)[0] for j in range(m)]
            Jg = torch.stack(rows, dim=-2).detach()  # (…, m, m): ∂g_j/∂u
            u = newton_step(u, g.detach(), Jg, self.box_u)
        return u

    def action_target(
        self, critic: CriticNet | None, model: ModelNet, batch, u: torch.Tensor, knows: bool | None = None
    ) -> torch.Tensor:
        """u_i(k) = −½ R⁻¹ (∂x̂(k+1)/∂u(k))ᵀ λ̂_i(x̂(k+1)), eqs. (11), (28), ``(members, batch, m)``.

        B + ΔB is unknown to the controller: ∂x̂(k+1)/∂u comes from the model by one batched
        vector-Jacobian product, at the action's current output ``u``. In the window view only the
        newest block of z(k+1) depends on u(k). ``knows``: as in :meth:`action_solution`.
        """
        over, window, tau = weighed(critic, batch, knows_delay(self) if knows is None else knows)
        F, weights = self.plan(critic, model, window, tau, over.spread(u))
        u = u.detach().requires_grad_(True)
        with torch.enable_grad():
            s = self.step(model, None, window, tau, u=over.spread(u), F=F, weights=weights)
            lam_next = over.mean(weighted(s, self.costate(critic, s.next_input.detach(), s.tau)))
            (dxdu_T_lam,) = torch.autograd.grad(s.next_input, u, grad_outputs=lam_next)
        return (-0.5 * dxdu_T_lam @ self.R_inv.T).detach()  # eq. (28), E_F[…] with F


def newton_step(u: torch.Tensor, g: torch.Tensor, Jg: torch.Tensor, box_u: torch.Tensor) -> torch.Tensor:
    """u − Jg⁻¹ g, one Newton step towards the root of g (eq. (28)), ``(..., m)``, kept in ±``box_u``.

    A single input divides by Jg clamped at 1 (Jg ≥ 1 where V̂_i is convex); where Jg is not safely
    invertible the step is the fixed-point step u ← u − g. The box is the input box the model network
    was identified in: beyond it x̂(k+1) is extrapolation, and a step that leaves it would feed the
    critic and the action from states the model never saw.
    """
    m = u.shape[-1]
    if m == 1:
        step = g / Jg[..., 0].clamp_min(1.0)
    else:
        step = torch.linalg.solve(Jg + 1e-9 * torch.eye(m, dtype=u.dtype), g.unsqueeze(-1)).squeeze(-1)
        step = torch.where(torch.isfinite(step).all(-1, keepdim=True), step, g)
    return torch.maximum(torch.minimum(u - step, box_u), -box_u).detach()


def weighted(s: Step, lam: torch.Tensor) -> torch.Tensor:
    """λ̂ at the next states times their weights: a VJP with it sums to the weighted mean over F."""
    if s.weights is not None:
        M = s.weights.numel()
        lam = lam * s.weights.repeat(lam.shape[1] // M)[:, None]
    return lam


def stage_cost(plant: Plant, view, planning: PlanningUncertainty):
    """U(k) of eq. (2) on the training windows' entries: the plant's own (the one place that computes
    it), as the view's member of :data:`~dhp_torch.dynamics.state.COLUMNS` takes it on entries with
    columns beside the state (a phase-aware view: on the state part, planning with
    ``algo.uncertainty=none`` only)."""
    return view.columns.stage_cost(plant.cost_terms, view, planning)
