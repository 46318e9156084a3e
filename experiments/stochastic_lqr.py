"""The multiplicative-noise LQR (controller=stochastic_lqr) checked against an independent SDP, and its J.

``python experiments/stochastic_lqr.py`` prints two Markdown tables:

1. Example 1 at τ = 2 and Example 2 at τ = 1…4, for both laws of f (uniform, σ² = 1/3; arcsine,
   σ² = 1/2): whether the mean-square stabilising solution exists, ρ_ms of the closed loop, the
   predicted mean cost z0ᵀPz0 − γ²Σφᵀφ from this package's solver (value iteration, then policy
   iteration) and from a cvxpy SDP (the maximal P of the Riccati inequality, which is the stabilising
   solution), their relative difference (target < 0.5 %), and max |K − K_SDP| (K_SDP = the gain (GR-K)
   of the SDP's P).
2. J of eq. (2) over the plant's horizon on the *true* plant (F(k) = cos k or sin k, Example 2's f) by
   :func:`dhp_torch.evaluate.evaluation`, beside controller=lqr's J; the same with f = 0 (the design
   ignores Example 2's nonlinear f); the predicted mean J and the mean J over 4000 paths of the plant
   with f = 0 and F(k) = f(k)·I, f i.i.d. from the law (what P predicts), with its standard error.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from dhp_torch import DTYPE
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.stochastic_lqr import NoisySystem, StochasticLQR, stochastic_lqr_exists
from dhp_torch.config import CONFIG_DIR
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.evaluate import evaluation
from dhp_torch.plants import Plant, build_plant

LAWS = ("uniform", "arcsine")
CASES = [("example1", 2), *(("example2", tau) for tau in (1, 2, 3, 4))]
PATHS = 4000


def plant_of(name: str, *overrides: str) -> Plant:
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return build_plant(compose("evaluate", overrides=[f"plant={name}", *overrides]).plant)


def sdp_solution(s: NoisySystem) -> np.ndarray:
    """max tr P s.t. [[S(P), L(P)], [L(P)ᵀ, Qz + ΦᵀPΦ + σ²Φ₁ᵀPΦ₁ − P]] ⪰ 0 (the Riccati inequality)."""
    N = s.Gamma.shape[0]
    P = cp.Variable((N, N), symmetric=True)
    S = s.R + s.Gamma.T @ P @ s.Gamma + s.sigma2 * s.Gamma1.T @ P @ s.Gamma1
    L = s.Gamma.T @ P @ s.Phi + s.sigma2 * s.Gamma1.T @ P @ s.Phi1
    W = s.Qz + s.Phi.T @ P @ s.Phi + s.sigma2 * s.Phi1.T @ P @ s.Phi1 - P
    M = cp.bmat([[S, L], [L.T, W]])
    problem = cp.Problem(cp.Maximize(cp.trace(P)), [(M + M.T) / 2 >> 0])
    problem.solve(solver=cp.CLARABEL)
    if problem.status != cp.OPTIMAL:
        raise RuntimeError(f"SDP: {problem.status}")
    return (P.value + P.value.T) / 2


def monte_carlo(plant: Plant, ctrl: StochasticLQR, law: str, seed: int = 0) -> tuple[float, float]:
    """Mean and standard error of J over :data:`PATHS` paths with F(k) = f(k) I, f i.i.d. per path."""
    tau, steps = ctrl.tau, plant.horizon
    gen = torch.Generator().manual_seed(seed)
    window = plant.initial_history(tau).expand(PATHS, tau + 1, plant.n).clone()
    J = torch.zeros(PATHS, dtype=DTYPE)
    for k in range(steps):
        x, x_del = window[:, 0], window[:, tau]
        u = ctrl(k, x_del, window)
        J += (
            ((x @ plant.Q) * x).sum(-1) + ((u @ plant.R) * u).sum(-1) - plant.gamma2 * (x_del * x_del).sum(-1)
        )
        r = torch.rand(PATHS, generator=gen, dtype=DTYPE)
        fk = 2 * r - 1 if law == "uniform" else torch.cos(2 * math.pi * r)
        plant.F = lambda _k, fk=fk: fk
        x_next = plant.step(x, x_del, u, torch.full((PATHS,), k))
        window = torch.cat((x_next[:, None], window[:, :-1]), dim=1)
    return J.mean().item(), J.std().item() / math.sqrt(PATHS)


def fmt(value: float | None, spec: str = ".4f") -> str:
    return "—" if value is None else format(value, spec)


def main() -> None:
    torch.set_num_threads(1)
    print("| plant | τ | law | exists | ρ_ms | z0ᵀPz0 (solver) | z0ᵀPz0 (SDP) | rel. diff | max abs ΔK |")
    print("|---|---|---|---|---|---|---|---|---|")
    designed = {}
    for name, tau in CASES:
        plant = plant_of(name)
        for law in LAWS:
            ok, reason = stochastic_lqr_exists(plant, tau, law)
            if not ok:
                print(f"| {name} | {tau} | {law} | does not exist ({reason}) | | | | | |")
                continue
            ctrl = StochasticLQR(plant, ConstantDelay(tau), distribution=law)
            designed[name, tau, law] = ctrl
            z0 = ctrl.z(plant.initial_history(tau)[None])[0].numpy()
            P_sdp = sdp_solution(ctrl.system)
            K_sdp = ctrl.system.gain(P_sdp)
            ours, sdp = float(z0 @ ctrl.P.numpy() @ z0), float(z0 @ P_sdp @ z0)
            dK = float(np.abs(ctrl.K.numpy() - K_sdp).max())
            print(
                f"| {name} | {tau} | {law} | yes | {ctrl.ms_radius:.4f} | {ours:.6f} | {sdp:.6f} | "
                f"{abs(ours - sdp) / abs(sdp):.2e} | {dK:.2e} |"
            )
    print()
    print(
        "| plant | τ | law | J (stochastic_lqr) | J (lqr) | J, f = 0 (stochastic_lqr) | J, f = 0 (lqr) "
        "| predicted mean J | MC mean J ± s.e. |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for (name, tau, law), ctrl in designed.items():
        delay = ConstantDelay(tau)
        J = []
        for plant in (plant_of(name), plant_of(name, "plant.f=zero")):
            lqr = AugmentedLQR(plant, delay)
            J += [evaluation(plant, c, delay)[0]["cost"] for c in (ctrl, lqr)]
        predicted = ctrl.value(plant.initial_history(tau)[None]).item()
        mean, se = monte_carlo(plant, ctrl, law)  # the f = 0 plant: F is replaced by the i.i.d. draws
        cells = " | ".join(fmt(j) for j in J)
        print(f"| {name} | {tau} | {law} | {cells} | {predicted:.4f} | {mean:.4f} ± {se:.4f} |")


if __name__ == "__main__":
    main()
