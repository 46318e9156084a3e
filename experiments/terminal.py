"""Is the slow tail the training's or the controller's information? A local law near the origin.

    OMP_NUM_THREADS=1 python experiments/terminal.py [--plant example2] [--delay 4] [--select-seed 100] \
        [--seed 0] [--weights 1 3 10 30 100 300] [--radii 0.05 0.07 0.1 0.15 0.2 0.3]

The paper's action reads x(k) and x(k−τ) only. Near the origin the plant is its linearisation, whose
J-optimal law is the LQR of the delay-augmented state z(k) = [x(k), …, x(k−τ)], a law the paper's
action cannot represent. This script trains the paper's critic (the CLI's defaults, ``--ensemble``
members), linearises each member's *identified* model at the origin (∂x̂(k+1)/∂x(k), ∂/∂x(k−τ),
∂/∂u by autograd: what the samples know, not the plant's matrices), designs the LQR of that
linearisation on z(k) with state weight c·Q − γ²I (c = 1: J-optimal locally; c > 1: a faster local
law) by python-control's ``dlqr``, and plays the dual-mode controller

    u(k) = LQR_c(z(k))   while ‖z(k)‖∞ < r·‖x(0)‖∞,     u(k) = the trained action otherwise

on the true plant from φ, for every c of ``--weights`` and r of ``--radii`` (r = 0: the trained action
alone). It prints success, the median t_s over the settled members and the median J (a failed member
as ∞), first on the held-out seeds (``--select-seed``), where the pair (c, r) is chosen (least median
t_s among the pairs whose median J is within ``--j-slack`` of r = 0's, ties to the lower J), then on
``--seed`` at that pair only. One thread; deterministic.
"""

from __future__ import annotations

import argparse
import math
import statistics

import control
import numpy as np
import torch

import dhp_torch.api as api
from dhp_torch import make_plant
from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.classical import augment
from dhp_torch.builders import make_delay
from dhp_torch.simulate import simulate


def linearised_lqr(agent: api.ADPAgent, tau: int, c: float) -> torch.Tensor:
    """Per member, the LQR gain ``(E, m, n(τ+1))`` of the identified model's linearisation at the origin."""
    plant, E = agent.plant, agent.members
    n, m = plant.n, plant.m
    zero_x = torch.zeros(E, 1, n, dtype=torch.float64)
    zero_u = torch.zeros(E, 1, m, dtype=torch.float64)
    Jx, Jd, Ju = torch.autograd.functional.jacobian(agent.model, (zero_x, zero_x, zero_u))
    N = n * (tau + 1)
    Qz = np.zeros((N, N))
    Qz[:n, :n] = c * plant.Q.numpy() - plant.gamma2 * np.eye(n)
    gains = []
    for j in range(E):  # member j's next state depends on member j's inputs only
        A, Ad, B = (J[j, 0, :, j, 0].numpy() for J in (Jx, Jd, Ju))
        Phi, Gamma = augment(A, Ad, B, tau)
        K, _, _ = control.dlqr(Phi, Gamma, Qz, plant.R.numpy())
        gains.append(torch.as_tensor(np.asarray(K)))
    return torch.stack(gains)


class DualMode(Controller):
    """The local law −K_j z(k) while ‖z(k)‖∞ < radius, member j's trained action otherwise."""

    name = "dual_mode"

    def __init__(self, trained: Controller, K: torch.Tensor, tau: int, radius: float) -> None:
        self.trained, self.K, self.tau, self.radius = trained, K, tau, radius
        self.history_len = max(tau, trained.history_len)

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        u = self.trained(k, x_del, window[:, : self.trained.history_len + 1])
        z = window[:, : self.tau + 1].flatten(1)
        local = -torch.einsum("emN,eN->em", self.K, z)
        near = z.abs().amax(-1, keepdim=True) < self.radius  # the whole delay state, where LQR_c acts
        return torch.where(near, local, u)


def play(agent: api.ADPAgent, controller: Controller, tau: int) -> tuple[int, float | None, float]:
    """(settled members, median t_s of the settled, median J with a failed member as ∞) on the true plant."""
    plant, E = agent.plant, agent.members
    delay = make_delay(tau, plant)
    L = max(controller.history_len, delay.bound) + 1
    traj = simulate(plant, controller, delay, phi=plant.initial_history(L - 1).expand(E, L, plant.n))
    metrics = [traj.metrics(plant, j) for j in range(E)]
    ok = [bool(m["settled"]) and not m["diverged"] and m["cost"] is not None for m in metrics]
    ts = [m["settling_time"] for m, good in zip(metrics, ok, strict=True) if good]
    Js = [m["cost"] if good else math.inf for m, good in zip(metrics, ok, strict=True)]
    return sum(ok), (statistics.median(ts) if ts else None), statistics.median(Js)


def grid(args, seed: int, pairs: list[tuple[float, float]]) -> dict[tuple[float, float], tuple]:
    """Train at ``seed`` and play every (c, r) of ``pairs`` (r = 0: the trained action alone)."""
    plant = make_plant(args.plant)
    agent = api.DHP(plant, delay=args.delay, seed=seed, ensemble=args.ensemble)
    agent.learn()
    x0_size = float(plant.initial_history(0)[0].abs().max())
    gains = {c: linearised_lqr(agent, args.delay, c) for c in sorted({c for c, _ in pairs})}
    out = {}
    for c, r in pairs:
        law = DualMode(agent.controller, gains[c], args.delay, r * x0_size)
        out[(c, r)] = play(agent, law, args.delay)
    return out


def show(title: str, results: dict[tuple[float, float], tuple], E: int) -> None:
    print(f"\n### {title}\n| c | r | success | t_s median | J median |\n|---|---|---|---|---|")
    for (c, r), (ok, ts, J) in results.items():
        print(f"| {c:g} | {r:g} | {ok}/{E} | {ts if ts is not None else '—'} | {J:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="example2")
    ap.add_argument("--delay", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--select-seed", type=int, default=100)
    ap.add_argument("--ensemble", type=int, default=5)
    ap.add_argument("--weights", type=float, nargs="+", default=[1, 3, 10, 30, 100, 300])
    ap.add_argument("--radii", type=float, nargs="+", default=[0.05, 0.07, 0.1, 0.15, 0.2, 0.3])
    ap.add_argument("--j-slack", type=float, default=0.005, help="relative J allowed above r = 0's")
    args = ap.parse_args()
    torch.set_num_threads(1)
    pairs = [(1.0, 0.0)] + [(c, r) for c in args.weights for r in args.radii]
    E = args.ensemble
    held = grid(args, args.select_seed, pairs)
    held_seeds = f"{args.select_seed}…{args.select_seed + E - 1}"
    show(f"{args.plant}, τ = {args.delay}, held-out seeds {held_seeds}", held, E)
    J_alone = held[(1.0, 0.0)][2]
    admissible = [
        (ts, J, pair)
        for pair, (ok, ts, J) in held.items()
        if ok == E and ts is not None and J <= (1 + args.j_slack) * J_alone
    ]
    _, _, chosen = min(admissible)
    print(f"\nchosen on the held-out seeds: c = {chosen[0]:g}, r = {chosen[1]:g}")
    table = grid(args, args.seed, [(1.0, 0.0), chosen])
    show(f"seeds {args.seed}…{args.seed + E - 1} at the chosen pair (and the trained action alone)", table, E)


if __name__ == "__main__":
    main()
