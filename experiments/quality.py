"""Control quality at the larger delays: train once, evaluate at several delays, side by side.

    OMP_NUM_THREADS=1 nice -n 10 python experiments/quality.py --plant example2 --delay tau4 \
        --eval tau4 --seed 0 --ensemble 5 algo=dhp_window algo.critic.hidden=16

Trains ``ensemble`` members (seeds seed … seed+ensemble−1) in one batched training with the given Hydra
overrides, then evaluates the same controllers on the true plant at every ``--eval`` delay (config names
of configs/delay, e.g. tau1 tau2 tau3 tau4 rand1_5). Prints, per evaluation delay, each member's t_s, J
and whether it settled, then success k/n, the median t_s over the settled members and the median J over
all members (a failed member as ∞, the tables' honest aggregate), and the training's wall time.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from dhp_torch.api import ADPAgent
from dhp_torch.config import CONFIG_DIR
from dhp_torch.config.schema import paper_budget, research_overrides
from dhp_torch.core.runtime import configure
from dhp_torch.dynamics.delays import build_delay
from dhp_torch.plants import build_plant


def _fmt(v, spec="g") -> str:
    return "—" if v is None else ("∞" if v == math.inf else format(v, spec))


def summarise(metrics: dict) -> tuple[list[tuple], int, float | None, float]:
    """Per member (seed, t_s, J, settled), success count, median t_s of the settled, median J (failed: ∞)."""
    members = metrics.get("members", [metrics])
    rows, Js, ts = [], [], []
    for j, m in enumerate(members):
        ok = bool(m["settled"]) and not m["diverged"] and m["cost"] is not None
        rows.append((m.get("seed", j), m["settling_time"], m["cost"], ok))
        Js.append(m["cost"] if ok else math.inf)
        if ok:
            ts.append(m["settling_time"])
    return rows, len(ts), (statistics.median(ts) if ts else None), statistics.median(Js)


def train_and_evaluate(
    plant_name: str,
    delay_name: str,
    seed: int,
    ensemble: int,
    overrides: list[str],
    evals: list[str],
    out: str,
) -> tuple[float, dict]:
    """Train ``ensemble`` members (seeds seed …) with ``overrides`` in one batched training, then evaluate
    them on the true plant at every delay of ``evals``: (training wall time in s, {eval name: metrics})."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "train",
            [
                f"plant={plant_name}",
                f"delay={delay_name}",
                f"seed={seed}",
                f"ensemble={ensemble}",
                "threads=1",
                "trainer.progress=false",
                *paper_budget(overrides),
                *research_overrides(overrides),
            ],
        )
        configs = {
            name: compose("train", [f"plant={plant_name}", f"delay@eval.delay={name}"]).eval.delay
            for name in evals
        }
    configure(1, "cpu")
    plant = build_plant(cfg.plant)
    delay = build_delay(cfg.delay, dt=plant.dt, n=plant.n)
    schedules = {k: build_delay(v, dt=plant.dt, key="eval.delay", n=plant.n) for k, v in configs.items()}
    plant.initial_history(max([delay.bound, *(s.bound for s in schedules.values())]))
    agent = ADPAgent.from_config(cfg, plant, delay, next(iter(schedules.values())))
    t0 = time.perf_counter()
    tag = "_".join([plant_name, delay_name, f"s{seed}", *overrides]).replace("/", "-")[:180]
    agent.learn(Path(out) / tag)
    wall = time.perf_counter() - t0
    return wall, {
        name: agent.evaluate(schedule, unverified=True).metrics for name, schedule in schedules.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="example1")
    ap.add_argument("--delay", default="tau2", help="training delay (a configs/delay name)")
    ap.add_argument("--eval", nargs="+", default=None, help="evaluation delays (default: the training one)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ensemble", type=int, default=5)
    ap.add_argument("--members", action="store_true", help="print every member's numbers")
    ap.add_argument("--out", default="outputs/experiments/quality")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of the train app, e.g. algo=dhp_window")
    args = ap.parse_args()
    wall, metrics = train_and_evaluate(
        args.plant, args.delay, args.seed, args.ensemble, args.overrides, args.eval or [args.delay], args.out
    )
    print(
        f"\n### {args.plant}, trained on {args.delay}, seeds {args.seed}…{args.seed + args.ensemble - 1}: "
        f"{' '.join(args.overrides) or '(defaults)'}  [training {wall:.0f} s]"
    )
    print("| eval | success | t_s median | J median (failed = ∞) | per member (t_s / J) |")
    print("|---|---|---|---|---|")
    for name, m in metrics.items():
        rows, k, ts, J = summarise(m)
        per = " ".join(f"{_fmt(t)}/{_fmt(c, '.3f')}{'' if ok else '✗'}" for _, t, c, ok in rows)
        print(f"| {name} | {k}/{len(rows)} | {_fmt(ts)} | {_fmt(J, '.3f')} | {per} |")


if __name__ == "__main__":
    main()
