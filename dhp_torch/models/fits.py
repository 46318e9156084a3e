"""The two regressions of an iteration: the action towards eq. (28), the critic towards (26) / (12).

Both are weighted least squares over a :class:`~dhp_torch.dynamics.sampling.StateBatch` (a weight-0 state does
not count), solved per ensemble member by Levenberg–Marquardt (:mod:`dhp_torch.models.lm`), so that a member's
result is that of a run of its own. The action's targets are the per-state solutions of (28)
(:meth:`~dhp_torch.algorithms.adp.ADPAlgorithm.action_solution`), fixed during its fit.
"""

from __future__ import annotations

import torch

from dhp_torch.models.lm import Fit, fit_least_squares
from dhp_torch.models.networks import TanhNet


def weighted_mse(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Per member, the weighted mean over states of ‖pred − target‖², ``(members,)``."""
    per_state = ((pred - target) ** 2).sum(-1)
    return (per_state * weight).sum(-1) / weight.sum(-1).clamp_min(1e-12)


def fit_action(
    action: TanhNet,
    inputs: torch.Tensor,
    u_target: torch.Tensor,
    weight: torch.Tensor,
    active: torch.Tensor,
    iterations: int,
    rows: int | None = None,
    tau: torch.Tensor | None = None,
) -> Fit:
    """û(inputs) towards the per-state solutions u_i of eq. (28), ``(members, batch, m)``; ``tau``: each
    state's τ(k), read by an action with a linear part per delay."""
    return fit_least_squares(
        action, inputs, u_target, weight, max_iter=iterations, active=active, rows=rows, tau=tau
    )


def fit_critic(
    critic: TanhNet,
    inputs: torch.Tensor,
    target: torch.Tensor,
    weight: torch.Tensor,
    active: torch.Tensor,
    iterations: int,
    offset: bool = False,
    rows: int | None = None,
    tau: torch.Tensor | None = None,
) -> Fit:
    """The critic towards this iteration's fixed targets, warm-started from critic_i's weights.

    A fit to convergence, so that the change criterion reflects the iteration rather than optimiser
    noise. ``offset`` adds a free output constant per member, dropped afterwards (HDP's relative value
    iteration). ``tau``: each state's τ(k), read by a critic with a linear part per delay.
    """
    return fit_least_squares(
        critic, inputs, target, weight, max_iter=iterations, offset=offset, active=active, rows=rows, tau=tau
    )
