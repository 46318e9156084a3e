"""What a linear controller can reach on a linear plant with a time-varying F(k), without and with its phase.

    python experiments/phase_gain.py [--plant example1] [--taus 1 2 3 4]

The clairvoyant bound J* knows F(k) at every step. A controller that reads only the window
z(k) = [x(k), …, x(k−τ)] is time-invariant; this script measures how far the best such linear law
u = −K z can come to J*, and what a law that knows the phase of F(k) needs, on the true plant of
eq. (1) (f = 0, F(k) a function of k such as Example 1's cos k), from the plant's history φ:

- **LQR**: the exact-delay LQR of the nominal plant (F = 0), for reference.
- **stochastic LQR**: the mean-square LQR that is given H, E and the arcsine law of F = cos θ.
- **best K, phase-averaged**: the gain of least mean J over ``--phases`` shifted copies of F,
  F(k + k₀) for k₀ = ``--offset`` … ``--offset`` + phases − 1 (never the evaluation's k₀ = 0), by
  L-BFGS from both LQR gains: a design for a plant whose phase is unknown, evaluated at k₀ = 0.
- **best K, tuned to k₀ = 0**: the same search on the evaluation itself. Not a design: with one
  fixed φ and F(k) known along it, a gain can fit the one transient; it shows only that the gap
  of a time-invariant law comes from not knowing the phase.
- **K_k, scheduled**: the time-varying LQR of the true plant, a Riccati recursion through
  ∂x(k+1)/∂(x, x(k−τ), u) at each k over twice ``--fit`` steps; it reaches J*.
- **K(θ), h harmonics**: with F(k) periodic in k with period 2π, K_k is a function of the phase
  θ = k mod 2π. Its least-squares fit by a Fourier series of h harmonics in θ (over ``--fit`` steps)
  is evaluated: what a law that reads (cos θ, sin θ) must be able to represent.

Each column is J at k₀ = 0 and its gap J/J* − 1. The searches are local (evidence, not bounds). One
thread; deterministic.
"""

from __future__ import annotations

import argparse
import functools

import numpy as np
import torch

from dhp_torch import make_plant
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.stochastic_lqr import StochasticLQR
from dhp_torch.analysis.bound import clairvoyant_bound
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.builders import make_delay


def rollout(plant, K, tau: int, offsets: torch.Tensor) -> torch.Tensor:
    """J of u = −K z(k) on the true plant from φ, one per phase shift k₀ of F(k + k₀), ``(P,)``.

    ``K`` is one gain ``(m, n(τ+1))`` or a time-varying law ``K(k)`` that returns one.
    """
    gain_at = K if callable(K) else lambda k: K
    P = offsets.numel()
    window = plant.initial_history(tau).unsqueeze(0).expand(P, -1, -1)  # (P, τ+1, n), newest first
    J = torch.zeros(P, dtype=DTYPE)
    for k in range(plant.horizon):
        u = -window.flatten(1) @ gain_at(k).T
        x, x_del = window[:, 0], window[:, tau]
        J = J + plant.cost_terms(x, u, x_del)
        x_next = plant.step(x, x_del, u, offsets + k)
        window = torch.cat((x_next.unsqueeze(1), window[:, :-1]), dim=1)
    return J


EVALUATION = torch.tensor([0])
"""The evaluation's phase shift k₀ = 0: F(k) as the plant gives it."""


def evaluated(plant, K, tau: int) -> float:
    """J from φ at k₀ = 0 of a gain or a time-varying law (:func:`rollout`)."""
    with torch.no_grad():
        return float(rollout(plant, K, tau, EVALUATION)[0])


def best_gain(plant, starts: list[torch.Tensor], tau: int, offsets: torch.Tensor) -> torch.Tensor:
    """The gain of least mean rollout J over ``offsets`` found by L-BFGS from each start."""
    best, best_J = None, np.inf
    for start in starts:
        K = search(plant, start, tau, offsets)
        with torch.no_grad():
            J = float(rollout(plant, K, tau, offsets).mean())
        if np.isfinite(J) and J < best_J:
            best, best_J = K, J
    return best


def search(plant, start: torch.Tensor, tau: int, offsets: torch.Tensor) -> torch.Tensor:
    """L-BFGS (strong Wolfe) on the mean rollout J over ``offsets`` from the gain ``start``."""
    K = start.clone().requires_grad_(True)
    opt = torch.optim.LBFGS([K], max_iter=500, tolerance_grad=1e-10, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        J = rollout(plant, K, tau, offsets).mean()
        J.backward()
        return J

    opt.step(closure)
    return K.detach()


def scheduled_gains(plant, tau: int, steps: int) -> list[torch.Tensor]:
    """K_k, k = 0 … steps−1, of the time-varying LQR of the true plant over ``steps`` steps (terminal
    value 0), on z = [x(k), …, x(k−τ)] with the stage weight of eq. (2)."""
    n, m = plant.n, plant.m
    N = n * (tau + 1)
    Qz = torch.zeros(N, N, dtype=DTYPE)
    Qz[:n, :n] = plant.Q
    Qz[-n:, -n:] -= plant.gamma2 * torch.eye(n, dtype=DTYPE)
    zeros = (torch.zeros(1, n, dtype=DTYPE),) * 2 + (torch.zeros(1, m, dtype=DTYPE),)
    P, gains = torch.zeros(N, N, dtype=DTYPE), [None] * steps
    for k in reversed(range(steps)):
        step = functools.partial(at_step, plant, torch.tensor([k]))
        A, Ad, B = torch.autograd.functional.jacobian(step, zeros)
        Phi = torch.zeros(N, N, dtype=DTYPE)
        Phi[:n, :n], Phi[n:, :-n] = A[:, 0], torch.eye(N - n, dtype=DTYPE)
        Phi[:n, -n:] += Ad[:, 0]
        Gamma = torch.zeros(N, m, dtype=DTYPE)
        Gamma[:n] = B[:, 0]
        K = torch.linalg.solve(plant.R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)
        gains[k] = K
        P = Qz + Phi.T @ P @ (Phi - Gamma @ K)
    return gains


def at_step(plant, k: torch.Tensor, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """x(k+1) of the true plant at step k for one state (the Riccati recursion's Jacobians)."""
    return plant.step(x, x_del, u, k)[0]


def fourier(theta: torch.Tensor, h: int) -> torch.Tensor:
    """[1, cos θ, sin θ, …, cos hθ, sin hθ] ``(len(θ), 2h+1)``."""
    cols = [torch.ones_like(theta)]
    for j in range(1, h + 1):
        cols += [torch.cos(j * theta), torch.sin(j * theta)]
    return torch.stack(cols, 1)


def harmonic_gain(C: torch.Tensor, h: int, k: int, m: int = 1) -> torch.Tensor:
    """K(θ) at θ = k mod 2π from the Fourier coefficients C ``(2h+1, m·N)``, ``(m, N)``."""
    return (fourier(torch.tensor([k % (2 * np.pi)], dtype=DTYPE), h) @ C).reshape(m, -1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="example1")
    ap.add_argument("--taus", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--phases", type=int, default=64, help="phase shifts k₀ the averaged design sees")
    ap.add_argument("--offset", type=int, default=100, help="the first design shift k₀")
    ap.add_argument("--harmonics", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--fit", type=int, default=400, help="steps of K_k fitted by the Fourier series")
    args = ap.parse_args()
    torch.set_num_threads(1)
    plant = make_plant(args.plant)
    if plant.uncertainty_structure() is None:
        raise SystemExit(f"plant {args.plant!r} declares no uncertainty structure H, E: nothing to measure")
    design = torch.arange(args.offset, args.offset + args.phases)
    print(f"{args.plant}, true plant, J from φ (gap to the clairvoyant bound J*):")
    for tau in args.taus:
        delay = make_delay(tau, plant)
        J_star = clairvoyant_bound(plant, delay).J
        cols = {"J*": J_star}
        lqr = AugmentedLQR(plant, delay).K
        slqr = StochasticLQR(plant, delay, distribution="arcsine").K
        cols["LQR"] = evaluated(plant, lqr, tau)
        cols["stochastic LQR"] = evaluated(plant, slqr, tau)
        cols["best K, phase-averaged"] = evaluated(plant, best_gain(plant, [lqr, slqr], tau, design), tau)
        cols["best K, tuned to k0=0"] = evaluated(plant, best_gain(plant, [lqr, slqr], tau, EVALUATION), tau)
        gains = scheduled_gains(plant, tau, 2 * args.fit)[: args.fit]
        cols["K_k, scheduled"] = evaluated(plant, lambda k, gains=gains: gains[k], tau)
        Y = torch.stack([K.flatten() for K in gains])
        theta = torch.remainder(torch.arange(args.fit, dtype=DTYPE), 2 * np.pi)
        for h in args.harmonics:
            C = torch.linalg.lstsq(fourier(theta, h), Y).solution
            law = functools.partial(harmonic_gain, C, h, m=plant.m)
            cols[f"K(θ), {h} harm."] = evaluated(plant, law, tau)
        row = " | ".join(f"{name} {J:.4f} ({J / J_star - 1:+.1%})" for name, J in cols.items())
        print(f"  τ={tau}: {row}", flush=True)


if __name__ == "__main__":
    main()
