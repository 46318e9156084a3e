"""Observers of the iteration: TensorBoard, the progress bar, the job log, checkpoints.

The loop calls every callback at fixed points (:mod:`dhp_torch.observers`: ``on_train_start``,
``on_iteration_end`` with that iteration's ``(member, row)`` pairs, ``on_train_end``) and hands it
itself as a :class:`~dhp_torch.observers.Loop`; this module never imports the loop, nor the loop
this module. An ensemble's TensorBoard curves are tagged per member: ``iter/V_model/seed3``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from dhp_torch.artifacts import write_json
from dhp_torch.observers import TRAINING_FILE, Callback, IterationRow, Loop, RunRecord

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter

log = logging.getLogger("dhp_torch.trainer")

TAG_CRITIC_LOSS = "critic/loss"
TAG_ACTION_LOSS = "action/loss"
TAG_CHANGE = "iter/{}"  # iter/lambda_change (DHP) or iter/value_change (HDP)
TAG_V_MODEL = "iter/V_model"
TAG_V_TRUE = "iter/V_true"
TAG_V_CRITIC = "iter/V_critic"
TAG_STATES = "iter/states_used"


def log_iteration(writer: SummaryWriter, change_name: str, row: dict, suffix: str = "") -> None:
    """One iteration's scalars (a row of training.json) to TensorBoard at step i; ``suffix``: the member."""
    i = row["i"]
    pairs = [
        (TAG_CHANGE.format(change_name), "change"),
        (TAG_CHANGE.format(f"relative_{change_name}"), "relative_change"),
        (TAG_CRITIC_LOSS, "critic_loss"),
        (TAG_ACTION_LOSS, "action_loss"),
        (TAG_V_MODEL, "V_model"),
        (TAG_V_TRUE, "V_true"),
        (TAG_V_CRITIC, "V_critic"),
        (TAG_STATES, "states_used"),
    ]
    for tag, key in pairs:
        if row.get(key) is not None:
            writer.add_scalar(tag + suffix, row[key], i)


def member_suffix(trainer_members: int, seed: int | None, j: int) -> str:
    """``""`` for a plain run, ``/seed<s>`` for an ensemble member."""
    return "" if trainer_members == 1 else f"/seed{seed if seed is not None else j}"


class TensorBoardCallback(Callback):
    """Per-iteration scalars: ``iter/…``, ``critic/loss``, ``action/loss``."""

    def __init__(self, writer: SummaryWriter) -> None:
        self.writer = writer

    def on_iteration_end(self, trainer: Loop, rows: list[tuple[int, IterationRow]]) -> None:
        for j, row in rows:
            suffix = member_suffix(trainer.members, trainer.result.members[j].seed, j)
            log_iteration(self.writer, trainer.algo.change_name, vars(row), suffix)
        self.writer.flush()


class ProgressCallback(Callback):
    """A tqdm bar over the iterations; ``enabled=None`` shows it only on a terminal."""

    def __init__(self, enabled: bool | None = None) -> None:
        self.enabled, self.bar = enabled, None

    def on_train_start(self, trainer: Loop) -> None:
        from tqdm.auto import tqdm

        disable = None if self.enabled is None else not self.enabled
        self.bar = tqdm(
            total=trainer.settings.i_max, desc=f"{trainer.algo.name} iterations", disable=disable, leave=False
        )

    def on_iteration_end(self, trainer: Loop, rows: list[tuple[int, IterationRow]]) -> None:
        if rows:
            change = max(row.relative_change for _, row in rows)
            self.bar.set_postfix(change=f"{change:.2e}", running=int(trainer.active.sum()))
        self.bar.update(1)

    def on_train_end(self, trainer: Loop, result: RunRecord) -> None:
        self.bar.close()


class LogCallback(Callback):
    """One line per iteration into the job log, the outcome, a warning when i_max ends the run unconverged."""

    def on_iteration_end(self, trainer: Loop, rows: list[tuple[int, IterationRow]]) -> None:
        for j, row in rows:
            log.info(
                "%s%s iteration %d: %s %.3e (relative %.3e), V_model %s, V_true %s, critic loss %.3e, "
                "action loss %.3e, %.2f s",
                trainer.algo.name,
                _who(trainer, j),
                row.i,
                trainer.algo.change_name,
                row.change,
                row.relative_change,
                "n/a" if row.V_model is None else f"{row.V_model:.4f}",
                "n/a" if row.V_true is None else f"{row.V_true:.4f}",
                row.critic_loss,
                row.action_loss,
                row.seconds,
            )

    def on_train_end(self, trainer: Loop, result: RunRecord) -> None:
        for j, member in enumerate(result.members):
            n, who = len(member.iterations), _who(trainer, j)
            if member.status == "stopped_at_i_max":
                last = member.iterations[-1].relative_change if member.iterations else float("nan")
                log.warning(
                    "%s%s stopped at i_max=%d without converging: the last relative change %.3e is above "
                    "eps=%g (raise trainer.i_max or trainer.eps)",
                    trainer.algo.name,
                    who,
                    trainer.settings.i_max,
                    last,
                    trainer.settings.eps,
                )
            elif member.status == "diverged":
                log.warning("%s%s diverged after %d iterations: %s", trainer.algo.name, who, n, member.reason)
            elif member.status == "converged":
                log.info(
                    "%s%s converged after %d iterations (i = 0 … %d) in %.1f s",
                    trainer.algo.name,
                    who,
                    n,
                    n - 1,
                    result.seconds,
                )


class CheckpointCallback(Callback):
    """networks.pt and training.json after every iteration (atomic: a crash leaves the last good ones)."""

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)

    def on_iteration_end(self, trainer: Loop, rows: list[tuple[int, IterationRow]]) -> None:
        trainer.save(self.out_dir)

    def on_train_end(self, trainer: Loop, result: RunRecord) -> None:
        if any(m.status in ("interrupted", "running") for m in result.members):
            # stopped inside an iteration: the networks may be half-fitted; the last checkpoint stands
            write_json(self.out_dir / TRAINING_FILE, trainer.summary())
        else:  # every member ends with its kept (best verified) iterate
            trainer.save(self.out_dir)


def _who(trainer: Loop, j: int) -> str:
    return "" if trainer.members == 1 else f" (seed {trainer.result.members[j].seed})"
