"""Is the slow tail the training's or the controller's information? A local law near the origin.

    OMP_NUM_THREADS=1 python experiments/terminal.py [--plant example2] [--delay 4] [--select-seed 100] \
        [--seed 0] [--weights 1 3 10 30 100 300] [--radii 0.05 0.1 0.2 0.3 0.4 0.5]

The paper's action reads x(k) and x(k−τ) only. Near the origin the plant is its linearisation, and
the J-optimal law of its time-invariant part is the LQR of the whole window z(k) = [x(k), …, x(k−τ)],
a law the paper's action cannot represent. This script trains the paper's critic (the CLI's defaults,
``--ensemble`` members) and plays :class:`~dhp_torch.variants.terminal.DualMode` (``controller=dual_mode``) on
the true plant from φ: while ‖z(k)/box_x‖∞ < r, eq. (28) against the value of the LQR of each member's
*identified* model linearised at the origin (what the samples know, not the plant's matrices), with
state weight c·Q − γ²I (c = 1: the locally J-optimal law; c > 1: a faster one); the trained action
elsewhere. For every c of ``--weights`` and r of ``--radii`` (r = 0: the trained action alone) it
prints success, the median t_s over the settled members and the median J (a failed member as ∞),
first on the held-out seeds (``--select-seed``), where the pair (c, r) is chosen (least median t_s
among the pairs whose median J is within ``--j-slack`` of r = 0's, ties to the lower J), then on
``--seed`` at that pair only. One thread; deterministic.
"""

from __future__ import annotations

import argparse
import math
import statistics

import torch

import dhp_torch.api as api
from dhp_torch import make_plant
from dhp_torch.algorithms.base import Controller
from dhp_torch.dynamics.builders import make_delay
from dhp_torch.pipeline.evaluate import evaluation
from dhp_torch.variants.terminal import DualMode


def play(agent: api.ADPAgent, controller: Controller, tau: int) -> tuple[int, float | None, float]:
    """(settled members, median t_s of the settled, median J with a failed member as ∞) on the true plant."""
    metrics, _ = evaluation(agent.plant, controller, make_delay(tau, agent.plant))
    ok = [bool(m["settled"]) and not m["diverged"] and m["cost"] is not None for m in metrics["members"]]
    ts = [m["settling_time"] for m, good in zip(metrics["members"], ok, strict=True) if good]
    Js = [m["cost"] if good else math.inf for m, good in zip(metrics["members"], ok, strict=True)]
    return sum(ok), (statistics.median(ts) if ts else None), statistics.median(Js)


def grid(args, seed: int, pairs: list[tuple[float, float]]) -> dict[tuple[float, float], tuple]:
    """Train at ``seed`` and play every (c, r) of ``pairs`` (r = 0: the trained action alone)."""
    plant = make_plant(args.plant)
    # i_max = 40: the paper's budget, at which research/dual_mode.md was measured
    agent = api.DHP(plant, delay=args.delay, seed=seed, ensemble=args.ensemble, i_max=40)
    agent.learn()
    return {
        (c, r): play(agent, DualMode(agent.controller, agent.model, plant, args.delay, c, r), args.delay)
        for c, r in pairs
    }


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
    ap.add_argument("--radii", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.3, 0.4, 0.5])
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
