"""The train stage: the iteration of Algorithm 1 on the identified model, fresh or resumed.

Input: the algorithm, the :class:`~dhp_torch.pipeline.source.Source`, the
:class:`~dhp_torch.pipeline.identify.Networks`, the members' generators and the
:class:`~dhp_torch.pipeline.settings.RunSettings`; the identify stage as a step to run first (its
failure is the training's: a model that diverges leaves ``status: diverged``). Output: a
:class:`Trained`, the records training.json and metrics.json keep. The loop itself is
:class:`~dhp_torch.training.trainer.ADPTrainer`; its observers (:mod:`dhp_torch.training.callbacks`) are
chosen here.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.core.errors import TrainingDivergedError
from dhp_torch.core.observers import Callback
from dhp_torch.core.runtime import one_thread
from dhp_torch.pipeline.identify import (
    IdentifiedModel,
    Networks,
    identify,
    load_cached,
    load_trained,
    restore_model,
)
from dhp_torch.pipeline.save import RunFolder, replay_curves, write_record
from dhp_torch.pipeline.settings import RunSettings
from dhp_torch.pipeline.source import Source
from dhp_torch.plants import Plant
from dhp_torch.runs.checkpoint import POLICY_0
from dhp_torch.runs.resume import Resume
from dhp_torch.training.callbacks import (
    CheckpointCallback,
    LogCallback,
    ProgressCallback,
    TensorBoardCallback,
)
from dhp_torch.training.trainer import ADPTrainer


@dataclass
class Trained:
    """The outcome of the train stage.

    Attributes
    ----------
    record
        training.json: the iteration's summary with every member's history, and ``identification``
        (``None`` for all three: not trained yet).
    training
        The record without history and identification (metrics.json's ``training``).
    identification
        The identify stage's record (metrics.json's ``model``).
    """

    record: dict | None
    training: dict | None
    identification: dict | list | None

    @classmethod
    def from_record(cls, record: dict, identification: dict | list | None = None, **extra) -> Trained:
        """A finished training's record (of a run folder, a cache entry) as an outcome."""
        if identification is None:
            identification = record.get("identification", {})
        return cls(record, {**summary(record), **extra}, identification)


def summary(record: dict) -> dict:
    """The training record without its history and identification (what metrics.json keeps)."""
    training = {k: v for k, v in record.items() if k not in ("history", "identification")}
    if "members" in training:
        training["members"] = [{k: v for k, v in m.items() if k != "history"} for m in training["members"]]
    return training


def build_trainer(
    algorithm: ADPAlgorithm,
    source: Source,
    networks: Networks,
    generators: Sequence[torch.Generator],
    settings: RunSettings,
) -> ADPTrainer:
    """The loop of Algorithm 1 for these networks under the training delay (draws its fixed state set)."""
    return ADPTrainer(
        algorithm,
        source.plant,
        networks.model,
        networks.critic,
        networks.action,
        source.delay,
        generators,
        settings.trainer,
        seeds=settings.seeds,
        verify=settings.verify,
        start=settings.start,
    )


def observers(progress: bool | None, run_dir: Path | None = None, writer=None) -> list[Callback]:
    """The loop's observers: the progress bar, the job log, checkpoints into ``run_dir`` after every
    iteration, TensorBoard scalars into ``writer``."""
    callbacks: list[Callback] = [ProgressCallback(progress), LogCallback()]
    if run_dir is not None:
        callbacks.append(CheckpointCallback(run_dir))
    if writer is not None:
        callbacks.append(TensorBoardCallback(writer))
    return callbacks


def train(
    trainer: ADPTrainer,
    identification: dict | list,
    identify_step: Callable[[], IdentifiedModel] | None = None,
    resume: dict | None = None,
) -> Trained:
    """Run ``identify_step`` (unless the model is there already: a checkpoint, a resumed run), freeze the
    model, and iterate (from ``resume``, a :meth:`~dhp_torch.training.trainer.ADPTrainer.state_dict`, when
    given).

    A :class:`~dhp_torch.core.errors.TrainingDivergedError` of the identification marks every member
    diverged with its reason (the iteration catches its own). A phase-aware run identifies and
    iterates on one torch thread (:func:`~dhp_torch.core.runtime.one_thread`): its numbers do not
    depend on ``threads``.
    """
    reason = ""
    try:
        with one_thread() if trainer.view.clock else contextlib.nullcontext():  # a phase-aware run
            if identify_step is not None:
                identification = identify_step().record
            trainer.model.requires_grad_(False)
            trainer.run(resume=resume)
    except TrainingDivergedError as exc:
        reason = str(exc)
    full = trainer.summary()
    if reason:
        full.update(status="diverged", diverged=True, reason=reason)
        for member in full.get("members", []):
            member.update(status="diverged", diverged=True, reason=reason)
    return Trained({**full, "identification": identification}, summary(full), identification)


def learn(
    trainer: ADPTrainer,
    networks: Networks,
    checkpoint: str | None,
    run_dir: Path | None,
    resume: Resume | None,
    identify_step: Callable[[], IdentifiedModel] | None = None,
) -> Trained:
    """The identify stage (unless ``checkpoint`` gives the model or a resumed run has it), then the
    iteration; training.json into ``run_dir`` when given.

    A ``resume`` takes the identified model from model.pt and goes on from its state (a finished
    training only loads its networks). training.json keeps the identification beside the
    iteration's summary (an ensemble's is a list, one entry per member).
    """
    identification: dict | list = {"checkpoint": str(checkpoint)} if checkpoint else {}
    step = None
    if resume is not None and (resume.finished or resume.state is not None):
        recorded = resume.training.get("identification", identification)
        identification = restore_model(run_dir, networks.model, recorded).record
        if resume.finished:
            load_trained(run_dir, networks, key="resume")
            trainer.bind_clock()  # a phase-aware run: the view takes the loaded model's ω
            return Trained.from_record(resume.training, identification)
    elif not checkpoint:
        step = identify_step
    trained = train(trainer, identification, step, None if resume is None else resume.state)
    if run_dir is not None:
        write_record(run_dir, trained.record)
    return trained


def learn_in(folder: RunFolder, trainer: ADPTrainer, networks: Networks, settings: RunSettings) -> Trained:
    """The train stage in its run folder: a cached training restored (its curves replayed into
    TensorBoard), else :func:`learn` after the identify stage (its model.pt into the folder), stored
    in the cache when there is one."""
    cache, path = folder.cache, folder.path
    s = settings
    identify_step = functools.partial(
        identify,
        trainer.plant,
        networks.model,
        trainer.gens,
        s.identification,
        writer=folder.writer,
        progress=s.trainer.progress,
        run_dir=path,
        recorded=s.data_model,
        omega=trainer.algo.omega,  # algo.omega: a phase-aware model's given ω (None: learnt)
    )
    if folder.state is None and path is not None:
        folder.record_config()  # first: from here on a killed run can resume
    with cache.lock() if cache else contextlib.nullcontext():
        if cache is not None and cache.hit():
            cache.restore(path)
            record = load_cached(path, networks)
            trainer.bind_clock()  # a phase-aware run: the view takes the cached model's ω
            if folder.writer is not None:
                replay_curves(folder.writer, record, trainer.algo.change_name)
            return Trained.from_record(record, reused_from=str(cache.dir))
        trained = learn(trainer, networks, s.checkpoint, path, folder.state, identify_step)
        if cache is not None:
            cache.store(path)
        return trained


def outcome_note(
    training: dict, members: int, run_dir: Path | None, fitted: list[bool], plant: Plant | None = None
) -> str | None:
    """What a user is told on stderr after a training: a single run's divergence and where its files
    are, or a policy that is still u_0 = 0 (``None``: nothing to tell).

    ``plant``: the trained plant. A divergence in an operating box grown wider than the initial one
    (its ``box_record``) names it: the drawn plants that diverged on every seed in grown boxes
    settled in ±1.5 (docs/research/plant_suite_fresh.md)."""
    reason = training.get("reason", "") if training.get("status") == "diverged" else ""
    if reason and members == 1:
        where = f"checkpoints and logs so far are in {run_dir}" if run_dir else "nothing was saved"
        return f"training diverged: {reason}; {where}{wider_box(getattr(plant, 'box_record', None))}"
    if not all(fitted):
        return f"warning: the policy is {POLICY_0} (raise trainer.i_max to 2 or more)"
    return None


def wider_box(box: dict | None) -> str:
    """The note's clause for a box sized wider than the initial one ('' otherwise)."""
    if not box or "initial_x" not in box or not box.get("x", 0) > box["initial_x"]:
        return ""
    return (
        f"; its operating box was sized to x ±{box['x']:.3g} from the plant's closed loop (the initial box"
        f" x ±{box['initial_x']:.3g}): a smaller plant.box of your own, or sizing=paper, trains where"
        " there is less to fit"
    )


def finished_note(run_dir: Path, training: dict) -> str:
    """``resume=true`` of a training that had finished: there is nothing to resume."""
    statuses = sorted({m["status"] for m in training.get("members", [training])})
    return f"{run_dir}: this training already finished ({', '.join(statuses)}); nothing to resume"
