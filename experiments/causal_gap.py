"""The price of not knowing F(k): how close can any causal controller come to the clairvoyant bound J*?

J* (:mod:`dhp_torch.analysis.bound`) knows every future F(k). On a linear plant of eq. (1) whose F(k)
is drawn independently at every step, no controller that sees only x(k) and its past can know
F(k) before choosing u(k), so it cannot match J* on a given draw except by luck. This script measures
that gap over many draws of F, for a plant of the suite (``dhp_torch.benchmarks``) with f = 0 and a
scalar i.i.d. uniform F(k), from the plant's own φ over its own horizon N:

- **J\\* per draw**, exactly: with F(0…N−1) known the problem is a time-varying linear-quadratic one,
  solved by the backward Riccati recursion on the delay-augmented state z(k) = [x(k), …, x(k−τ)]
  (stage weight blkdiag(Q, 0, …, 0, −γ²I) and R, terminal weight 0). It is checked against the
  package's numerical bound on the suite's own draw (the bound is an L-BFGS minimum, so it can
  only lie above).
- **The best causal controller in expectation**: the finite-horizon dynamic programme of the
  multiplicative-noise plant, z(k+1) = (Φ + f Φ₁) z + (Γ + f Γ₁) u with f uniform in [−1, 1]
  (σ² = 1/3), whose policy is optimal over *all* causal policies for the mean cost (the value is
  quadratic at every stage: the classical result for linear plants with white multiplicative
  noise). Its mean cost is z(0)ᵀ P(0) z(0) exactly, and each draw's J is simulated.
- The nominal exact-delay LQR (``controller=lqr``) and the stationary stochastic LQR
  (``controller=stochastic_lqr``), each draw simulated by the package's own simulator.

The ratio mean J(best causal) / mean J* − 1 is the least gap any causal controller has *on average*
over draws: a target of 5 % of J* on a plant where this ratio is 20 % can be met on one draw only by
chance.

    python experiments/causal_gap.py --plant slow_unstable4 --draws 200
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from dhp_torch.algorithms.classical import AugmentedLQR, augment
from dhp_torch.algorithms.stochastic_lqr import StochasticLQR
from dhp_torch.analysis.bound import clairvoyant_bound
from dhp_torch.benchmarks.plants import SUITE
from dhp_torch.dynamics.builders import make_delay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants.uncertainty import Uncertainty

SIGMA2 = 1.0 / 3.0
"""E f² of f uniform in [−1, 1], the law of ``uncertainty.kind=random``."""


def matrices(plant, tau: int) -> dict:
    """Φ, Γ, Φ₁, Γ₁, the stage weights and z(0) of the delay-augmented plant (f = 0 checked)."""
    A, Ad, B = (getattr(plant, k).numpy() for k in ("A", "Ad", "B"))
    H, E1, E2, Ed = (getattr(plant, k).numpy() for k in ("H", "E1", "E2", "Ed"))
    n = B.shape[0]
    Phi, Gamma = augment(A, Ad, B, tau)
    Phi1 = np.zeros_like(Phi)
    Phi1[:n, :n] = H @ E1
    Phi1[:n, -n:] += H @ Ed
    Gamma1 = np.zeros_like(Gamma)
    Gamma1[:n] = H @ E2
    Qz = np.zeros_like(Phi)
    Qz[:n, :n] = plant.Q.numpy()
    Qz[-n:, -n:] -= plant.gamma2 * np.eye(n)
    x0 = plant.x0.numpy()
    return {
        "Phi": Phi,
        "Gamma": Gamma,
        "Phi1": Phi1,
        "Gamma1": Gamma1,
        "Qz": Qz,
        "R": plant.R.numpy(),
        "z0": np.tile(x0, tau + 1),
        "N": plant.horizon,
    }


def f_sequence(seed: int, N: int) -> np.ndarray:
    """f(0…N−1) of ``uncertainty.kind=random`` with ``seed``: the package's own draws."""
    return Uncertainty("random", seed=seed)(torch.arange(N)).numpy()


def clairvoyant(M: dict, f: np.ndarray) -> float:
    """J* of one draw: the time-varying LQ problem with known Φ(k) = Φ + f(k)Φ₁, Γ(k) = Γ + f(k)Γ₁."""
    P = np.zeros_like(M["Qz"])
    for k in reversed(range(M["N"])):
        Phi, Gamma = M["Phi"] + f[k] * M["Phi1"], M["Gamma"] + f[k] * M["Gamma1"]
        S = M["R"] + Gamma.T @ P @ Gamma
        L = Gamma.T @ P @ Phi
        P = M["Qz"] + Phi.T @ P @ Phi - L.T @ np.linalg.solve(S, L)
    z0 = M["z0"]
    return float(z0 @ P @ z0)


def causal_programme(M: dict) -> tuple[list[np.ndarray], float]:
    """The finite-horizon optimal causal gains K(0…N−1) for the mean cost, and that mean cost."""
    Phi, Gamma, Phi1, Gamma1 = M["Phi"], M["Gamma"], M["Phi1"], M["Gamma1"]
    P = np.zeros_like(M["Qz"])
    gains = []
    for _ in range(M["N"]):
        S = M["R"] + Gamma.T @ P @ Gamma + SIGMA2 * Gamma1.T @ P @ Gamma1
        L = Gamma.T @ P @ Phi + SIGMA2 * Gamma1.T @ P @ Phi1
        K = np.linalg.solve(S, L)
        P = M["Qz"] + Phi.T @ P @ Phi + SIGMA2 * Phi1.T @ P @ Phi1 - L.T @ K
        gains.append(K)
    z0 = M["z0"]
    return gains[::-1], float(z0 @ P @ z0)


def rollout(M: dict, f: np.ndarray, gains: list[np.ndarray]) -> float:
    """J of the time-varying gains u(k) = −K(k) z(k) on one draw of f."""
    z, J = M["z0"].copy(), 0.0
    for k in range(M["N"]):
        u = -gains[k] @ z
        J += float(z @ M["Qz"] @ z + u @ M["R"] @ u)
        z = (M["Phi"] + f[k] * M["Phi1"]) @ z + (M["Gamma"] + f[k] * M["Gamma1"]) @ u
    return J


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plant", default="slow_unstable4", help="a suite plant with f = 0 and F random")
    parser.add_argument("--draws", type=int, default=200, help="draws of F(0…N−1), seeds 0 … draws−1")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    b = SUITE[args.plant]
    plant = b.build()
    if b.F != "random" or getattr(plant, "f_spec", "zero") != "zero" or not isinstance(b.delay, int):
        print(f"error: {args.plant} is not a linear plant with i.i.d. F(k) and a constant τ", file=sys.stderr)
        return 2
    tau, suite_seed = b.delay, plant.F.seed
    M = matrices(plant, tau)
    delay = make_delay(tau)
    gains, mean_causal = causal_programme(M)
    lqr, stochastic = AugmentedLQR(plant, delay), StochasticLQR(plant, delay, distribution="uniform")

    # the exact J* against the package's numerical bound, on the suite's own draw
    exact = clairvoyant(M, f_sequence(suite_seed, M["N"]))
    numeric = clairvoyant_bound(plant, delay).J
    print(f"{args.plant}, the suite's draw (seed {suite_seed}): J* exact {exact:.4f}, bound {numeric:.4f}")
    suite_lqr = simulate(plant, lqr, delay).metrics(plant)["cost"]
    print(
        f"  nominal LQR {suite_lqr:.4f} (+{100 * (suite_lqr / exact - 1):.1f} %), "
        f"best causal {rollout(M, f_sequence(suite_seed, M['N']), gains):.4f}"
    )

    rows = {
        "J* (knows every F(k))": [],
        "best causal, finite-horizon DP": [],
        "nominal LQR": [],
        "stationary stochastic LQR": [],
    }
    for s in range(args.draws):
        plant.F = Uncertainty("random", seed=s)
        f = f_sequence(s, M["N"])
        rows["J* (knows every F(k))"].append(clairvoyant(M, f))
        rows["best causal, finite-horizon DP"].append(rollout(M, f, gains))
        rows["nominal LQR"].append(simulate(plant, lqr, delay).metrics(plant)["cost"])
        rows["stationary stochastic LQR"].append(simulate(plant, stochastic, delay).metrics(plant)["cost"])
    star = np.array(rows["J* (knows every F(k))"])
    print(f"\n{args.draws} draws of F (seeds 0-{args.draws - 1}), horizon N = {M['N']}, τ = {tau}")
    print("| controller | mean J | mean J / mean J* − 1 | median of J / J* − 1 | draws within 5 % of J* |")
    print("|---|---|---|---|---|")
    for name, values in rows.items():
        v = np.array(values)
        print(
            f"| {name} | {v.mean():.3f} | {100 * (v.mean() / star.mean() - 1):+.1f} % | "
            f"{100 * np.median(v / star - 1):+.1f} % | {int(np.sum(v <= 1.05 * star))}/{len(v)} |"
        )
    print(f"\nthe DP's mean cost z(0)ᵀP(0)z(0): {mean_causal:.3f} (the simulated mean above estimates it)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
