"""Every iterate of a training on the true plant: could any choice of iterate meet "t_s ≤ T at J ≤ J_max"?

    OMP_NUM_THREADS=1 python experiments/iterates.py --plant example2 --delay 4 --seed 0 --t-max 21 \
        --j-max 18.08 [--phase 1]

Trains ``--ensemble`` members (seeds seed … seed+ensemble−1, the CLI's defaults otherwise) with a callback
that keeps a copy of the action network after every iteration, then runs each iterate's controller on
the true plant from its φ at the training delay. Prints, per member, the iterate the verification kept
(t_s, J), the least t_s among the iterates with J ≤ J_max, and the iterates that meet both targets. The
true plant is what a controller designer does not have, so this is an oracle's choice of iterate: where
it finds none, no rule for choosing the iterate (the verification stage's or another) can meet the
target. One thread; deterministic.
"""

from __future__ import annotations

import argparse
import copy

import torch

import dhp_torch.api as api
from dhp_torch import make_plant
from dhp_torch.core.observers import Callback
from dhp_torch.dynamics.builders import make_delay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.runs.checkpoint import NetworkController


class KeepActions(Callback):
    """A copy of the action network after every iteration, by iteration number."""

    def __init__(self) -> None:
        self.actions: dict[int, torch.nn.Module] = {}

    def on_iteration_end(self, trainer, rows) -> None:
        self.actions[trainer.completed] = copy.deepcopy(trainer.action)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="example2")
    ap.add_argument("--delay", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ensemble", type=int, default=5)
    ap.add_argument("--phase", type=int, default=0)
    ap.add_argument("--t-max", type=int, default=21)
    ap.add_argument("--j-max", type=float, default=18.08)
    args = ap.parse_args()
    torch.set_num_threads(1)
    keep = KeepActions()
    observers = api.observers
    api.observers = lambda *a, **k: [*observers(*a, **k), keep]  # the agent's own observers, and ours
    plant = make_plant(args.plant)
    agent = api.DHP(  # i_max = 40: the paper's budget, at which research/modes.md was measured
        plant, delay=args.delay, seed=args.seed, ensemble=args.ensemble, phase=args.phase, i_max=40
    )
    agent.learn()
    delay, E = make_delay(args.delay, plant), args.ensemble
    runs = {}
    for i, action in sorted(keep.actions.items()):
        controller = NetworkController(action, agent.view)
        L = max(controller.history_len, delay.bound) + 1
        traj = simulate(plant, controller, delay, phi=plant.initial_history(L - 1).expand(E, L, plant.n))
        runs[i] = [traj.metrics(plant, j) for j in range(E)]
    kept = agent.evaluate(unverified=True)[0]["members"]
    print(
        f"{args.plant}, τ = {args.delay}, seeds {args.seed}…{args.seed + E - 1}, phase={args.phase}: "
        f"{len(runs)} iterates each; target t_s ≤ {args.t_max} at J ≤ {args.j_max}"
    )
    print("| seed | kept (t_s, J) | least t_s at J ≤ J_max | iterates meeting both |")
    print("|---|---|---|---|")
    for j in range(E):
        cheap = [
            (i, m[j]) for i, m in runs.items() if m[j]["cost"] is not None and m[j]["cost"] <= args.j_max
        ]
        times = [m["settling_time"] for _, m in cheap if m["settling_time"] is not None]
        both = [i for i, m in cheap if m["settling_time"] is not None and m["settling_time"] <= args.t_max]
        print(
            f"| {args.seed + j} | {kept[j]['settling_time']}, {kept[j]['cost']:.3f} | "
            f"{min(times) if times else '—'} | {both if both else 'none'} |"
        )


if __name__ == "__main__":
    main()
