"""The training states' delay: rollouts on the model see τ(k) step by step, as the schedule draws it."""

from __future__ import annotations

import torch

from dhp_torch.dynamics.delays import RandomDelay
from dhp_torch.dynamics.sampling import DelayDraws, TrajectoryStates, delayed
from tests.helpers import A_KA, AD_KA, B_KA, exact_linear_model


def test_rollouts_follow_the_random_schedule_step_by_step():
    """Each rollout step t uses τ(k0 + t) of the schedule, and its successor is the model's step with
    x(k − τ(k0 + t)): freezing τ at a rollout's first step (a mutant) makes both checks fail."""
    A, Ad, B = (torch.tensor(M, dtype=torch.float64) for M in (A_KA, AD_KA, B_KA))
    model = exact_linear_model(A, Ad, B)
    delay = RandomDelay(1, 4, seed=3)
    steps, rollouts = 12, 6
    gens = [torch.Generator().manual_seed(0)]
    source = TrajectoryStates(model, torch.full((2,), 0.5), 5, delay, steps * rollouts, steps, gens)
    batch = source.sample(None)  # u = 0
    window = batch.window[0].reshape(steps, rollouts, 5, 2)
    tau = batch.tau[0].reshape(steps, rollouts)
    table = DelayDraws(delay)
    for r in range(rollouts):
        expected = table.at(source.k0[0, r] + torch.arange(steps))
        assert torch.equal(tau[:, r], expected)
    assert (tau.max(0).values > tau.min(0).values).any()  # τ varies within a rollout
    alive = batch.weight[0].reshape(steps, rollouts) > 0
    for t in range(steps - 1):
        x, x_del = window[t, :, 0], delayed(window[t].unsqueeze(0), tau[t].unsqueeze(0))[0]
        x_next = model(x, x_del, torch.zeros(rollouts, 1, dtype=torch.float64))
        ok = alive[t + 1]
        torch.testing.assert_close(window[t + 1, ok, 0], x_next[ok])
        torch.testing.assert_close(window[t + 1, ok, 1:], window[t, ok, :-1])  # the history shifts
