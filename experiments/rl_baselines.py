"""Model-free RL baselines (SB3 SAC, TD3, PPO) beside DHP on the paper's plants, at τ = 2.

    OMP_NUM_THREADS=1 python experiments/rl_baselines.py
    python experiments/rl_baselines.py --only sac td3 --plants example2 --steps 5000
    python experiments/rl_baselines.py --only dhp algo.state=window     # DHP side again, new mode
    python experiments/rl_baselines.py --table                          # print the table only

Each run is one (plant, method, seed): SB3 agents learn on the ``dhp_torch/...`` env (window
observation [x(k), x(k−1), x(k−2)], random constant initial histories in the operating box,
reward −U(k)); DHP trains through ``dhp_torch.train.run``. Every agent is then evaluated the same
way: deterministically from the paper's history φ on the true plant, by ``simulate`` and
``Trajectory.metrics`` (SB3 agents through :class:`dhp_torch.envs.PolicyController`). A finished
run writes ``result.json`` (and the SB3 ``model.zip``) under
``outputs/experiments/rl_baselines/<plant>/<method>/seed<k>/``; a rerun skips finished runs, so a
long comparison can be finished across sittings. Extra arguments are Hydra overrides of the DHP
runs; they name the DHP method's folder, so a new DHP mode does not reuse the old results.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import statistics
import time
from pathlib import Path

import torch

from dhp_torch.config import job_dirname
from dhp_torch.core.artifacts import atomic_write, read_json, write_json
from dhp_torch.dynamics.delays import ConstantDelay

RL_ALGOS = ("sac", "td3", "ppo")
PLANTS = ("example2", "example1")
TAU = 2
STEPS = {"sac": 20_000, "td3": 20_000, "ppo": 100_000}
"""Env steps per run: SAC and TD3 ~20 000; PPO, on-policy and cheaper per step, gets 100 000."""
RESULT = "result.json"


def rl_run(plant: str, algo: str, seed: int, steps: int, out: Path) -> dict:
    """Train one SB3 agent on the plant's env, save it, evaluate it with ``simulate``."""
    import numpy as np
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from dhp_torch.dynamics.simulate import simulate
    from dhp_torch.envs import DelayedPlantEnv, PolicyController

    env = DelayedPlantEnv(plant, ConstantDelay(TAU), obs="window", initial="random")
    kwargs: dict = {"seed": seed, "device": "cpu", "verbose": 0}
    if algo == "td3":  # SB3's TD3 has no exploration noise by default
        m = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(m), 0.1 * env.action_space.high.astype(float))
    model = {"sac": SAC, "td3": TD3, "ppo": PPO}[algo]("MlpPolicy", env, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - t0
    atomic_write(out / "model.zip", lambda p: model.save(p))
    traj = simulate(env.plant, PolicyController(model, env, name=algo), env.delay)
    return {
        "plant": plant,
        "method": algo,
        "seed": seed,
        "env_steps": int(model.num_timesteps),
        "train_seconds": seconds,
        "settings": {
            "obs": "window",
            "window": env.window,
            "initial": "random",
            "tau": TAU,
            **_hparams(model),
        },
        **traj.metrics(env.plant),
    }


def _hparams(model) -> dict:
    keys = ("learning_rate", "gamma", "batch_size", "buffer_size", "learning_starts", "n_steps", "n_epochs")
    return {k: getattr(model, k) for k in keys if isinstance(getattr(model, k, None), int | float)}


def dhp_run(plant: str, seed: int, overrides: list[str], out: Path) -> dict:
    """Train DHP through ``train.run`` (the project's own pipeline) and report its plant samples."""
    from hydra import compose, initialize_config_dir

    from dhp_torch import train
    from dhp_torch.config import CONFIG_DIR
    from dhp_torch.config.schema import paper_budget, research_overrides

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "train",
            [
                f"plant={plant}",
                "algo=dhp",
                f"seed={seed}",
                "delay=constant",
                f"delay.tau={TAU}",
                "threads=1",
                "trainer.progress=false",
                *paper_budget(overrides),
                *research_overrides(overrides),
            ],
        )
    m = train.run(cfg, out_dir=out)
    iterations = m["training"]["iterations"]
    identified = not cfg.model.get("checkpoint")
    return {
        "plant": plant,
        "method": "dhp",
        "seed": seed,
        "overrides": overrides,
        "model_samples": int(cfg.model.samples) if identified else 0,
        "iterations": iterations,
        # the diagnostic trainer.true_rollout: one rollout on the true plant per iteration (V_true)
        "monitoring_steps": iterations * int(cfg.plant.horizon) if cfg.trainer.true_rollout else 0,
        "converged": m["training"]["converged"],
        **{
            k: m[k]
            for k in ("settling_time", "steady_state_error_pct", "cost", "diverged", "settled", "horizon")
        },
    }


def lqr_reference(plant: str) -> dict:
    """The exact delay-augmented LQR (it knows the nominal model), evaluated the same way."""
    from dhp_torch.algorithms.classical import AugmentedLQR
    from dhp_torch.dynamics.simulate import simulate
    from dhp_torch.envs import load_plant

    p, delay = load_plant(plant), ConstantDelay(TAU)
    return simulate(p, AugmentedLQR(p, delay), delay).metrics(p)


def _median(values) -> float | None:
    vals = [v for v in values if v is not None]
    return statistics.median(vals) if vals else None


def _fmt(v, spec: str = ".3f") -> str:
    return "—" if v is None else format(v, spec)


def table(root: Path, plants, methods) -> str:
    """The markdown table of every finished run under ``root``; medians over the runs where defined."""
    lines = [
        "| plant | method | J median | J per seed | t_s median | e_ss % median | settled | plant samples "
        "| wall s per run |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for plant in plants:
        for method in methods:
            runs = sorted((root / plant / method).glob(f"seed*/{RESULT}"))
            rows = [read_json(p) for p in runs]
            if not rows:
                continue
            J = [r["cost"] for r in rows]
            per_seed = ", ".join(_fmt(j) for j in J)
            settled = f"{sum(r['settled'] for r in rows)}/{len(rows)}"
            if diverged := sum(r["diverged"] for r in rows):
                settled += f" ({diverged} diverged)"
            if rows[0]["method"] == "dhp":
                mon = sorted({r["monitoring_steps"] for r in rows})
                samples = (
                    f"{rows[0]['model_samples']} identification (+ {'/'.join(map(str, mon))} monitoring)"
                )
            else:
                samples = f"{rows[0]['env_steps']} env steps"
            walls = ", ".join(f"{r['wall_seconds']:.0f}" for r in rows)
            t_s = _fmt(_median(r["settling_time"] for r in rows), "g")
            e_ss = _fmt(_median(r["steady_state_error_pct"] for r in rows), ".2g")
            lines.append(
                f"| {plant} | {method} | {_fmt(_median(J))} | {per_seed} | {t_s} | {e_ss} | {settled} "
                f"| {samples} | {walls} |"
            )
        ref = lqr_reference(plant)
        lines.append(
            f"| {plant} | lqr (exact model, reference) | {_fmt(ref['cost'])} | | "
            f"{_fmt(ref['settling_time'], 'g')} | {_fmt(ref['steady_state_error_pct'], '.2g')} "
            f"| {int(ref['settled'])}/1 | none (knows A, Ad, B) | |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", nargs="+", default=list(PLANTS), choices=PLANTS)
    ap.add_argument("--only", nargs="+", default=["dhp", *RL_ALGOS[::-1]], choices=["dhp", *RL_ALGOS])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=None, help="env steps of every SB3 run (default: STEPS)")
    ap.add_argument("--out", default="outputs/experiments/rl_baselines")
    ap.add_argument("--table", action="store_true", help="print the table of finished runs, run nothing")
    ap.add_argument("overrides", nargs="*", help="extra Hydra overrides of the DHP runs")
    args = ap.parse_args()
    torch.set_num_threads(1)
    root = Path(args.out)
    dhp_name = "dhp" if not args.overrides else f"dhp+{job_dirname(','.join(args.overrides))}"
    methods = [dhp_name if m == "dhp" else m for m in args.only]
    # Seed-major, cheap methods first: an interrupted comparison has every method at some seeds.
    jobs = [
        (seed, plant, method) for seed in range(args.seeds) for plant in args.plants for method in methods
    ]
    for seed, plant, method in [] if args.table else jobs:
        out = root / plant / method / f"seed{seed}"
        if (out / RESULT).exists():
            print(f"skip {out} (finished)", flush=True)
            continue
        t0 = time.perf_counter()
        if method in RL_ALGOS:
            result = rl_run(plant, method, seed, args.steps or STEPS[method], out)
        else:
            result = dhp_run(plant, seed, list(args.overrides), out)
        result["wall_seconds"] = time.perf_counter() - t0
        write_json(out / RESULT, result)
        print(
            f"{out}: J={_fmt(result['cost'])} settled={result['settled']} {result['wall_seconds']:.0f} s",
            flush=True,
        )
    print(table(root, args.plants, methods))


if __name__ == "__main__":
    main()
