"""What the loop shows its observers: a small protocol, so that neither side imports the other.

The loop (:class:`~dhp_torch.training.trainer.ADPTrainer`) calls every :class:`Callback` at fixed points, as
SB3's ``BaseCallback`` and Lightning's ``Callback`` are called: ``on_train_start``,
``on_iteration_end`` with that iteration's ``(member, row)`` pairs of the members still iterating,
and ``on_train_end``. A callback sees the loop through :class:`Loop`, the few attributes it may
read; :mod:`dhp_torch.training.callbacks` holds the observers themselves (TensorBoard, tqdm, log, checkpoint).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, TextIO

TRAINING_FILE = "training.json"
"""The training record of a run folder (the loop's summary, rewritten at each checkpoint)."""


class IterationRow(Protocol):
    """One iteration of one member (:class:`~dhp_torch.training.trainer.IterationLog`)."""

    i: int
    change: float
    relative_change: float
    V_model: float | None
    V_true: float | None  # the diagnostic trainer.true_rollout only (an oracle), else None
    critic_loss: float
    action_loss: float
    seconds: float


class MemberRecord(Protocol):
    """One member's outcome so far (:class:`~dhp_torch.training.trainer.MemberResult`)."""

    seed: int | None
    status: str
    reason: str
    kept: int | None  # the iteration whose networks the run keeps (None: none verified, or diverged)
    iterations: Sequence[IterationRow]


class RunRecord(Protocol):
    """The training's outcome so far (:class:`~dhp_torch.training.trainer.TrainingResult`)."""

    seconds: float
    members: Sequence[MemberRecord]


class AlgorithmNames(Protocol):
    name: str
    change_name: str  # lambda_change (DHP) or value_change (HDP)


class LoopSettings(Protocol):
    i_max: int
    eps: float
    true_rollout: bool  # the diagnostic V_true on the true plant is on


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


class StepProgress:
    """Progress of a few long steps on stderr, for a user who would otherwise see a hang.

    :meth:`start` prints one line saying what will run and how long it usually takes, on a terminal
    or not (a log file shows it too); then each call ``progress("robustness")`` prints one line with the
    time so far, on a terminal only, so that a sweep's log stays small. ``log`` (the job log) gets every
    line.
    """

    def __init__(self, stream: TextIO | None = None, log: Callable[[str], Any] | None = None) -> None:
        self.stream, self.log = stream if stream is not None else sys.stderr, log
        self.what, self.began = "", time.perf_counter()

    def start(self, what: str, plan: str, usually: str) -> None:
        """``<what>: <plan>; usually <usually>`` (one line), always."""
        self.what, self.began = what, time.perf_counter()
        self._line(f"{what}: {plan}; usually {usually}", always=True)

    def __call__(self, step: str) -> None:
        self._line(f"{self.what}: {step} ({time.perf_counter() - self.began:.0f} s so far)", always=False)

    def _line(self, text: str, always: bool) -> None:
        if self.log is not None:
            self.log(text)
        if always or self.stream.isatty():
            print(text, file=self.stream, flush=True)
