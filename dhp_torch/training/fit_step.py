"""Steps 2-3 of an iteration of Algorithm 1: the action network fitted to eq. (28), the critic to its target.

:class:`FitStep` is what :class:`~dhp_torch.training.trainer.ADPTrainer` calls once per iteration on the
running
members' batch of training states; the loop around it (sampling, the change criterion, V_i(x0), the
verification, the members' statuses) stays in the trainer. :func:`state_source` is where an
iteration's training states come from (``trainer.sampling``, :mod:`dhp_torch.dynamics.sampling`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm, knows_delay
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.sampling import BoxStates, MixedStates, StateSource, TrajectoryStates
from dhp_torch.models.fits import fit_action, fit_critic
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, at_delay
from dhp_torch.training.members import MemberBook

if TYPE_CHECKING:
    from dhp_torch.training.trainer import TrainerSettings


class FitStep:
    """Steps 2-3 of iteration i for the running members, on their batch of training states.

    Parameters
    ----------
    algorithm
        DHP or HDP: the action solution of eq. (28) and the critic target (eq. (26) or (12)).
    box_x
        The plant's operating box (half-widths), the training region's unit.
    settings
        The trainer's settings (``newton_steps``, ``fit_iterations``, ``gn_states``, ``successor_scale``,
        ``state_scale``).
    book
        The members' bookkeeping: it stops a member whose targets explode.
    """

    def __init__(
        self, algorithm: ADPAlgorithm, box_x: torch.Tensor, settings: TrainerSettings, book: MemberBook
    ) -> None:
        self.algo, self.view, self.box_x = algorithm, algorithm.view, box_x
        self.settings, self.book = settings, book

    def __call__(
        self,
        i: int,
        idx: torch.Tensor,
        batch,
        networks: tuple[ModelNet, CriticNet, ActionNet],
        critic_i: CriticNet | None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Fit the members ``idx`` (the running ones) on their ``batch``.

        ``networks``: every member's (model, critic, action), the critic and the action trained in
        place; ``critic_i``: λ̂_i (``None``: V_0 = 0).

        The members that have stopped are left out of the computation: their networks are selected
        away and the fitted ones written back. Returns per member ``(members,)`` tensors: the action and
        critic losses and the states that counted (0 for the members left out).
        """
        s, algo, view = self.settings, self.algo, self.view
        all_model, all_critic, all_action = networks
        E = all_critic.members
        everyone = len(idx) == E
        pick = (lambda net: net) if everyone else (lambda net: net.select(idx))
        model, critic, action = pick(all_model), pick(all_critic), pick(all_action)
        critic_i = None if critic_i is None else pick(critic_i)
        inputs = view.action_input(batch.window, batch.x_del)
        with torch.no_grad():
            u_now = at_delay(action, inputs, batch.tau) if critic_i is not None else None
            weight = batch.weight * self.successor_inside(model, batch, u_now)
        action_loss = torch.zeros(len(idx), dtype=weight.dtype)
        if critic_i is None:  # V_0 = 0: u_0 = 0 (eq. (8)); the action network is first fitted to u_1
            policy = None
        else:
            knows = knows_delay(algo, action)  # its linear parts scheduled on τ(k), or it reads x(k−τ(k))
            u_target = algo.action_solution(critic_i, model, batch, u_now, s.newton_steps, knows)
            running = self.book.exploding(u_target, "action target (28)", idx)
            action_loss = fit_action(
                action, inputs, u_target, weight, running, s.fit_iterations, s.gn_states, batch.tau
            ).loss
            policy = action
        target = self.relaxed(algo.critic_target(critic_i, model, policy, batch), critic_i, batch)
        reach = algo.reach(model, policy, batch)
        if reach is not None:  # a look-ahead target: its states too must stay where λ̂_i was fitted
            weight = weight * self.inside(reach)
        running = self.book.exploding(target, "critic target", idx)
        critic_fit = fit_critic(
            critic,
            view.critic_input(batch.window),
            target,
            weight,
            running,
            s.fit_iterations,
            offset=algo.fit_offset,
            rows=s.gn_states,
            tau=batch.tau,
        )
        if not everyone:
            all_critic.assign(idx, critic)
            all_action.assign(idx, action)

        def spread(values: torch.Tensor) -> torch.Tensor:
            out = torch.zeros(E, dtype=values.dtype)
            out[idx] = values
            return out

        return spread(action_loss), spread(critic_fit.loss), spread(weight.sum(-1))

    def relaxed(self, target: torch.Tensor, critic_i: CriticNet | None, batch) -> torch.Tensor:
        """β·target + (1 − β)·λ̂_i on the batch's states (``trainer.relaxation`` β; HDP: V̂_i): the
        relaxed iteration, whose fixed points are the plain one's. β = 1 (Algorithm 1) and V_0 = 0
        return ``target`` itself."""
        beta = self.settings.relaxation
        if critic_i is None or beta is None or beta == 1:
            return target
        with torch.no_grad():
            previous = at_delay(critic_i, self.view.critic_input(batch.window), batch.tau)
        return beta * target + (1 - beta) * previous

    def successor_inside(self, model: ModelNet, batch, u: torch.Tensor | None) -> torch.Tensor:
        """1 where x̂(k+1) under ``u`` stays within ``successor_scale`` × the training region, else 0.

        Far beyond the states it was fitted on, λ̂_i is extrapolation, and the targets (26), (28) would
        feed it back into the critic's own next target (measured: 1 in 4 seeds of Example 2 diverged
        without this). Such states do not count. The margin is wide (2× by default) because excluding
        states correlates x(k−τ) with x(k) among those kept, which moves the paper's critic's fixed point.
        """
        if u is None:
            u = batch.x.new_zeros(*batch.x.shape[:-1], model.m)
        x_next = self.view.physical(model(batch.x, batch.x_del, u))  # a clock never leaves the circle
        return self.inside(x_next)

    def inside(self, x: torch.Tensor) -> torch.Tensor:
        """1 where every entry of x ``(..., n)`` is finite and within ``successor_scale`` × the training
        region, else 0."""
        half = training_region(self.settings, self.box_x)
        return (torch.isfinite(x) & (x.abs() <= half)).all(-1).to(x.dtype)


def training_region(settings: TrainerSettings, box_x: torch.Tensor) -> torch.Tensor:
    """The half-widths ``(n,)`` of the region the networks are fitted in: ``successor_scale`` ×
    ``state_scale`` × the box (a training state whose successor leaves it does not count)."""
    return settings.successor_scale * settings.state_scale * box_x


def state_source(
    settings: TrainerSettings,
    model: ModelNet,
    box_x: torch.Tensor,
    L: int,
    delay: DelaySchedule,
    generators: Sequence[torch.Generator],
    phased: bool = False,
) -> StateSource:
    """The training states of every iteration (``trainer.sampling``): ``box`` samples, ``trajectory``
    rollouts of the current policy on the model, or ``mixed`` (a share ``box_fraction`` from the box);
    clocked for a phase-aware run (``phased``; ``box_x`` is the plant's, without the clock)."""
    s, gens = settings, list(generators)

    def from_box(count: int) -> BoxStates:
        return BoxStates(box_x, L, delay, count, gens, s.state_scale, s.resample, phased)

    def from_rollouts(count: int) -> TrajectoryStates:
        return TrajectoryStates(model, box_x, L, delay, count, s.rollout_steps, gens, s.state_scale, phased)

    if s.sampling == "box":
        return from_box(s.states)
    if s.sampling == "trajectory":
        return from_rollouts(s.states)
    n_box = min(max(1, round(s.box_fraction * s.states)), s.states - 1)
    return MixedStates(from_box(n_box), from_rollouts(s.states - n_box))
