"""The save stage: the run folder (networks, records, metrics, the evaluation's files) and the logging.

A run folder holds networks.pt, model.pt, training.json, run_config.json, resume.pt and, on recorded
data, source.json (the training's, :data:`~dhp_torch.core.artifacts.TRAINING_FILES`), metrics.json,
trajectory.csv, states.png (delay.png where τ(k) varies) and, with the logger on, the TensorBoard
events. Every file is written atomically (:mod:`dhp_torch.core.artifacts`); the run's configuration is
recorded as data (:mod:`dhp_torch.runs.resume`).
"""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

from dhp_torch.analysis.figures import delay_figure, state_figure
from dhp_torch.config import ConfigError
from dhp_torch.core.artifacts import (
    TRAINING_FILES,
    RunLock,
    atomic_write,
    begin_run,
    save_figure,
    write_csv,
    write_json,
)
from dhp_torch.core.hparams import log_hparams
from dhp_torch.core.labels import run_label
from dhp_torch.core.observers import TRAINING_FILE
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.simulate import Trajectory
from dhp_torch.pipeline.settings import RunSettings, check_run_dir
from dhp_torch.plants import Plant
from dhp_torch.runs.cache import TrainingCache
from dhp_torch.runs.checkpoint import MODEL_FILE, save_networks
from dhp_torch.runs.resume import Resume, read_record, record_config
from dhp_torch.runs.resume import load as load_resume
from dhp_torch.training.callbacks import log_iteration, member_suffix

TAG_EVAL = "eval/{}"
TAG_CONFIG = "config"
SOURCE_FILE = "source.json"
"""A run on recorded data: the facts of its data and delay estimate, recorded at its start."""


class RunFolder:
    """The run folder a training writes into, with what it keeps there besides the stages' files.

    Parameters
    ----------
    path
        The folder, or ``None`` for a training in memory (:meth:`~dhp_torch.api.ADPAgent.save` writes
        one later).
    config
        The run's composed configuration, recorded as run_config.json (:func:`record_config`), the
        cache's key and the TensorBoard text: data here, never read for settings.
    state
        The state of an interrupted training to go on from (``resume=true``), else ``None``.
    cache
        The content-keyed training cache (``train_cache``), else ``None``.

    Attributes
    ----------
    finished
        A resumed training that had finished and was evaluated: nothing to train.
    writer
        The TensorBoard writer once :meth:`open_writer` made one.
    """

    def __init__(
        self, path: Path | None, config, state: Resume | None = None, cache=None, facts: dict | None = None
    ) -> None:
        self.path, self.config, self.state, self.cache = path, config, state, cache
        self.facts = facts or {}
        self.finished = state is not None and state.finished and (path / "metrics.json").is_file()
        self.writer = None

    @classmethod
    def open(
        cls, config, settings: RunSettings, run_dir: str | Path | None, resume: bool, algo: str
    ) -> RunFolder:
        """The run folder of a training about to start, checked: what needs one has one, a resumed
        run's state is read and matches ``config``, the cache entry is found (nothing is written)."""
        path = None if run_dir is None else Path(run_dir)
        check_run_dir(settings, path, resume)
        state = load_resume(config, path) if resume else None
        facts = (
            {"model": settings.data_model, "metrics": settings.data_metrics} if settings.data_metrics else {}
        )
        if state is not None and (path / SOURCE_FILE).is_file():
            # a resumed run on recorded data: its facts as the run found them (the data need not be here)
            facts = read_facts(path / SOURCE_FILE)
            settings.data_model, settings.data_metrics = facts["model"], facts["metrics"]
        folder = cls(path, config, state, facts=facts)
        if not folder.finished and state is None and settings.train_cache:
            folder.cache = TrainingCache(settings.train_cache, config, algo)
        return folder

    def record_config(self) -> None:
        """run_config.json: the folder stands alone (load() and resume=true read it); on recorded data
        also source.json, the data's facts (metrics.json's ``data``, ``delay_identifiable``, …)."""
        record_config(self.config, self.path)
        if self.facts:
            write_json(self.path / SOURCE_FILE, self.facts)

    def open_writer(self, enabled: bool):
        """The TensorBoard writer of a run with the logger on and a folder to write into, else ``None``."""
        if self.path is not None and enabled:
            from omegaconf import OmegaConf

            self.writer = open_writer(self.path, OmegaConf.to_yaml(self.config, resolve=True))
        return self.writer

    def close(self, metrics: dict, out_dir: Path) -> None:
        """The evaluation's TensorBoard entries (:func:`log_evaluation`), then the writer closed."""
        if self.writer is not None:
            log_evaluation(self.writer, self.config, metrics, out_dir)
            self.writer.close()
            self.writer = None


def read_facts(path: Path) -> dict:
    """source.json of a run folder: ``{"model": {…}, "metrics": {…}}``; anything else is a ConfigError."""
    facts = read_record(path, "resume")
    if not all(isinstance(facts.get(k), dict) for k in ("model", "metrics")):
        raise ConfigError("resume", f"{path} is damaged (expected the objects 'model' and 'metrics')")
    return facts


@contextlib.contextmanager
def held(run_dir: Path | None, fresh: bool) -> Iterator[None]:
    """Hold ``run_dir`` while a run writes into it (a lock: a second writer is one line) and mark it
    incomplete first (:func:`~dhp_torch.core.artifacts.begin_run`; ``fresh``: not a resume). ``None``:
    nothing."""
    if run_dir is None:
        yield
        return
    lock = RunLock(run_dir)
    try:
        begin_run(run_dir, fresh=fresh)
        yield
    finally:
        lock.release()


def save_model(run_dir: Path, model, identification: dict | list, plant: str) -> None:
    """model.pt: the identified model network with its identification record."""
    save_networks(run_dir / MODEL_FILE, model=model, meta={"identification": identification, "plant": plant})


def write_record(run_dir: Path, record: dict) -> None:
    """training.json: the train stage's record (with the identification)."""
    write_json(run_dir / TRAINING_FILE, record)


def save_training(
    run_dir: Path, trainer, record: dict, identification: dict | list | None, plant: str
) -> None:
    """A training held in memory into ``run_dir``: networks.pt, resume.pt, training.json (``record``),
    and model.pt unless the model came from a checkpoint (``identification`` ``None``)."""
    trainer.save(run_dir)  # networks.pt, resume.pt, training.json (the loop's summary)
    if identification is not None:
        save_model(run_dir, trainer.model, identification, plant)
    write_record(run_dir, record)


def writable(path: Path) -> Path:
    """``path`` as a run folder that can be written (made if missing); else a :class:`ConfigError`."""
    if path.exists() and not path.is_dir():
        raise ConfigError("path", f"{path} is a file, not a folder: save() writes a run folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = atomic_write(path / ".write_test", lambda p: p.write_text(""))
        probe.unlink()
    except OSError as exc:
        raise ConfigError("path", f"cannot write into {path}: {exc.strerror or exc}") from None
    return path


def copy_training(src: Path, dst: Path) -> None:
    """The training's files of run folder ``src`` into ``dst`` (atomically, one by one)."""
    for name in TRAINING_FILES:
        if (src / name).is_file():
            atomic_write(dst / name, lambda p, s=src / name: shutil.copyfile(s, p))


def write_evaluation(
    out_dir: str | Path,
    plant: Plant,
    controller: str,
    delay: DelaySchedule,
    traj: Trajectory,
    metrics: dict,
    prefix: str = "",
    seeds: list[int] | None = None,
    figures: bool = True,
) -> None:
    """An evaluation's files: trajectory CSV, state figure, delay figure (where τ(k) varies), metrics
    (``figures=False``: no figures)."""
    out_dir = Path(out_dir)
    write_trajectory(out_dir / f"{prefix}trajectory.csv", traj)
    if figures:
        title = f"{plant.name}, {run_label({**metrics, 'controller': controller})}, {delay.label()}" + (
            "" if traj.x.shape[0] == 1 or seeds is None else f" (seed {seeds[0]})"
        )
        figure = state_figure(traj.x[0].cpu().numpy(), title, u=traj.u[0].cpu().numpy())
        save_figure(figure, out_dir / f"{prefix}states.png")
        if np.unique(traj.tau).size > 1:
            fig = delay_figure(traj.tau, f"τ(k): {delay.label()}", dt=plant.dt)
            save_figure(fig, out_dir / f"{prefix}delay.png")
    write_json(out_dir / f"{prefix}metrics.json", metrics)


def write_metrics(
    out_dir: str | Path,
    plant: Plant,
    controller: str,
    delay: DelaySchedule,
    evaluation,
    seeds,
    figures: bool = True,
) -> None:
    """An :class:`~dhp_torch.pipeline.evaluate.Evaluation` into ``out_dir``: its files when it has a
    trajectory (:func:`write_evaluation`; ``figures=False``: without its figures), metrics.json always."""
    metrics, traj = evaluation
    if traj is None:
        write_json(Path(out_dir) / "metrics.json", metrics)
    else:  # its metrics.json too
        write_evaluation(out_dir, plant, controller, delay, traj, metrics, seeds=seeds, figures=figures)


def write_trajectory(path: Path, traj: Trajectory, member: int = 0) -> None:
    """trajectory.csv: one row per step k = 0 … N; τ and u are empty at k = N (no u(N) is applied)."""
    x = traj.x[member].cpu().numpy()
    u = traj.u[member].cpu().numpy()
    N, n, m = u.shape[0], x.shape[1], u.shape[1]
    rows = [[k, int(traj.tau[k]), *x[k], *u[k]] for k in range(N)]
    rows.append([N, "", *x[N], *([""] * m)])
    header = ["k", "tau", *(f"x_{i + 1}" for i in range(n)), *(f"u_{j + 1}" for j in range(m))]
    write_csv(path, header, rows)


# ------------------------------------------------------------------------------------------------
# TensorBoard


def open_writer(run_dir: Path, config_yaml: str):
    """A TensorBoard writer into ``run_dir``, the run's configuration as its first text."""
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(run_dir))
    writer.add_text(TAG_CONFIG, "```yaml\n" + config_yaml + "\n```")
    return writer


def replay_curves(writer, record: dict, change_name: str) -> None:
    """A cached training's per-iteration curves into ``writer``, as if it had run here."""
    members = record.get("members", [record])
    for j, member in enumerate(members):
        suffix = member_suffix(len(members), member.get("seed"), j)
        for row in member.get("history", []):
            log_iteration(writer, change_name, row, suffix)


def log_evaluation(writer, config: Mapping, metrics: dict, out_dir: Path) -> None:
    """eval/* scalars, the evaluation's state figure, and the HParams entry of this run."""
    for key in ("settling_time", "steady_state_error_pct", "cost"):
        if metrics.get(key) is not None:
            writer.add_scalar(TAG_EVAL.format(key), metrics[key], 0)
    writer.add_scalar(TAG_EVAL.format("diverged"), float(metrics["diverged"]), 0)
    csv = out_dir / "trajectory.csv"
    if csv.exists():
        data = np.genfromtxt(csv, delimiter=",", names=True)
        column = lambda prefix: np.stack([data[c] for c in data.dtype.names if c.startswith(prefix)], 1)  # noqa: E731
        title = f"{metrics['plant']}, {run_label(metrics)}, {metrics['delay']}"
        writer.add_figure("eval/states", state_figure(column("x_"), title, u=column("u_")[:-1]), 0)
    log_hparams(writer, config, metrics)
    writer.flush()
