"""The clairvoyant bound J* on Examples 1 and 2, beside the exact-delay LQR and u = 0.

``python experiments/bound.py`` prints, for Example 1 (F(k) = cos k, f = 0) at τ = 2, J* by the
optimiser of :func:`dhp_torch.analysis.bound.clairvoyant_bound` and by an independent time-varying Riccati
recursion on the delay-augmented state (their relative difference), the time taken; for Example 2
(F(k) = sin k, f ≠ 0) at τ = 2, J* with the spread of its starts; and, for each, J of
``controller=lqr`` and ``controller=zero`` with their gaps J/J* − 1. ``--random`` adds the tables'
random delays (Rand[1,5] for Example 1, Rand[4,8] for Example 2, seed 0 as ``delay=random``), where
the LQR is designed at the bound b. One thread; every number is from the plant's own φ and horizon.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from dhp_torch import make_plant
from dhp_torch.algorithms.classical import AugmentedLQR, ZeroController
from dhp_torch.analysis.bound import clairvoyant_bound
from dhp_torch.dynamics.delays import ConstantDelay, DelaySchedule, RandomDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import Plant


def riccati_bound(plant: Plant, F, tau: int) -> float:
    """Exact min of eq. (2) for a linear plant (f = 0) with a known F(k) under a constant τ ≥ 1.

    Time-varying LQ on z(k) = [x(k), …, x(k−τ)]: Φ(k)'s first block row [A + F(k)HE1, 0, …, Ad + F(k)HEd],
    Γ(k) = [B + F(k)HE2; 0], stage weight blkdiag(Q, 0, …, −γ²I) and R; backward Riccati from P(N) = 0.
    """
    A, Ad, B, H, E1, E2, Ed = (
        M.numpy() for M in (plant.A, plant.Ad, plant.B, plant.H, plant.E1, plant.E2, plant.Ed)
    )
    Q, R = plant.Q.numpy(), plant.R.numpy()
    n, m = B.shape
    nz = n * (tau + 1)
    Qz = np.zeros((nz, nz))
    Qz[:n, :n] = Q
    Qz[-n:, -n:] -= plant.gamma2 * np.eye(n)
    P = np.zeros((nz, nz))
    for k in reversed(range(plant.horizon)):
        Phi = np.zeros((nz, nz))
        Phi[:n, :n] = A + F(k) * H @ E1
        Phi[:n, -n:] = Ad + F(k) * H @ Ed
        Phi[n:, :-n] = np.eye(n * tau)
        Gamma = np.zeros((nz, m))
        Gamma[:n] = B + F(k) * H @ E2
        K = np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)
        P = Qz + Phi.T @ P @ Phi - Phi.T @ P @ Gamma @ K
    z0 = plant.initial_history(tau).numpy().reshape(-1)
    return float(z0 @ P @ z0)


def comparators(plant: Plant, delay: DelaySchedule, J_star: float) -> str:
    """J of controller=lqr and controller=zero, each with its gap J/J* − 1."""
    out = []
    for name, controller in (("lqr", AugmentedLQR(plant, delay)), ("zero", ZeroController(plant))):
        J = simulate(plant, controller, delay).cost(plant)
        out.append(
            "  J(" + name + ") = " + ("diverged" if J is None else f"{J:.6f} (gap {J / J_star - 1:+.1%})")
        )
    return "\n".join(out)


def show(title: str, plant: Plant, delay: DelaySchedule, restarts: int, iterations: int) -> float:
    bound = clairvoyant_bound(plant, delay, restarts=restarts, iterations=iterations)
    spread = max(bound.costs) - min(bound.costs)
    print(f"{title}, {delay.label()}, N = {plant.horizon}")
    print(
        f"  J* = {bound.J:.9f}  ({bound.seconds:.1f} s, {bound.iterations} L-BFGS iterations, "
        f"converged={bound.converged}, ‖∂J/∂u‖∞ = {bound.gradient:.1e})"
    )
    costs = ", ".join(f"{name} {c:.9f}" for name, c in zip(bound.starts, bound.costs, strict=True))
    print(f"  starts after optimisation: {costs}; spread {spread:.1e}")
    print(comparators(plant, delay, bound.J))
    return bound.J


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--restarts", type=int, default=4)
    parser.add_argument("--iterations", type=int, default=500)
    parser.add_argument(
        "--random", action="store_true", help="add Rand[1,5] (Example 1) and Rand[4,8] (Example 2)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)

    example1 = make_plant("example1")
    J_star = show("Example 1", example1, ConstantDelay(2), args.restarts, args.iterations)
    J_ref = riccati_bound(example1, np.cos, 2)
    print(
        f"  time-varying Riccati J* = {J_ref:.9f}; relative difference {abs(J_star - J_ref) / abs(J_ref):.1e}"
    )
    example2 = make_plant("example2")
    show("Example 2", example2, ConstantDelay(2), args.restarts, args.iterations)
    if args.random:
        show("Example 1", example1, RandomDelay(1, 5, seed=0), args.restarts, args.iterations)
        show("Example 2", example2, RandomDelay(4, 8, seed=0), args.restarts, args.iterations)


if __name__ == "__main__":
    main()
