"""Observers of the iteration: TensorBoard, the progress bar, the job log, checkpoints.

The loop (:class:`~dhp_torch.trainer.ADPTrainer`) calls every callback at fixed points, as SB3's
``BaseCallback`` and Lightning's ``Callback`` are called: ``on_train_start``, ``on_iteration_end``
with that iteration's :class:`~dhp_torch.trainer.IterationLog`, and ``on_train_end``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from dhp_torch.artifacts import write_json

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter

    from dhp_torch.trainer import ADPTrainer, IterationLog, TrainingResult

log = logging.getLogger("dhp_torch.trainer")

TAG_CRITIC_LOSS = "critic/loss"
TAG_ACTION_LOSS = "action/loss"
TAG_CHANGE = "iter/{}"  # iter/lambda_change (DHP) or iter/value_change (HDP)
TAG_V_MODEL = "iter/V_model"
TAG_V_TRUE = "iter/V_true"
TAG_V_CRITIC = "iter/V_critic"
TAG_STATES = "iter/states_used"
TRAINING_FILE = "training.json"


class Callback:
    """Does nothing; subclasses override the hooks they need."""

    def on_train_start(self, trainer: ADPTrainer) -> None:
        pass

    def on_iteration_end(self, trainer: ADPTrainer, row: IterationLog) -> None:
        pass

    def on_train_end(self, trainer: ADPTrainer, result: TrainingResult) -> None:
        pass


def log_iteration(writer: SummaryWriter, change_name: str, row: dict) -> None:
    """One iteration's scalars (a row of training.json) to TensorBoard, at step i."""
    i = row["i"]
    writer.add_scalar(TAG_CHANGE.format(change_name), row["change"], i)
    writer.add_scalar(TAG_CHANGE.format(f"relative_{change_name}"), row["relative_change"], i)
    writer.add_scalar(TAG_CRITIC_LOSS, row["critic_loss"], i)
    writer.add_scalar(TAG_ACTION_LOSS, row["action_loss"], i)
    for tag, key in (
        (TAG_V_MODEL, "V_model"),
        (TAG_V_TRUE, "V_true"),
        (TAG_V_CRITIC, "V_critic"),
        (TAG_STATES, "states_used"),
    ):
        if row.get(key) is not None:
            writer.add_scalar(tag, row[key], i)
    writer.flush()


class TensorBoardCallback(Callback):
    """Per-iteration scalars: ``iter/…``, ``critic/loss``, ``action/loss``."""

    def __init__(self, writer: SummaryWriter) -> None:
        self.writer = writer

    def on_iteration_end(self, trainer: ADPTrainer, row: IterationLog) -> None:
        log_iteration(self.writer, trainer.algo.change_name, vars(row))


class ProgressCallback(Callback):
    """A tqdm bar over the iterations; ``enabled=None`` shows it only on a terminal."""

    def __init__(self, enabled: bool | None = None) -> None:
        self.enabled, self.bar = enabled, None

    def on_train_start(self, trainer: ADPTrainer) -> None:
        from tqdm.auto import tqdm

        disable = None if self.enabled is None else not self.enabled
        self.bar = tqdm(
            total=trainer.settings.i_max, desc=f"{trainer.algo.name} iterations", disable=disable, leave=False
        )

    def on_iteration_end(self, trainer: ADPTrainer, row: IterationLog) -> None:
        self.bar.set_postfix(change=f"{row.relative_change:.2e}", V=f"{row.V_model:.3f}")
        self.bar.update(1)

    def on_train_end(self, trainer: ADPTrainer, result: TrainingResult) -> None:
        self.bar.close()


class LogCallback(Callback):
    """One line per iteration into the job log, the outcome, a warning when i_max ends the run unconverged."""

    def on_iteration_end(self, trainer: ADPTrainer, row: IterationLog) -> None:
        log.info(
            "%s iteration %d: %s %.3e (relative %.3e), V_model %.4f, V_true %s, critic loss %.3e, "
            "action loss %.3e, %.2f s",
            trainer.algo.name,
            row.i,
            trainer.algo.change_name,
            row.change,
            row.relative_change,
            row.V_model,
            "n/a" if row.V_true is None else f"{row.V_true:.4f}",
            row.critic_loss,
            row.action_loss,
            row.seconds,
        )

    def on_train_end(self, trainer: ADPTrainer, result: TrainingResult) -> None:
        n = len(result.iterations)
        if result.status == "stopped_at_i_max":
            last = result.iterations[-1].relative_change if result.iterations else float("nan")
            log.warning(
                "%s stopped at i_max=%d without converging: the last relative change %.3e is above "
                "eps=%g (raise trainer.i_max or trainer.eps)",
                trainer.algo.name,
                trainer.settings.i_max,
                last,
                trainer.settings.eps,
            )
        elif result.status == "diverged":
            log.warning("%s diverged after %d iterations: %s", trainer.algo.name, n, result.reason)
        else:
            log.info("%s converged at iteration %d in %.1f s", trainer.algo.name, n - 1, result.seconds)


class CheckpointCallback(Callback):
    """networks.pt and training.json after every iteration (atomic: a crash leaves the last good ones)."""

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)

    def on_iteration_end(self, trainer: ADPTrainer, row: IterationLog) -> None:
        trainer.save(self.out_dir)

    def on_train_end(self, trainer: ADPTrainer, result: TrainingResult) -> None:
        write_json(self.out_dir / TRAINING_FILE, trainer.summary())
