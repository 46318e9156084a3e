"""What the loop shows its observers: a small protocol, so that neither side imports the other.

The loop (:class:`~dhp_torch.trainer.ADPTrainer`) calls every :class:`Callback` at fixed points, as
SB3's ``BaseCallback`` and Lightning's ``Callback`` are called: ``on_train_start``,
``on_iteration_end`` with that iteration's ``(member, row)`` pairs of the members still iterating,
and ``on_train_end``. A callback sees the loop through :class:`Loop`, the few attributes it may
read; :mod:`dhp_torch.callbacks` holds the observers themselves (TensorBoard, tqdm, log, checkpoint).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

TRAINING_FILE = "training.json"
"""The training record of a run folder (the loop's summary, rewritten at each checkpoint)."""


class IterationRow(Protocol):
    """One iteration of one member (:class:`~dhp_torch.trainer.IterationLog`)."""

    i: int
    change: float
    relative_change: float
    V_model: float | None
    V_true: float | None
    critic_loss: float
    action_loss: float
    seconds: float


class MemberRecord(Protocol):
    """One member's outcome so far (:class:`~dhp_torch.trainer.MemberResult`)."""

    seed: int | None
    status: str
    reason: str
    iterations: Sequence[IterationRow]


class RunRecord(Protocol):
    """The training's outcome so far (:class:`~dhp_torch.trainer.TrainingResult`)."""

    seconds: float
    members: Sequence[MemberRecord]


class AlgorithmNames(Protocol):
    name: str
    change_name: str  # lambda_change (DHP) or value_change (HDP)


class LoopSettings(Protocol):
    i_max: int
    eps: float


class Loop(Protocol):
    """The loop as its observers see it."""

    members: int
    algo: AlgorithmNames
    settings: LoopSettings
    result: RunRecord
    active: Any  # (members,) bool tensor: who is still iterating

    def save(self, out_dir: str | Path) -> None: ...

    def summary(self) -> dict: ...


class Callback:
    """Does nothing; subclasses override the hooks they need."""

    def on_train_start(self, trainer: Loop) -> None:
        pass

    def on_iteration_end(self, trainer: Loop, rows: list[tuple[int, IterationRow]]) -> None:
        pass

    def on_train_end(self, trainer: Loop, result: RunRecord) -> None:
        pass
