"""The two regressions of an iteration: the action towards eq. (28), the critic towards (26) / (12).

Both are weighted least squares over a :class:`~dhp_torch.sampling.StateBatch` (a weight 0 state does
not count), summed over ensemble members, so that every member's weights get the gradient of its own
loss only.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from dhp_torch import DTYPE
from dhp_torch.networks import TanhNet


def weighted_mse(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Σ_members of the weighted mean over states of ‖pred − target‖², ``(members, batch, d)`` inputs."""
    per_state = ((pred - target) ** 2).sum(-1)
    return ((per_state * weight).sum(-1) / weight.sum(-1).clamp_min(1e-12)).sum()


def fit_action(
    action: TanhNet,
    inputs: torch.Tensor,
    weight: torch.Tensor,
    target: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    optimizer: torch.optim.Optimizer,
    epochs: int,
    batch_size: int,
    generator: torch.Generator,
) -> float:
    """Adam epochs of û(inputs) towards ``target(u, index)``, recomputed at every step from the current
    output (the fixed point of eq. (28) depends on u through x̂(k+1)); returns the last epoch's loss."""
    count = inputs.shape[1]
    loss_sum = 0.0
    for _ in range(epochs):
        loss_sum = 0.0
        for index in torch.randperm(count, generator=generator).split(batch_size):
            u = action(inputs[:, index])
            loss = weighted_mse(u, target(u, index), weight[:, index])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            loss_sum += loss.item() * index.numel()
    return loss_sum / count


def fit_critic(
    critic: TanhNet,
    inputs: torch.Tensor,
    target: torch.Tensor,
    weight: torch.Tensor,
    optimizer: str = "lbfgs",
    max_iter: int = 200,
    epochs: int = 20,
    lr: float = 5e-3,
    batch_size: int = 2048,
    generator: torch.Generator | None = None,
    offset: bool = False,
) -> float:
    """The critic towards the fixed targets of this iteration; returns the final loss.

    ``lbfgs`` (default) solves the least-squares fit on the whole set to convergence with a fresh
    L-BFGS (one instance across iterations would mix curvature pairs of two objectives), so that the
    change criterion reflects the iteration rather than optimiser noise; ``adam`` runs epochs of
    minibatches. ``offset`` adds a free output constant per member, dropped afterwards (HDP's
    relative value iteration).
    """
    c = torch.zeros(critic.members, 1, target.shape[-1], dtype=DTYPE, requires_grad=True)
    params = [*critic.parameters(), *([c] if offset else [])]

    def loss_on(index: torch.Tensor | slice) -> torch.Tensor:
        pred = critic(inputs[:, index]) + (c if offset else 0.0)
        return weighted_mse(pred, target[:, index], weight[:, index])

    if optimizer == "lbfgs":
        opt = torch.optim.LBFGS(
            params,
            lr=1.0,
            max_iter=max_iter,
            tolerance_grad=1e-10,
            tolerance_change=1e-14,
            history_size=20,
            line_search_fn="strong_wolfe",
        )

        def closure() -> torch.Tensor:
            opt.zero_grad()
            loss = loss_on(slice(None))
            loss.backward()
            return loss

        opt.step(closure)
    else:
        opt = torch.optim.Adam(params, lr=lr)
        count = inputs.shape[1]
        for _ in range(epochs):
            for index in torch.randperm(count, generator=generator).split(batch_size):
                loss = loss_on(index)
                opt.zero_grad()
                loss.backward()
                opt.step()
    with torch.no_grad():
        return loss_on(slice(None)).item()
