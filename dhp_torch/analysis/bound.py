"""The clairvoyant bound J*: the best open-loop input sequence for the true plant, from one history.

For a given plant of eq. (1) (its A, Ad, B, H, E, the true F(k), the true f), a delay schedule τ(k),
an initial history φ and a horizon N, the bound is

    J* = min over u(0), …, u(N−1) of  J = Σ_{k=0}^{N−1} x(k)ᵀQx(k) + u(k)ᵀRu(k) − γ² x(k−τ(k))ᵀx(k−τ(k)),

the cost of eq. (2) as :meth:`~dhp_torch.dynamics.simulate.Trajectory.cost` evaluates it (φ where k−τ < 0).
Every feedback controller, run from that φ on that plant under that τ(k), produces some input
sequence, so its J is ≥ J*: J/J* − 1 is its gap to the best any controller could do (it knows
nothing a feedback law could not learn, except the future F(k) and τ(k): hence "clairvoyant").
The bound is computed locally (L-BFGS from several starts), so on a nonlinear plant it is the best
local optimum found, an upper estimate of the true J* (a controller could in principle come out
below it); on a linear plant under a constant τ the cost is a convex quadratic in u (each x(j) then
carries Q or Q − γ²I ≻ 0) and the optimum is global.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.analysis.lockstep import Evaluate, run_in_lockstep
from dhp_torch.config import integer, random_seed
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.builders import make_delay
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.simulate import divergence_limit, simulate
from dhp_torch.plants import Plant

RESTARTS = 4
"""Default number of starts: the LQR's closed-loop inputs, u = 0, then seeded perturbations of them."""
ITERATIONS = 500
"""Default L-BFGS iteration budget (one batched optimisation over all starts)."""
TOLERANCE = 1e-6
"""Converged when ‖∂J/∂u‖∞ ≤ TOLERANCE · max(1, |J|) at the best start."""
PERTURBATION = 0.5
"""Random starts: the LQR's inputs plus Gaussian noise of this multiple of their RMS (1 if they are 0)."""


@dataclass
class Bound:
    """The clairvoyant bound of one plant, delay schedule, history φ and horizon N.

    Attributes
    ----------
    J : float
        J* as :func:`~dhp_torch.dynamics.simulate.simulate` evaluates the optimal inputs (``inf`` if they
        diverge).
    u : (N, m)
        The optimal inputs u(0) … u(N−1).
    x : (N+1, n)
        The optimal trajectory x(0) … x(N).
    x_del : (N, n)
        x(k−τ(k)) along it, from φ where k−τ < 0.
    tau : (N,)
        τ(0) … τ(N−1), as the simulator draws them for every controller.
    phi : (b+1, n)
        The initial history, newest first (φ(0), φ(−1), …, φ(−b)).
    restarts : int
        Number of starts.
    starts : list of str
        Their names: ``lqr``, ``zero``, ``lqr+noise1``, …
    costs : list of float
        J of each start after optimisation (the optimiser's own rollout; ``inf`` if it diverged).
    gradient : float
        ‖∂J/∂u‖∞ at the best start.
    converged : bool
        ``gradient`` ≤ :data:`TOLERANCE` · max(1, |J|): the optimiser reached its tolerance.
    iterations : int
        L-BFGS iterations run.
    seconds : float
        Wall-clock time of the whole computation.
    """

    J: float
    u: torch.Tensor
    x: torch.Tensor
    x_del: torch.Tensor
    tau: np.ndarray
    phi: torch.Tensor
    restarts: int
    starts: list[str]
    costs: list[float]
    gradient: float
    converged: bool
    iterations: int
    seconds: float
    settle_by: int | None = None
    """With a settling constraint (``settling_bound``): the step k_s by which the sequence settles."""
    lower: float | None = None
    """With a settling constraint: no sequence that settles by k_s has J below this (see
    :func:`settling_bound`)."""
    free: float | None = None
    """With a settling constraint: J* without it (``free_settling_time``: its t_s)."""
    free_settling_time: int | None = None

    def gap(self, J: float | None) -> float | None:
        """J/J* − 1 of a controller's cost J from the same φ, plant and τ(k) (``None`` if J is)."""
        return None if J is None else J / self.J - 1.0


class OpenLoop(Controller):
    """u(k) = u[k]: a fixed input sequence ``(N, m)``, played whatever the state (steps 0 … N−1); or one
    sequence per batch row, ``(batch, N, m)``."""

    name = "open_loop"

    def __init__(self, u: torch.Tensor) -> None:
        self.u = torch.as_tensor(u, dtype=DTYPE)

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        N = self.u.shape[-2]
        if not 0 <= k < N:
            raise ValueError(f"an open-loop sequence of {N} inputs has no u({k})")
        if self.u.ndim == 3:
            return self.u[:, k]
        return self.u[k].expand(window.shape[0], -1)


def clairvoyant_bound(
    plant: Plant,
    delay: DelaySchedule | int,
    phi: torch.Tensor | None = None,
    horizon: int | None = None,
    restarts: int = RESTARTS,
    iterations: int = ITERATIONS,
    seed: int = 0,
) -> Bound:
    """J* = min over u(0…N−1) of the cost (2) of the true plant from φ (module docstring).

    The rollout x(k+1) = plant.step(x(k), x(k−τ(k)), u(k), k) of eq. (1) is differentiated by torch
    autograd (float64) and minimised by ``torch.optim.LBFGS`` with a strong-Wolfe line search, all
    starts at once as the batch dimension of one rollout. The inputs are written u(k) = v(k) − K z(k)
    with the gain K of the exact-delay LQR (:class:`~dhp_torch.algorithms.classical.AugmentedLQR`,
    designed for τ, or for the bound b of a varying delay) and v is optimised: every sequence u has
    exactly one v, but the cost is far better conditioned in v (:func:`rollout`); where the LQR's own
    loop diverges on the true plant from φ, u itself is optimised. The starts are the LQR's closed-loop
    inputs, u = 0, then the LQR's inputs with seeded Gaussian noise (:func:`_starts`). The best u is
    evaluated by :func:`~dhp_torch.dynamics.simulate.simulate` (an open-loop controller), so that J* is
    computed
    by the code that computes every controller's J. Inputs are not clamped: neither is any
    controller's in the simulator.

    Parameters
    ----------
    plant
        The true plant.
    delay
        τ(k): a :class:`DelaySchedule` (a seeded random one gives the same τ(k) as in any simulation)
        or an int τ (constant).
    phi
        ``(L, n)`` or ``(1, L, n)`` initial history, newest first, L ≥ b+1; default the plant's own φ.
    horizon
        N; default the plant's horizon.
    restarts
        Number of starts (≥ 1; 1 is the LQR start alone).
    iterations
        L-BFGS iteration budget (≥ 1).
    seed
        Seed of the perturbed starts.

    Returns
    -------
    Bound
        J*, the optimal u and x, τ(k), the per-start costs, time and convergence.
    """
    return _bound(plant, delay, None if phi is None else [phi], horizon, restarts, iterations, seed)[0]


def clairvoyant_bounds(
    plant: Plant,
    delay: DelaySchedule | int,
    phis: torch.Tensor,
    horizon: int | None = None,
    restarts: int = RESTARTS,
    iterations: int = ITERATIONS,
    seed: int = 0,
) -> list[Bound]:
    """:func:`clairvoyant_bound` from each history of ``phis`` ``(H, L, n)``, the H optimisations in
    lockstep (:mod:`dhp_torch.analysis.lockstep`): each is its own L-BFGS run, as alone, but every round of
    objective evaluations is one batched rollout of all their starts. The LQR, its closed loops, the
    starts and the final evaluation of every history are batched too. Only the order of the
    floating-point operations in those batches differs from H separate calls."""
    if len(phis) == 0:  # no history, no bound (as H separate calls would give)
        return []
    return _bound(plant, delay, phis, horizon, restarts, iterations, seed)


def _batched(plant: Plant, tau: np.ndarray) -> Evaluate:
    """The lockstep's batch: the summed cost of each run's starts and its gradient, by one rollout of
    every run's starts from its own φ (with or without the LQR's gain) and one backward pass."""

    def batch(pending: dict) -> dict:
        keys = list(pending)
        v = torch.cat([pending[k][0] for k in keys]).requires_grad_(True)
        sizes = [pending[k][0].shape[0] for k in keys]
        phi = torch.cat([pending[k][1].expand(r, -1, -1) for k, r in zip(keys, sizes, strict=True)])
        K = next((pending[k][2] for k in keys if pending[k][2] is not None), None)
        gain = None
        if K is not None:
            flags = [float(pending[k][2] is not None) for k in keys]
            gain = torch.cat([torch.full((r, 1), f, dtype=DTYPE) for r, f in zip(sizes, flags, strict=True)])
        totals = [J.sum() for J in rollout(plant, v, phi, tau, K, gain=gain)[0].split(sizes)]
        (grad,) = torch.autograd.grad(torch.stack(totals).sum(), v)
        return {k: (t.detach(), g) for k, t, g in zip(keys, totals, grad.split(sizes), strict=True)}

    return batch


def _bound(
    plant: Plant,
    delay: DelaySchedule | int,
    phis: Sequence[torch.Tensor] | None,
    horizon: int | None,
    restarts: int,
    iterations: int,
    seed: int,
) -> list[Bound]:
    """The bounds from the histories ``phis`` (H of them, each as :func:`clairvoyant_bound` takes φ;
    ``None``: the plant's own φ, H = 1).

    Batched over the histories: the LQR's closed loops, the starts and their stabilised v, the final
    rollouts, gradients and simulations. Each history's L-BFGS runs alone (H = 1) or in lockstep with
    the others (:func:`run_in_lockstep`)."""
    started = time.perf_counter()
    restarts = integer(restarts, "controller.restarts", minimum=1)
    iterations = integer(iterations, "controller.iterations", minimum=1)
    seed = random_seed(seed, "controller.seed")
    if not isinstance(delay, DelaySchedule):
        delay = make_delay(delay, plant)
    N = plant.horizon if horizon is None else integer(horizon, "horizon", minimum=1)
    phis = torch.stack([_history(plant, delay, phi) for phi in (phis if phis is not None else [None])])
    H, R = phis.shape[0], restarts
    tau = delay.sequence(N)  # the simulator's own draw: simulate() calls the same method
    lqr = AugmentedLQR(plant, delay)  # for a varying delay: designed at its bound b
    closed = simulate(plant, lqr, delay, horizon=N, phi=phis)
    # The LQR's gain stabilises the parametrisation only where its loop stays bounded on the true plant.
    gained = ~closed.diverged
    K = lqr.K if bool(gained.any()) else None
    drawn = [_starts(closed.u[h], restarts, seed) for h in range(H)]
    starts = drawn[0][1]
    u0 = torch.cat([u for u, _ in drawn])  # (H·R, N, m), history by history
    rows = phis.repeat_interleave(R, 0)
    gain = None if K is None else gained.to(DTYPE).repeat_interleave(R).unsqueeze(-1)
    v0 = stabilised(plant, u0, rows, tau, K, gain)
    with torch.no_grad():
        J0, _, diverged0 = rollout(plant, v0, rows, tau, K, gain=gain)
    # A start that diverges would dominate the summed cost at the clamp: it is dropped (cost inf).
    kept = (torch.isfinite(J0) & ~diverged0).view(H, R)
    gains = [lqr.K if bool(gained[h]) else None for h in range(H)]

    def job(h: int) -> Callable[[object], tuple[torch.Tensor, int]]:
        return lambda lockstep: _optimise(
            plant, v0.view(H, R, *v0.shape[1:])[h][kept[h]], phis[h], tau, gains[h], iterations, lockstep, h
        )

    if H == 1:
        found = [job(0)(None)]
    else:
        found = run_in_lockstep([job(h) for h in range(H)], _batched(plant, tau))
    v_all = v0.clone().view(H, R, *v0.shape[1:])
    for h, (v, _) in enumerate(found):
        v_all[h][kept[h]] = v
    v_all = v_all.view_as(v0)
    with torch.no_grad():
        costs, u, diverged = rollout(plant, v_all, rows, tau, K, gain=gain)
        costs = torch.where(torch.isfinite(costs) & ~diverged, costs, torch.inf).view(H, R)
    best = torch.argmin(costs, dim=1)
    u_best = u.view(H, R, *u.shape[1:])[torch.arange(H), best].clone()  # (H, N, m)
    grads = _gradients(plant, u_best, phis, tau)
    traj = simulate(plant, OpenLoop(u_best), delay, horizon=N, phi=phis)
    seconds = time.perf_counter() - started
    bounds = []
    for h, J in enumerate(traj.costs(plant)):
        J = float("inf") if J is None else J
        bounds.append(
            Bound(
                J=J,
                u=u_best[h],
                x=traj.x[h],
                x_del=traj.x_del[h],
                tau=traj.tau,
                phi=phis[h],
                restarts=restarts,
                starts=starts,
                costs=[float(c) for c in costs[h]],
                gradient=grads[h],
                converged=bool(np.isfinite(J) and grads[h] <= TOLERANCE * max(1.0, abs(J))),
                iterations=found[h][1],
                seconds=seconds,
            )
        )
    return bounds


def _optimise(
    plant: Plant,
    v0: torch.Tensor,
    phi: torch.Tensor,
    tau: np.ndarray,
    K: torch.Tensor | None,
    iterations: int,
    lockstep=None,
    key: int = 0,
) -> tuple[torch.Tensor, int]:
    """One history's L-BFGS over its kept starts ``v0`` ``(r, N, m)`` from φ ``(L, n)``: the optimised v
    and the iterations run. With a ``lockstep``, each evaluation is batched with the other runs'."""
    v = v0.clone().requires_grad_(True)
    if v.shape[0] == 0:
        return v.detach(), 0
    optimiser = _lbfgs(v, iterations)

    def closure() -> torch.Tensor:
        optimiser.zero_grad()
        if lockstep is not None:  # batched with other runs' starts (clairvoyant_bounds)
            total, v.grad = lockstep.evaluate(key, (v.detach(), phi.unsqueeze(0), K))
            return total
        total = rollout(plant, v, phi, tau, K)[0].sum()  # starts are independent: ∂Σ/∂v_r = ∂J_r/∂v_r
        total.backward()
        return total

    optimiser.step(closure)
    return v.detach(), int(optimiser.state[v].get("n_iter", 0))


def _lbfgs(v: torch.Tensor, iterations: int) -> torch.optim.LBFGS:
    """The optimiser of the bounds: L-BFGS on the inputs ``v``, strong-Wolfe line search, ``iterations``
    at most, converged at ‖∂J/∂v‖∞ ≤ :data:`TOLERANCE`."""
    return torch.optim.LBFGS(
        [v],
        lr=1.0,
        max_iter=iterations,
        max_eval=2 * iterations,
        tolerance_grad=TOLERANCE,
        tolerance_change=1e-15,
        history_size=50,
        line_search_fn="strong_wolfe",
    )


def rollout(
    plant: Plant,
    v: torch.Tensor,
    phi: torch.Tensor,
    tau: np.ndarray,
    K: torch.Tensor | None = None,
    band: tuple[int, float, float] | None = None,
    gain: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """J of eq. (2) and the inputs of each sequence ``v`` ``(R, N, m)`` from φ ``(L, n)`` under τ(k)
    (or from each row's own φ, ``(R, L, n)``; ``gain`` ``(R, 1)``: 1 where a row has the gain K, 0
    where its inputs are v itself).

    The differentiable twin of the simulator's loop: x(k+1) = plant.step(x(k), x(k−τ(k)), u(k), k) and
    the stage cost :meth:`Plant.cost_terms`, summed over k = 0 … N−1 (x(N) carries no cost). Without
    ``K`` the inputs are u(k) = v(k); with a gain K ``(m, n(τ_K+1))`` they are u(k) = v(k) − K z(k),
    z(k) = [x(k), …, x(k−τ_K)]: the same set of sequences, but v ↦ x goes through the stabilised loop,
    so the cost is well conditioned in v even where the open loop is unstable (Example 1 at τ = 3 has a
    Hessian in u of condition number 1e7 over 100 steps). States are clamped at the simulator's
    divergence limit (:func:`~dhp_torch.dynamics.simulate.divergence_limit`), below which the rollout is the
    simulator's run exactly. Returns J ``(R,)``, u ``(R, N, m)`` and ``(R,)`` flags of the runs that
    passed the limit (the simulator's ``diverged``).

    ``band = (k_s, β, μ)`` adds μ Σ_{k=k_s}^{N} Σ_i max(0, |x_i(k)| − β)² to J: the quadratic penalty of
    leaving the settling band |x_i(k)| ≤ β from step k_s on (``settling_bound``).
    """
    R, N, _ = v.shape
    b, limit, states = _start(phi, R)
    low = -limit
    span = 0 if K is None else K.shape[1] // plant.n  # τ_K + 1 states in z(k)
    J = v.new_zeros(R)
    inputs, unclamped = [], []
    for k in range(N):
        x, x_del = states[k + b], states[k + b - int(tau[k])]
        u = v[:, k]
        if K is not None:
            z = torch.cat(states[k + b - span + 1 : k + b + 1][::-1], dim=-1)  # [x(k), …, x(k−τ_K)]
            u = u - (z @ K.T if gain is None else gain * (z @ K.T))
        inputs.append(u)
        J = J + plant.cost_terms(x, u, x_del)  # eq. (2)
        # eq. (1); beyond the simulator's divergence limit a run has diverged anyway: clamped there, its
        # cost stays finite (a diverging start or line-search trial cannot turn the sum into NaN)
        x_next = plant.step(x, x_del, u, torch.full((R,), k))
        unclamped.append(x_next.detach())
        states.append(x_next.clamp(low, limit))
    diverged = ~(torch.stack(unclamped).abs() <= limit).all(-1).all(0)  # some state past the limit (or NaN)
    if band is not None:
        k_s, beta, mu = band
        outside = (torch.stack(states[k_s + b :], dim=1).abs() - beta).clamp_min(0.0)
        J = J + mu * (outside**2).sum((1, 2))
    return J, torch.stack(inputs, dim=1), diverged


def _start(phi: torch.Tensor, R: int) -> tuple[int, torch.Tensor | float, list[torch.Tensor]]:
    """b, the divergence limit and the states x(−b) … x(0) of ``R`` rows (``states[k + b]`` = x(k)), from
    one φ ``(L, n)`` (a float limit) or each row's own ``(R, L, n)`` (a ``(R, 1)`` limit)."""
    if phi.ndim == 3:
        return phi.shape[1] - 1, divergence_limit(phi).unsqueeze(-1), list(phi.flip(1).transpose(0, 1))
    limit = float(divergence_limit(phi.unsqueeze(0)))
    return phi.shape[0] - 1, limit, list(phi.flip(0).unsqueeze(1).expand(-1, R, -1))


def _gradient(plant: Plant, u: torch.Tensor, phi: torch.Tensor, tau: np.ndarray) -> float:
    """‖∂J/∂u‖∞ of one input sequence ``(N, m)`` (in u itself, not in the stabilised v)."""
    return _gradients(plant, u.unsqueeze(0), phi.unsqueeze(0), tau)[0]


def _gradients(plant: Plant, u: torch.Tensor, phis: torch.Tensor, tau: np.ndarray) -> list[float]:
    """‖∂J/∂u‖∞ of each input sequence ``(H, N, m)`` from its own φ ``(H, L, n)`` (in u itself)."""
    u = u.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(
        rollout(plant, u, phis, tau)[0].sum(), u
    )  # rows independent: ∂Σ/∂u_h = ∂J_h/∂u_h
    return [float(v) for v in g.abs().flatten(1).amax(-1)]


def _history(plant: Plant, delay: DelaySchedule, phi: torch.Tensor | None) -> torch.Tensor:
    """φ(0), φ(−1), …, φ(−b) ``(b+1, n)``: the plant's own, or the first b+1 states of ``phi``."""
    L = delay.bound + 1
    if phi is None:
        return plant.initial_history(delay.bound)
    phi = torch.as_tensor(phi, dtype=DTYPE)
    if phi.ndim == 3 and phi.shape[0] == 1:
        phi = phi[0]
    if phi.ndim != 2 or phi.shape[0] < L or phi.shape[1] != plant.n:
        raise ValueError(f"phi must be (≥{L}, {plant.n}) or (1, ≥{L}, {plant.n}), got {tuple(phi.shape)}")
    return phi[:L].clone()


def _starts(u_lqr: torch.Tensor, restarts: int, seed: int) -> tuple[torch.Tensor, list[str]]:
    """The ``(restarts, N, m)`` starting inputs and their names (:func:`clairvoyant_bound`).

    ``lqr``: the LQR's closed-loop inputs on the true plant ``(N, m)`` (0 after a divergence);
    ``zero``: u = 0; ``lqr+noise<j>``: the LQR's inputs plus seeded Gaussian noise of
    :data:`PERTURBATION` times their RMS.
    """
    u_lqr = torch.nan_to_num(u_lqr, nan=0.0)
    starts, names = [u_lqr, torch.zeros_like(u_lqr)], ["lqr", "zero"]
    rms = float(u_lqr.pow(2).mean().sqrt()) or 1.0
    gen = torch.Generator().manual_seed(seed)
    for j in range(1, restarts - 1):
        starts.append(u_lqr + PERTURBATION * rms * torch.randn(u_lqr.shape, generator=gen, dtype=DTYPE))
        names.append(f"lqr+noise{j}")
    return torch.stack(starts[:restarts]), names[:restarts]


def stabilised(
    plant: Plant,
    u: torch.Tensor,
    phi: torch.Tensor,
    tau: np.ndarray,
    K: torch.Tensor | None,
    gain: torch.Tensor | None = None,
) -> torch.Tensor:
    """The v ``(R, N, m)`` for which :func:`rollout` with gain K plays the inputs u ``(R, N, m)``, from φ
    ``(L, n)`` or each row's own ``(R, L, n)`` (``gain`` ``(R, 1)``: 1 where a row has the gain, 0
    where its v is u itself, as in :func:`rollout`).

    v(k) = u(k) + K z(k) along the run of u (its feedback −K z(k) then cancels); v = u without K.
    """
    if K is None:
        return u.clone()

    R, N, _ = u.shape
    b, limit, states = _start(phi, R)
    span = K.shape[1] // plant.n
    v = []
    with torch.no_grad():
        for k in range(N):
            x, x_del = states[k + b], states[k + b - int(tau[k])]
            z = torch.cat(states[k + b - span + 1 : k + b + 1][::-1], dim=-1)
            v.append(u[:, k] + (z @ K.T if gain is None else gain * (z @ K.T)))
            states.append(plant.step(x, x_del, u[:, k], torch.full((R,), k)).clamp(-limit, limit))
    return torch.stack(v, dim=1)
