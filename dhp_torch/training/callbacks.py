"""Observers of the iteration: TensorBoard, the progress bar, the job log, checkpoints.

The loop calls every callback at fixed points (:mod:`dhp_torch.core.observers`: ``on_train_start``,
``on_iteration_end`` with that iteration's ``(member, row)`` pairs, ``on_train_end``) and hands it
itself as a :class:`~dhp_torch.core.observers.Loop`; this module never imports the loop, nor the loop
this module. An ensemble's TensorBoard curves are tagged per member: ``iter/V_model/seed3``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from dhp_torch.core.artifacts import write_json
from dhp_torch.core.observers import TRAINING_FILE, Callback, IterationRow, Loop, RunRecord, StepProgress

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter

log = logging.getLogger("dhp_torch.training.trainer")

TAG_CRITIC_LOSS = "critic/loss"
TAG_ACTION_LOSS = "action/loss"
TAG_CHANGE = "iter/{}"  # iter/lambda_change (DHP) or iter/value_change (HDP)
TAG_V_MODEL = "iter/V_model"
TAG_V_TRUE = "diagnostic/V_true"  # trainer.true_rollout only: V_i(x0) on the true plant, an oracle
TAG_V_CRITIC = "iter/V_critic"
TAG_STATES = "iter/states_used"
TAG_KEPT = "iter/kept"  # the kept iterate's i, at step i: where the kept networks are on the iter/ curves
TAG_KEPT_TEXT = "iter/kept_iterate"  # the same in words, with its V_i(x0) and why it was kept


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

    def on_train_end(self, trainer: Loop, result: RunRecord) -> None:
        for j, member in enumerate(result.members):
            suffix = member_suffix(trainer.members, member.seed, j)
            log_kept(
                self.writer, member.kept, [vars(row) for row in member.iterations], member.reason, suffix
            )
        self.writer.flush()


def log_kept(
    writer: SummaryWriter, kept: int | None, rows: list[dict], reason: str, suffix: str = ""
) -> None:
    """Mark the kept iterate: ``iter/kept`` = i at step i, and a line of text (``iter/kept_iterate``)."""
    row = next((r for r in rows if r["i"] == kept), None)
    if row is None:
        return
    writer.add_scalar(TAG_KEPT + suffix, kept, kept)
    names = {"V_model": "V_model", "V_true": "V_true (diagnostic, true plant)"}
    values = ", ".join(f"{names[k]} {row[k]:.4f}" for k in names if row.get(k) is not None)
    text = f"iteration {kept} of 0 … {rows[-1]['i']} is kept ({values})" + (f": {reason}" if reason else "")
    writer.add_text(TAG_KEPT_TEXT + suffix, text, kept)


ITERATION_USUALLY = (
    "0.3-1 s each on one core for Example 1 at the defaults (longer with more states or members)"
)
"""How long an iteration usually takes (measured: the Quickstart's training, ``train.log``)."""


class ProgressCallback(Callback):
    """A tqdm bar over the iterations; ``enabled=None`` shows it only on a terminal.

    Unless ``enabled`` is ``False``, a first line on stderr (on a terminal or not) says what the loop
    will do and how long an iteration usually takes (:class:`~dhp_torch.core.observers.StepProgress`).
    """

    def __init__(self, enabled: bool | None = None) -> None:
        self.enabled, self.bar = enabled, None

    def on_train_start(self, trainer: Loop) -> None:
        from tqdm.auto import tqdm

        if self.enabled is not False:
            plan = (
                f"up to i_max={trainer.settings.i_max} iterations on the model, each a critic fit, an "
                f"action fit and a verification of the controller"
            )
            StepProgress().start(f"{trainer.algo.name} training", plan, ITERATION_USUALLY)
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
                "%s%s iteration %d: %s %.3e (relative %.3e), V_model %s%s, critic loss %.3e, "
                "action loss %.3e, %.2f s",
                trainer.algo.name,
                _who(trainer, j),
                row.i,
                trainer.algo.change_name,
                row.change,
                row.relative_change,
                "n/a" if row.V_model is None else f"{row.V_model:.4f}",
                _diagnostic(trainer, row),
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
                    "eps=%g (raise trainer.i_max or trainer.eps)%s",
                    trainer.algo.name,
                    who,
                    trainer.settings.i_max,
                    last,
                    trainer.settings.eps,
                    f"; {member.reason}" if member.reason else "",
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


def _diagnostic(trainer: Loop, row: IterationRow) -> str:
    """The log's V_true part where ``trainer.true_rollout`` is on, else nothing."""
    if not trainer.settings.true_rollout:
        return ""
    return f", V_true (diagnostic, true plant) {'n/a' if row.V_true is None else f'{row.V_true:.4f}'}"


def _who(trainer: Loop, j: int) -> str:
    return "" if trainer.members == 1 else f" (seed {trainer.result.members[j].seed})"
