"""Train a DHP or HDP controller, then evaluate it on the true plant.

``python -m dhp_torch.train plant=reactor algo=dhp`` identifies the model network, runs the
iteration of Algorithm 1 and evaluates the action network for the plant's horizon under
``eval.delay`` (default: the training delay). The run directory holds ``networks.pt``,
``model.pt``, ``training.json``, ``metrics.json``, ``trajectory.csv``, PNG figures and the
TensorBoard events. ``algo=lqr|guaranteed_cost|output_feedback`` designs a classical comparator
instead (nothing to train), so that one sweep covers every column of a table.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import hydra
import torch
from hydra.utils import get_class
from omegaconf import DictConfig, OmegaConf
from torch.utils.tensorboard import SummaryWriter

from dhp_torch.algorithms.base import Controller, build_controller
from dhp_torch.artifacts import read_json, write_json
from dhp_torch.cache import TrainingCache
from dhp_torch.checkpoint import MODEL_FILE, NETWORKS_FILE, NetworkController, load_model, save_networks
from dhp_torch.config import ConfigError, exit_on_config_error, instantiate_checked, integer
from dhp_torch.delays import DelaySchedule, build_delay
from dhp_torch.evaluate import evaluate_controller, output_dir, setting, summary_line
from dhp_torch.figures import state_figure
from dhp_torch.identification import identify_model
from dhp_torch.plants import Plant, build_plant
from dhp_torch.provenance import stamp
from dhp_torch.trainer import ADPTrainer, TrainingDivergedError, log_iteration

TAG_EVAL = "eval/{}"
TAG_CONFIG = "config"


def run(cfg: DictConfig, out_dir: str | Path | None = None) -> dict:
    """Identify (or load) the model, train, evaluate; returns the metrics dict (also metrics.json)."""
    out_dir = output_dir(out_dir)
    seed = integer(cfg.seed, "seed")
    if cfg.get("threads"):
        torch.set_num_threads(integer(cfg.threads, "threads", minimum=1))
    torch.manual_seed(seed)

    # Everything a user can get wrong is built (and so validated) before any training.
    plant = build_plant(cfg.plant)
    delay = build_delay(cfg.delay, dt=plant.dt)
    eval_delay = build_delay(cfg.eval.delay, dt=plant.dt, key="eval.delay") if cfg.get("eval") else delay
    plant.initial_history(max(delay.bound, eval_delay.bound))
    try:
        target = get_class(cfg.algo._target_)
    except Exception as exc:
        raise ConfigError("algo._target_", f"cannot import {cfg.algo.get('_target_')!r}") from exc
    if issubclass(target, Controller):
        controller = build_controller(cfg.algo, plant, eval_delay)
        metrics = evaluate_controller(plant, controller, eval_delay, out_dir)
        metrics.update(seed=seed, training=None, train_delay=None, training_diverged=False)
        return stamp(metrics, out_dir / "metrics.json")
    return stamp(_run_adp(cfg, plant, delay, eval_delay, seed, out_dir), out_dir / "metrics.json")


def _run_adp(
    cfg: DictConfig, plant: Plant, delay: DelaySchedule, eval_delay: DelaySchedule, seed: int, out_dir: Path
) -> dict:
    gen = torch.Generator().manual_seed(seed)
    algo_cfg = {k: v for k, v in cfg.algo.items() if k not in ("critic", "action")}
    algorithm = instantiate_checked(OmegaConf.create(algo_cfg), "algo", plant=plant)
    critic = instantiate_checked(
        cfg.algo.critic, "algo.critic", n=plant.n, out_dim=algorithm.critic_dim(plant.n)
    )
    action = instantiate_checked(cfg.algo.action, "algo.action", n=plant.n, m=plant.m)
    model_cfg = dict(cfg.model)
    checkpoint = model_cfg.pop("checkpoint", None)
    net_cfg = model_cfg.pop("net")
    model = (
        load_model(checkpoint, plant)
        if checkpoint
        else instantiate_checked(net_cfg, "model.net", n=plant.n, m=plant.m)
    )
    writer = SummaryWriter(log_dir=str(out_dir)) if cfg.logger.enabled else None
    trainer = ADPTrainer(algorithm, plant, model, critic, action, delay, gen, out_dir, writer, **cfg.trainer)
    cache = TrainingCache(cfg.train_cache, cfg, algorithm.name) if cfg.get("train_cache") else None

    if writer is not None:
        writer.add_text(TAG_CONFIG, "```yaml\n" + OmegaConf.to_yaml(cfg, resolve=True) + "\n```")
    with cache.lock() if cache else contextlib.nullcontext():
        if cache is not None and cache.hit():
            training, identification = _restore(cache, out_dir, critic, action, writer, algorithm)
        else:
            training, identification = _train(
                trainer, plant, model, gen, writer, model_cfg, checkpoint, out_dir
            )
            if cache is not None:
                cache.store(out_dir)
    reason = training.get("reason", "") if training.get("diverged") else ""
    if reason:
        print(f"training diverged: {reason}; checkpoints and logs so far are in {out_dir}", file=sys.stderr)
        metrics = {
            "settling_time": None,
            "steady_state_error_pct": None,
            "cost": None,
            "diverged": True,
            "settled": False,
            "horizon": plant.horizon,
            **setting(plant, algorithm.name, eval_delay),
        }
    else:
        metrics = evaluate_controller(plant, NetworkController(action, algorithm.name), eval_delay, out_dir)
    metrics.update(
        seed=seed,
        training=training,
        model=identification,
        train_delay=delay.label(),
        training_diverged=bool(reason),
    )
    if cache is not None:
        metrics["train_cache"] = str(cache.dir)
    write_json(out_dir / "metrics.json", metrics)
    if writer is not None:
        _log_evaluation(writer, metrics, out_dir)
        writer.close()
    return read_json(out_dir / "metrics.json")


def _train(trainer: ADPTrainer, plant: Plant, model, gen, writer, model_cfg: dict, checkpoint, out_dir: Path):
    """Identification (unless a checkpoint is given), then the iteration; (training, identification)."""
    identification: dict = {"checkpoint": str(checkpoint)} if checkpoint else {}
    reason = ""
    try:
        if not checkpoint:
            identification = _identify(plant, model, gen, writer, model_cfg, trainer.progress)
            save_networks(out_dir / MODEL_FILE, model=model, meta={"identification": identification})
        model.requires_grad_(False)
        trainer.run()
    except TrainingDivergedError as exc:  # identification; the iteration catches its own
        reason = str(exc)
    training = {k: v for k, v in trainer.summary().items() if k != "history"}
    training["identification"] = identification
    if reason:
        training.update(diverged=True, reason=reason)
    write_json(out_dir / "training.json", {**trainer.summary(), **training})  # with the identification
    return training, identification


def _restore(cache: TrainingCache, out_dir: Path, critic, action, writer, algorithm):
    """Load a cached training into the networks and the run directory; replay its curves to TensorBoard."""
    from dhp_torch.checkpoint import load_networks

    cache.restore(out_dir)
    summary = read_json(out_dir / "training.json")
    if not summary.get("diverged"):
        nets, _ = load_networks(out_dir / NETWORKS_FILE, key="train_cache")
        critic.load_state_dict(nets["critic"].state_dict())
        action.load_state_dict(nets["action"].state_dict())
    if writer is not None:
        for row in summary.get("history", []):
            log_iteration(writer, algorithm.change_name, row)
    training = {k: v for k, v in summary.items() if k != "history"}
    training["reused_from"] = str(cache.dir)
    return training, training.get("identification", {})


def _identify(plant: Plant, model, gen, writer, model_cfg: dict, progress: bool) -> dict:
    from tqdm.auto import tqdm

    with tqdm(
        total=int(model_cfg.get("epochs", 300)),
        desc="model identification",
        disable=not progress,
        leave=False,
    ) as bar:
        return identify_model(plant, model, gen, writer=writer, progress=bar, **model_cfg).as_dict()


def _log_evaluation(writer: SummaryWriter, metrics: dict, out_dir: Path) -> None:
    for key in ("settling_time", "steady_state_error_pct", "cost"):
        if metrics.get(key) is not None:
            writer.add_scalar(TAG_EVAL.format(key), metrics[key], 0)
    writer.add_scalar(TAG_EVAL.format("diverged"), float(metrics["diverged"]), 0)
    csv = out_dir / "trajectory.csv"
    if csv.exists():
        import numpy as np

        data = np.genfromtxt(csv, delimiter=",", names=True)
        x = np.stack([data[name] for name in data.dtype.names if name.startswith("x_")], axis=1)
        title = f"{metrics['plant']}, {metrics['controller']}, {metrics['delay']}"
        writer.add_figure("eval/states", state_figure(x, title), 0)
    writer.flush()


@hydra.main(config_path="../configs", config_name="train", version_base="1.3")
@exit_on_config_error
def main(cfg: DictConfig) -> float:
    metrics = run(cfg)
    print(summary_line(metrics))
    return float("inf") if metrics["cost"] is None else metrics["cost"]


if __name__ == "__main__":
    main()
