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
import logging
import sys
from pathlib import Path

import hydra
import torch
from hydra.utils import get_class
from omegaconf import DictConfig, OmegaConf
from torch.utils.tensorboard import SummaryWriter

from dhp_torch import cli_help  # noqa: F401  (registers ${dhp_options:…} of --help)
from dhp_torch.algorithms.base import Controller, build_controller
from dhp_torch.artifacts import read_json, write_json
from dhp_torch.cache import TrainingCache
from dhp_torch.callbacks import (
    CheckpointCallback,
    LogCallback,
    ProgressCallback,
    TensorBoardCallback,
    log_iteration,
    member_suffix,
)
from dhp_torch.checkpoint import (
    MODEL_FILE,
    NETWORKS_FILE,
    NetworkController,
    load_model,
    load_networks,
    save_networks,
)
from dhp_torch.config import (
    ConfigError,
    exit_on_config_error,
    exit_on_hydra_error,
    instantiate_checked,
    integer,
    random_seed,
)
from dhp_torch.delays import DelaySchedule, build_delay
from dhp_torch.errors import TrainingDivergedError
from dhp_torch.evaluate import ensemble_metrics, evaluate_controller, output_dir, setting, summary_line
from dhp_torch.figures import state_figure
from dhp_torch.hparams import log_hparams
from dhp_torch.identification import IdentificationSettings, identify_model
from dhp_torch.networks import TanhNet
from dhp_torch.plants import Plant, build_plant
from dhp_torch.provenance import stamp
from dhp_torch.resume import Resume, record_config
from dhp_torch.resume import load as load_resume
from dhp_torch.runtime import configure
from dhp_torch.state import check_window
from dhp_torch.trainer import ADPTrainer, TrainerSettings

log = logging.getLogger(__name__)

TAG_EVAL = "eval/{}"
TAG_CONFIG = "config"


def run(cfg: DictConfig, out_dir: str | Path | None = None) -> dict:
    """Identify (or load) the model, train, evaluate; returns the metrics dict (also metrics.json)."""
    out_dir = output_dir(out_dir)
    seed = random_seed(cfg.seed, "seed")  # what torch.manual_seed accepts, before anything else
    configure(cfg.get("threads"), cfg.get("device", "cpu"))
    torch.manual_seed(seed)

    # Everything a user can get wrong is built (and so validated) before any training.
    plant = build_plant(cfg.plant)
    delay = build_delay(cfg.delay, dt=plant.dt, n=plant.n)
    eval_delay = (
        build_delay(cfg.eval.delay, dt=plant.dt, key="eval.delay", n=plant.n) if cfg.get("eval") else delay
    )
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


def _networks(cfg: DictConfig, plant: Plant, algorithm, seeds: list[int], checkpoint):
    """(critic, action, model), member j initialised as a run with seed ``seeds[j]`` would be."""
    view, nets = algorithm.view, []
    for s in seeds:
        torch.manual_seed(s)
        critic = instantiate_checked(
            cfg.algo.critic, "algo.critic", in_dim=view.critic_in, out_dim=algorithm.critic_dim
        )
        action = instantiate_checked(cfg.algo.action, "algo.action", in_dim=view.action_in, m=plant.m)
        model = None if checkpoint else instantiate_checked(cfg.model.net, "model.net", n=plant.n, m=plant.m)
        nets.append((critic, action, model))
    critic, action, model = (
        TanhNet.stack(list(group)) if len(seeds) > 1 else group[0] for group in zip(*nets, strict=True)
    )
    if checkpoint:
        model = load_model(checkpoint, plant)
        if model.members != len(seeds):  # one identified model for every member
            model = TanhNet.stack([model.member(0)] * len(seeds)) if len(seeds) > 1 else model.member(0)
    return critic, action, model


def _run_adp(
    cfg: DictConfig, plant: Plant, delay: DelaySchedule, eval_delay: DelaySchedule, seed: int, out_dir: Path
) -> dict:
    E = integer(cfg.get("ensemble", 1), "ensemble", minimum=1)
    seeds = [random_seed(seed + j, "ensemble") for j in range(E)]  # seed … seed + E − 1
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    algo_cfg = {k: v for k, v in cfg.algo.items() if k not in ("critic", "action")}
    algorithm = instantiate_checked(OmegaConf.create(algo_cfg), "algo", plant=plant, delay=delay)
    view = algorithm.view
    check_window(view, eval_delay, "eval.delay")
    settings = TrainerSettings.from_config(cfg.trainer)
    model_cfg = {k: v for k, v in cfg.model.items() if k not in ("net", "checkpoint")}
    checkpoint = cfg.model.get("checkpoint")
    identification_settings = IdentificationSettings.from_config(model_cfg)
    identification_settings.check_memory(plant, E)
    critic, action, model = _networks(cfg, plant, algorithm, seeds, checkpoint)
    trainer = ADPTrainer(algorithm, plant, model, critic, action, delay, gens, settings, seeds=seeds)
    resume = load_resume(cfg, out_dir) if cfg.get("resume") else None
    if resume is not None and resume.finished and (out_dir / "metrics.json").is_file():
        statuses = sorted({m["status"] for m in resume.training.get("members", [resume.training])})
        print(
            f"{out_dir}: this training already finished ({', '.join(statuses)}); nothing to resume",
            file=sys.stderr,
        )
        return read_json(out_dir / "metrics.json")
    cache = (
        None if resume or not cfg.get("train_cache") else TrainingCache(cfg.train_cache, cfg, algorithm.name)
    )
    # Everything is checked: only now does the run leave files behind.
    writer = SummaryWriter(log_dir=str(out_dir)) if cfg.logger.enabled else None
    trainer.callbacks += [ProgressCallback(settings.progress), LogCallback(), CheckpointCallback(out_dir)]
    if writer is not None:
        trainer.callbacks.append(TensorBoardCallback(writer))
        writer.add_text(TAG_CONFIG, "```yaml\n" + OmegaConf.to_yaml(cfg, resolve=True) + "\n```")

    with cache.lock() if cache else contextlib.nullcontext():
        if cache is not None and cache.hit():
            training, identification = _restore(cache, out_dir, critic, action, writer, algorithm)
        else:
            if resume is None:
                record_config(cfg, out_dir)
            training, identification = _train(
                trainer, plant, model, gens, writer, identification_settings, checkpoint, out_dir, resume
            )
            if cache is not None:
                cache.store(out_dir)
    statuses = [m["status"] for m in training.get("members", [training])]
    controller = NetworkController(action, view, algorithm.name)
    if all(status == "diverged" for status in statuses):  # nothing to evaluate
        failed = _diverged_metrics(plant)
        metrics = failed if E == 1 else ensemble_metrics([failed] * E, seeds)
        metrics.update(setting(plant, algorithm.name, eval_delay))
    else:
        metrics = evaluate_controller(plant, controller, eval_delay, out_dir, seeds=seeds)
        if E > 1 and "diverged" in statuses:  # a diverged member counts as a failure, not as evaluated
            members = [
                _diverged_metrics(plant)
                if status == "diverged"
                else {k: v for k, v in m.items() if k != "seed"}
                for status, m in zip(statuses, metrics["members"], strict=True)
            ]
            metrics.update(ensemble_metrics(members, seeds))
    reason = training.get("reason", "") if training.get("status") == "diverged" else ""
    if reason and E == 1:
        print(f"training diverged: {reason}; checkpoints and logs so far are in {out_dir}", file=sys.stderr)
    metrics.update(
        seed=seed,
        training=training,
        model=identification,
        train_delay=delay.label(),
        training_diverged=all(status == "diverged" for status in statuses),
    )
    if E > 1:
        metrics["ensemble"] = E
    if cache is not None:
        metrics["train_cache"] = str(cache.dir)
    write_json(out_dir / "metrics.json", metrics)
    if writer is not None:
        _log_evaluation(writer, cfg, metrics, out_dir)
        writer.close()
    return read_json(out_dir / "metrics.json")


def _diverged_metrics(plant: Plant) -> dict:
    keys = ("settling_time", "steady_state_error_pct", "cost")
    return {**dict.fromkeys(keys), "diverged": True, "settled": False, "horizon": plant.horizon}


def _train(
    trainer: ADPTrainer,
    plant: Plant,
    model,
    gens,
    writer,
    settings: IdentificationSettings,
    checkpoint,
    out_dir: Path,
    resume: Resume | None = None,
):
    """Identification (unless a checkpoint is given), then the iteration; (training, identification).

    A ``resume`` takes the identified model from model.pt and goes on from its state (a finished
    training only loads its networks).

    training.json keeps the identification beside the iteration's summary; the returned training
    summary does not repeat it (metrics.json has it under ``model``). An ensemble's identification is
    a list, one entry per member.
    """
    identification: dict | list = {"checkpoint": str(checkpoint)} if checkpoint else {}
    reason = ""
    if resume is not None and (resume.finished or resume.state is not None):
        identification = resume.training.get("identification", identification)
        model.load_state_dict(load_networks(out_dir / MODEL_FILE, key="resume")[0]["model"].state_dict())
        if resume.finished:
            nets, _ = load_networks(out_dir / NETWORKS_FILE, key="resume")
            trainer.critic.load_state_dict(nets["critic"].state_dict())
            trainer.action.load_state_dict(nets["action"].state_dict())
            return {
                k: v for k, v in resume.training.items() if k not in ("history", "identification")
            }, identification
    try:
        if not checkpoint and (resume is None or resume.state is None):
            found = _identify(plant, model, gens, writer, settings, trainer.settings.progress)
            identification = found[0] if len(found) == 1 else found
            meta = {"identification": identification, "plant": plant.name}
            save_networks(out_dir / MODEL_FILE, model=model, meta=meta)
        model.requires_grad_(False)
        trainer.run(resume=None if resume is None else resume.state)
    except TrainingDivergedError as exc:  # identification; the iteration catches its own
        reason = str(exc)
    training = {k: v for k, v in trainer.summary().items() if k != "history"}
    if "members" in training:
        training["members"] = [{k: v for k, v in m.items() if k != "history"} for m in training["members"]]
    if reason:
        training.update(status="diverged", diverged=True, reason=reason)
        for member in training.get("members", []):
            member.update(status="diverged", diverged=True, reason=reason)
    full = trainer.summary()
    if reason:
        full.update(status="diverged", diverged=True, reason=reason)
        for member in full.get("members", []):
            member.update(status="diverged", diverged=True, reason=reason)
    write_json(out_dir / "training.json", {**full, "identification": identification})
    return training, identification


def _restore(cache: TrainingCache, out_dir: Path, critic, action, writer, algorithm):
    """Load a cached training into the networks and the run directory; replay its curves to TensorBoard."""

    cache.restore(out_dir)
    summary = read_json(out_dir / "training.json")
    if (out_dir / NETWORKS_FILE).is_file():
        nets, _ = load_networks(out_dir / NETWORKS_FILE, key="train_cache")
        critic.load_state_dict(nets["critic"].state_dict())
        action.load_state_dict(nets["action"].state_dict())
    if writer is not None:
        members = summary.get("members", [summary])
        for j, member in enumerate(members):
            suffix = member_suffix(len(members), member.get("seed"), j)
            for row in member.get("history", []):
                log_iteration(writer, algorithm.change_name, row, suffix)
    training = {k: v for k, v in summary.items() if k not in ("history", "identification")}
    if "members" in training:
        training["members"] = [{k: v for k, v in m.items() if k != "history"} for m in training["members"]]
    training["reused_from"] = str(cache.dir)
    return training, summary.get("identification", {})


def _identify(
    plant: Plant, model, gens, writer, settings: IdentificationSettings, progress: bool | None
) -> list[dict]:
    from tqdm.auto import tqdm

    disable = None if progress is None else not progress
    with tqdm(total=settings.iterations, desc="model identification", disable=disable, leave=False) as bar:
        results = identify_model(plant, model, gens, settings, writer=writer, progress=bar)
    for j, r in enumerate(results):
        log.info(
            "model%s identified on %d samples in %.1f s: train MSE %.3e, validation MSE %.3e "
            "(relative RMSE %.3e)",
            "" if len(results) == 1 else f" {j}",
            r.samples,
            r.seconds,
            r.train_mse,
            r.val_mse,
            r.val_rel_rmse,
        )
    return [r.as_dict() for r in results]


def _log_evaluation(writer: SummaryWriter, cfg: DictConfig, metrics: dict, out_dir: Path) -> None:
    """eval/* scalars, the evaluation's state figure, and the HParams entry of this run."""
    for key in ("settling_time", "steady_state_error_pct", "cost"):
        if metrics.get(key) is not None:
            writer.add_scalar(TAG_EVAL.format(key), metrics[key], 0)
    writer.add_scalar(TAG_EVAL.format("diverged"), float(metrics["diverged"]), 0)
    csv = out_dir / "trajectory.csv"
    if csv.exists():
        import numpy as np

        data = np.genfromtxt(csv, delimiter=",", names=True)
        column = lambda prefix: np.stack([data[c] for c in data.dtype.names if c.startswith(prefix)], 1)  # noqa: E731
        title = f"{metrics['plant']}, {metrics['controller']}, {metrics['delay']}"
        writer.add_figure("eval/states", state_figure(column("x_"), title, u=column("u_")[:-1]), 0)
    log_hparams(writer, cfg, metrics)
    writer.flush()


@exit_on_hydra_error
@hydra.main(config_path="../configs", config_name="train", version_base="1.3")
@exit_on_config_error
def main(cfg: DictConfig) -> float:
    metrics = run(cfg)
    line = summary_line(metrics, output_dir(None))
    logging.getLogger(__name__).info(line)  # into the job's train.log
    print(line)
    return float("inf") if metrics["cost"] is None else metrics["cost"]


if __name__ == "__main__":
    main()
