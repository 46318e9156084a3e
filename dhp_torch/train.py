"""Train a DHP or HDP controller, then evaluate it on the true plant.

``python -m dhp_torch.train plant=reactor algo=dhp`` identifies the model network, runs the
iteration of Algorithm 1 and evaluates the action network for the plant's horizon under
``eval.delay`` (default: the training delay). The run directory holds ``networks.pt``,
``model.pt``, ``training.json``, ``metrics.json``, ``trajectory.csv``, PNG figures and the
TensorBoard events. ``algo=lqr|guaranteed_cost|output_feedback`` designs a classical comparator
instead (nothing to train), so that one sweep covers every column of a table.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from hydra.utils import get_class
from omegaconf import DictConfig

from dhp_torch.algorithms.base import Controller, build_controller
from dhp_torch.api import ADPAgent
from dhp_torch.config import CONFIG_DIR, ConfigError, exit_on_config_error, exit_on_hydra_error, random_seed
from dhp_torch.core.artifacts import RunLock, begin_run
from dhp_torch.core.provenance import stamp
from dhp_torch.core.runtime import configure
from dhp_torch.evaluate import evaluate_controller, output_dir, summary_line
from dhp_torch.pipeline.settings import eval_figures
from dhp_torch.pipeline.source import Source
from dhp_torch.runs.resume import resumed_config

log = logging.getLogger(__name__)


def run(cfg: DictConfig, out_dir: str | Path | None = None) -> dict:
    """Identify (or load) the model, train, evaluate; returns the metrics dict (also metrics.json)."""
    out_dir = output_dir(out_dir)
    seed = random_seed(cfg.seed, "seed")  # what torch.manual_seed accepts, before anything else
    configure(cfg.get("threads"), cfg.get("device", "cpu"))
    torch.manual_seed(seed)

    # Everything a user can get wrong is built (and so validated) before any training.
    source = Source.from_config(cfg)  # the source stage: the plant, the training and evaluation delays
    source.prepare()
    plant, eval_delay = source.plant, source.eval_delay
    try:
        target = get_class(cfg.algo._target_)
    except Exception as exc:
        raise ConfigError("algo._target_", f"cannot import {cfg.algo.get('_target_')!r}") from exc
    if issubclass(target, Controller):
        controller = build_controller(cfg.algo, plant, eval_delay)
        figures = eval_figures(cfg)
        with RunLock(out_dir):  # one run per folder, from its first write to its last
            begin_run(out_dir, fresh=True, trains=False)  # an earlier run's files here are stale from now on
            metrics = evaluate_controller(plant, controller, eval_delay, out_dir, figures=figures)
            metrics.update(seed=seed, training=None, train_delay=None, training_diverged=False)
            return stamp(metrics, out_dir / "metrics.json")
    # The Python API's code path: DHP(plant, delay, …).learn() is the same agent (dhp_torch.api), which
    # runs the stages of dhp_torch.pipeline: identify → train (verify) → evaluate → save.
    agent = ADPAgent.from_config(cfg, plant, source.delay, eval_delay)
    with RunLock(out_dir):  # held through the provenance stamp, the run's last write
        return stamp(agent.run(out_dir), out_dir / "metrics.json")


@exit_on_hydra_error(research=True)
@hydra.main(config_path=str(CONFIG_DIR), config_name="train", version_base="1.3")
@exit_on_config_error
def main(cfg: DictConfig) -> float:
    # resume=true hydra.run.dir=<run> from the run folder alone: the run's own recorded training, the
    # overrides given on this command line checked against it (run(cfg) itself takes cfg as complete)
    metrics = run(resumed_config(cfg, output_dir(None)))
    line = summary_line(metrics, output_dir(None), uncertainty=cfg.algo.get("uncertainty"))
    logging.getLogger(__name__).info(line)  # into the job's train.log
    print(line)
    return float("inf") if metrics["cost"] is None else metrics["cost"]


if __name__ == "__main__":
    main()
