"""The clairvoyant bound as a comparator, and the bound under a settling constraint.

:class:`Clairvoyant` plays the optimal open-loop inputs of :func:`~dhp_torch.analysis.bound.clairvoyant_bound`
(``controller=clairvoyant``); :func:`settling_bound` is the least J of any input sequence whose state
settles by a given step, the bound a controller with a settling requirement is measured against.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.analysis.bound import (
    ITERATIONS,
    RESTARTS,
    Bound,
    OpenLoop,
    _gradient,
    _lbfgs,
    clairvoyant_bound,
    rollout,
)
from dhp_torch.config import ConfigError, integer
from dhp_torch.core.metrics import SETTLING_BAND, fixed_cost, settling_time
from dhp_torch.dynamics.builders import make_delay
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import Plant

PENALTIES = (1e2, 1e4, 1e6, 1e8)
"""The weights μ of the band penalty, in turn, each solve warm-started from the last
(:func:`settling_bound`)."""


def settling_bound(
    plant: Plant,
    delay: DelaySchedule | int,
    settle_by: int,
    phi: torch.Tensor | None = None,
    horizon: int | None = None,
    restarts: int = RESTARTS,
    iterations: int = ITERATIONS,
    seed: int = 0,
    key: str = "settle_by",
) -> Bound:
    """The clairvoyant bound under a settling constraint: min J of eq. (2) over u(0…N−1) subject to
    ‖x(k)‖∞ ≤ β·‖x(0)‖∞ for every k ≥ ``settle_by`` (β the settling band of
    :func:`~dhp_torch.core.metrics.settling_time`), so that t_s ≤ ``settle_by``.

    It answers whether a target "t_s ≤ k_s at J ≤ J_max" can be met by any controller: none can if
    ``lower`` > J_max. Solved by quadratic penalties of weight μ ∈ :data:`PENALTIES` in turn, each by
    L-BFGS from the last solution (the first from J*'s inputs), on a band 1 % inside β so that the
    final sequence lies inside the band itself.

    Returns the :class:`Bound` of the sequence found (``J`` = ``inf`` if it does not settle by k_s),
    with ``settle_by``, ``lower`` (min of J + μ·penalty at the largest μ: at the global minimiser ≤
    the constrained optimum, since the penalty is 0 on every sequence that settles in time; global on a
    linear plant under a constant τ, where the problem is convex; the minimum found on a nonlinear
    one), and J* and its t_s without the constraint (``free``, ``free_settling_time``).
    """
    started = time.perf_counter()
    N = plant.horizon if horizon is None else integer(horizon, "horizon", minimum=1)
    settle_by = integer(settle_by, key, minimum=0)  # checked before the long work
    if settle_by > N:
        raise ConfigError(key, f"must be ≤ the horizon N = {N}, got {settle_by}")
    free = clairvoyant_bound(plant, delay, phi, N, restarts, iterations, seed)
    if not isinstance(delay, DelaySchedule):
        delay = make_delay(delay, plant)
    phi, tau = free.phi, free.tau
    beta = 0.99 * SETTLING_BAND * float(phi[0].abs().max())
    v = free.u.unsqueeze(0).clone().requires_grad_(True)
    objective = float("nan")
    for mu in PENALTIES:
        optimiser = _lbfgs(v, iterations)

        def closure(mu=mu, optimiser=optimiser) -> torch.Tensor:
            optimiser.zero_grad()
            total = rollout(plant, v, phi, tau, band=(settle_by, beta, mu))[0].sum()
            total.backward()
            return total

        optimiser.step(closure)
        with torch.no_grad():
            objective = float(rollout(plant, v, phi, tau, band=(settle_by, beta, mu))[0][0])
    u = v.detach()[0]
    traj = simulate(plant, OpenLoop(u), delay, horizon=N, phi=phi.unsqueeze(0))
    t_s = settling_time(traj.x[0].numpy())
    J = traj.cost(plant)
    feasible = J is not None and t_s is not None and t_s <= settle_by
    grad = _gradient(plant, u, phi, tau)
    return Bound(
        J=float(J) if feasible else float("inf"),
        u=u,
        x=traj.x[0],
        x_del=traj.x_del[0],
        tau=traj.tau,
        phi=phi,
        restarts=free.restarts,
        starts=free.starts,
        costs=free.costs,
        gradient=grad,
        converged=feasible,
        iterations=free.iterations,
        seconds=time.perf_counter() - started,
        settle_by=settle_by,
        lower=objective,
        free=free.J,
        free_settling_time=settling_time(free.x.numpy()),
    )


class Clairvoyant(Controller):
    """The clairvoyant bound as a comparator: plays the optimal open-loop u(k) of :func:`clairvoyant_bound`.

    Computed at construction for the plant's own φ, its horizon and ``delay``; its J in an evaluation
    is J*. The sequence is valid only for that run: an evaluation from another history, on another
    plant or under another τ(k) (any x(k) or x(k−τ(k)) off the bound's trajectory) raises ValueError.

    Parameters
    ----------
    plant, delay
        The true plant and the evaluation delay schedule.
    restarts, iterations, seed
        Settings of :func:`clairvoyant_bound` (``controller.restarts`` ≥ 1, ``controller.iterations`` ≥ 1,
        ``controller.seed``).
    settle_by
        ``controller.settle_by``: play the best sequence that settles by this step instead
        (:func:`settling_bound`): its J is the least J of any controller with t_s ≤ settle_by.
    """

    name = "clairvoyant"

    def __init__(
        self,
        plant: Plant,
        delay: DelaySchedule | None = None,
        restarts: int = RESTARTS,
        iterations: int = ITERATIONS,
        seed: int = 0,
        settle_by: int | None = None,
    ) -> None:
        if delay is None:
            raise ConfigError("controller.delay", "the clairvoyant bound needs the evaluation delay schedule")
        if settle_by is None:
            self.bound = clairvoyant_bound(plant, delay, restarts=restarts, iterations=iterations, seed=seed)
        else:
            self.bound = settling_bound(
                plant,
                delay,
                settle_by,
                restarts=restarts,
                iterations=iterations,
                seed=seed,
                key="controller.settle_by",
            )
        self.history_len = delay.bound
        b = self.bound  # c of its run: the gap on the part of J a controller can change
        self.fixed = fixed_cost(b.x.numpy(), b.x_del.numpy(), b.tau, plant.Q.cpu().numpy(), plant.gamma2)

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        b = self.bound
        N = b.u.shape[0]
        if not 0 <= k < N:
            raise ValueError(f"the clairvoyant bound was computed for k = 0 … {N - 1}, not k = {k}")
        if k == 0:
            L = b.phi.shape[0]
            _same(window[:, :L], b.phi, "its initial history φ")
        _same(window[:, 0], b.x[k], f"its x({k})")
        _same(x_del, b.x_del[k], f"its x({k}−τ({k}))")
        return b.u[k].expand(window.shape[0], -1)

    def info(self) -> dict:
        b = self.bound
        return {
            "J_star": b.J if np.isfinite(b.J) else None,  # None: every start diverged
            "fixed_cost": self.fixed,  # c, the part of J no controller changes (metrics.fixed_cost)
            "restarts": b.restarts,
            "starts": b.starts,
            "costs": b.costs,
            "seconds": b.seconds,
            "converged": b.converged,
            "gradient": b.gradient,
            "iterations": b.iterations,
            **(
                {
                    "settle_by": b.settle_by,
                    "J_lower": b.lower,
                    "J_star_free": b.free,
                    "free_settling_time": b.free_settling_time,
                }
                if b.settle_by is not None
                else {}
            ),
        }


def _same(actual: torch.Tensor, expected: torch.Tensor, what: str) -> None:
    if actual.shape[-expected.ndim :] != expected.shape or not torch.allclose(
        actual, expected.expand_as(actual), rtol=1e-9, atol=1e-12
    ):
        raise ValueError(
            f"the clairvoyant input sequence is valid only from the run it was computed for; this "
            f"evaluation differs in {what} (another history φ, plant or delay schedule τ(k))"
        )
