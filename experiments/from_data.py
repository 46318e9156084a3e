"""DHP from recorded data and from an env, beside DHP trained on the equations (issue 21's targets).

    OMP_NUM_THREADS=1 nice -n 5 python experiments/from_data.py [--seeds 0 1 2] [--out outputs/from_data]

1. Example 2 at τ = 2: 500 recorded episodes of 20 steps under random inputs (u uniform in ±2), from
   constant histories x0 uniform in ±1.5 (the plant's own box) and in ±1. The controller is trained
   from the file alone (``plant=from_data``), then judged on the true plant (``plant.simulator=example2``)
   from the paper's x0 = [1, −1, 1]; beside it the equation-trained DHP with the same seed. The data-
   trained one is run with the default operating box (sized from the data's own closed loop,
   ``dhp_torch.dynamics.operating_box``), with the equations' box (``plant.box.x=1.5``) and with the data's
   range.
2. ``delay=estimate delay.max=5`` on Example 2 data made at τ = 3 and at τ = 2.
3. ``DHP.from_env`` on DelayedPlantEnv(example1, τ = 2) observed as x(k) only (random resets in ±1.5,
   10 000 steps in episodes of 20), judged on Example 1 from x0 = [1, −1], beside the equation-trained
   default DHP; the operating box sized from the data (default) and ±1.5 (``plant_box``).

Prints one line per run and a table; writes the recordings as CSV into ``--out`` (the commands a user
would run on them are printed too).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from omegaconf import OmegaConf

from dhp_torch.api import DHP
from dhp_torch.data import load_recording, record_plant, to_table, write_table
from dhp_torch.dynamics.builders import config_file, make_delay, make_plant
from dhp_torch.envs import DelayedPlantEnv
from dhp_torch.models.delay_estimate import estimate_delay
from dhp_torch.models.identification import IdentificationSettings
from dhp_torch.plants import DataPlant


class StateOnly(gym.ObservationWrapper):
    """[x(k), x(k−τ(k))] of the ``current`` observation cut to x(k): the env does not show its delay."""

    def __init__(self, env: DelayedPlantEnv) -> None:
        super().__init__(env)
        self.n = env.plant.n
        space = env.observation_space
        self.observation_space = gym.spaces.Box(space.low[: self.n], space.high[: self.n], dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation[: self.n]


def run(agent: DHP) -> dict:
    start = time.perf_counter()
    agent.learn()
    metrics, _ = agent.evaluate(unverified=True)
    return {
        "J": metrics["cost"],
        "t_s": metrics["settling_time"],
        "status": metrics["training"]["status"],
        "on": metrics.get("evaluated_on", "plant"),
        "model_rel_rmse": metrics["model"].get("val_rel_rmse"),
        "transitions": (metrics.get("data") or {}).get("transitions"),
        "dropped": (metrics.get("data") or {}).get("dropped"),
        "env_reward_mean": (metrics.get("data") or {}).get("env_reward_mean"),
        "cost_U_mean": (metrics.get("data") or {}).get("cost_U_mean"),
        "s": time.perf_counter() - start,
    }


def line(name: str, seed: int, r: dict) -> None:
    extra = f" transitions={r['transitions']} dropped={r['dropped']}" if r["transitions"] else ""
    rmse = f"{r['model_rel_rmse']:.3f}" if r["model_rel_rmse"] is not None else "—"
    print(
        f"{name:<44} seed={seed} J={r['J']:.4f} t_s={r['t_s']} {r['status']} on={r['on']} "
        f"model_rel_rmse={rmse}{extra} ({r['s']:.1f} s)",
        flush=True,
    )


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path("outputs/from_data"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    table: dict[str, list[float]] = {}

    def keep(name: str, seed: int, r: dict) -> None:
        line(name, seed, r)
        table.setdefault(name, []).append(r["J"] if r["J"] is not None else float("inf"))

    # 1. Example 2 at τ = 2 from recorded data
    plant = make_plant("example2")
    files = {}
    for label, box_x in (("x0 in ±1.5", 1.5), ("x0 in ±1", 1.0)):
        rec = record_plant(plant, make_delay(2), episodes=500, steps=20, seed=1, box_x=box_x)
        path = write_table(to_table(rec), args.out / f"example2_tau2_box{box_x:g}.csv")
        files[label] = path
        print(f"{path}: {rec.episodes} episodes, {len(rec.k)} rows, max |x| per state {np.abs(rec.x).max(0)}")
    for seed in args.seeds:
        keep("example2 τ=2, equations (DHP default)", seed, run(DHP("example2", delay=2, seed=seed)))
        for label, path in files.items():
            recorded = load_recording(path)
            data_range = {
                "x": np.abs(recorded.x).max(0).tolist(),
                "u": np.nanmax(np.abs(recorded.u), 0).tolist(),
            }
            boxes = (("sized (default)", None), ("±1.5", {"x": 1.5}), ("the data's range", data_range))
            for what, box in boxes:
                data = DataPlant(str(path), x0=[1.0, -1.0, 1.0], simulator="example2", box=box)
                name = f"data {label}, box {what}"
                keep(name, seed, run(DHP(data, delay=2, seed=seed)))

    # 2. the delay estimated from Example 2 data made at τ = 3 and τ = 2
    net = OmegaConf.create(config_file("model", "default").net)
    estimates = []
    for tau in (3, 2):
        for label, box_x in (("x0 in ±1.5", 1.5), ("x0 in ±1", 1.0)):
            rec = record_plant(plant, make_delay(tau), episodes=500, steps=20, seed=tau, box_x=box_x)
            path = write_table(to_table(rec), args.out / f"example2_tau{tau}_box{box_x:g}.csv")
            est = estimate_delay(load_recording(path), 5, net, IdentificationSettings(), seed=0)
            scores = " ".join(f"{s:.2e}" for s in est.scores)
            print(
                f"delay=estimate on {path.name} (made at τ={tau}, {label}): τ̂={est.tau} "
                f"identifiable={est.identifiable} scores τ=0…5: {scores}; without x(k−τ): {est.baseline:.2e}",
                flush=True,
            )
            estimates.append((tau, label, est.tau, est.identifiable))

    # 3. from_env on Example 1 at τ = 2, observation x(k) only
    for seed in args.seeds:
        keep("example1 τ=2, equations (DHP default)", seed, run(DHP("example1", delay=2, seed=seed)))
        for plant_box in (None, {"x": 1.5}):
            env = StateOnly(DelayedPlantEnv("example1", delay=2, obs="current", initial="random"))
            settings = {"x0": [1.0, -1.0], "simulator": "example1"}  # judged on the plant from the paper's x0
            if plant_box is not None:
                settings["plant_box"] = plant_box
            agent = DHP.from_env(env, delay=2, seed=seed, samples=10_000, steps=20, **settings)
            r = run(agent)
            box = "sized (default)" if plant_box is None else "±1.5"
            keep(f"example1 τ=2, from_env 10 000 steps, box {box}", seed, r)
            print(f"    env reward per step {r['env_reward_mean']:.4f} beside −U(k) {-r['cost_U_mean']:.4f}")

    print("\nJ on the true plant from the paper's x0 (median over seeds; each seed)")
    for name, values in table.items():
        print(f"  {name:<48} {statistics.median(values):9.4f}   {' '.join(f'{v:.4f}' for v in values)}")
    print("delay estimates (made at τ → τ̂, identifiable):")
    for tau, label, found, ok in estimates:
        print(f"  τ={tau} ({label}) → {found} {ok}")
    print("\nthe same from the command line, e.g.:")
    print(
        f"  python -m dhp_torch.train plant=from_data plant.data={files['x0 in ±1.5']} "
        "'plant.x0=[1,-1,1]' plant.box.x=1.5 plant.simulator=example2 delay=estimate delay.max=5"
    )


if __name__ == "__main__":
    main()
