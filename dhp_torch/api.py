"""The Python API: train, evaluate, save and load a DHP or HDP controller, as Stable-Baselines3 reads.

::

    from dhp_torch import DHP, load, make_plant, simulate

    plant = make_plant("example1")
    agent = DHP(plant, delay=2, seed=0, i_max=10, samples=2000).learn()
    metrics, trajectory = agent.evaluate()
    agent.save("runs/example1")
    agent = load("runs/example1")            # no Plant needed: the run knows its plant
    u = agent.predict([1.0, -1.0], [1.0, -1.0])

:class:`ADPAgent` is also the CLI's code path: ``python -m dhp_torch.train`` builds the plant and the
delays from its config and calls :meth:`ADPAgent.from_config` and :meth:`ADPAgent.run`, so that an agent
and a CLI run with the same settings and seed train the same networks and write the same artifacts
(networks.pt, model.pt, training.json, run_config.json, resume.pt, metrics.json, trajectory.csv,
states.png; TensorBoard events when ``logger.enabled``).
"""

from __future__ import annotations

import contextlib
import difflib
import logging
import shutil
import sys
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from dhp_torch.artifacts import RunLock, atomic_write, begin_run, read_json, write_json
from dhp_torch.builders import (
    DelaySpec,
    PlantSpec,
    config_file,
    delay_config,
    linear_plant,
    load_plant,
    make_delay,
    make_plant,
    plant_config,
)
from dhp_torch.callbacks import CheckpointCallback, LogCallback, ProgressCallback, TensorBoardCallback
from dhp_torch.checkpoint import (
    MODEL_FILE,
    NETWORKS_FILE,
    POLICY_0,
    NetworkController,
    load_model,
    load_networks,
    save_networks,
)
from dhp_torch.config import (
    SEED_MAX,
    ConfigError,
    affordable,
    check_run_data,
    instantiate_checked,
    integer,
    random_seed,
)
from dhp_torch.delay_estimate import prepare_recorded
from dhp_torch.delays import DelaySchedule, build_delay
from dhp_torch.ensemble import ModelEnsemble
from dhp_torch.errors import TrainingDivergedError
from dhp_torch.evaluate import ensemble_metrics, evaluation, setting, write_evaluation
from dhp_torch.identification import IdentificationSettings
from dhp_torch.networks import TanhNet
from dhp_torch.plants import DataPlant, Plant, build_plant
from dhp_torch.resume import RESUME_FILE, RUN_CONFIG, Resume, read_record, record_config
from dhp_torch.resume import load as load_resume
from dhp_torch.runtime import configure
from dhp_torch.simulate import Trajectory, simulate
from dhp_torch.state import check_window
from dhp_torch.trainer import ADPTrainer, TrainerSettings
from dhp_torch.verify import VerifySettings

__all__ = [
    "DHP",
    "HDP",
    "ADPAgent",
    "Evaluation",
    "linear_plant",
    "load",
    "make_delay",
    "make_plant",
    "simulate",
]

log = logging.getLogger(__name__)

TAG_EVAL = "eval/{}"
TAG_CONFIG = "config"
GROUPS = ("algo", "model", "trainer", "verify")
"""The config groups whose keys an agent takes as settings (``trainer.*``, ``model.*``, ``algo.*``)."""
TOP_LEVEL = ("ensemble", "threads", "device", "train_cache", "resume", "logger")
"""Top-level keys of ``configs/train.yaml`` an agent takes as settings (seed is an argument)."""
TRAINING_FILES = (NETWORKS_FILE, MODEL_FILE, "training.json", RUN_CONFIG, RESUME_FILE)


class Evaluation(NamedTuple):
    """What :meth:`ADPAgent.evaluate` returns: ``metrics, trajectory = agent.evaluate()``."""

    metrics: dict
    """t_s, e_ss, J of eq. (2), diverged, settled, horizon, the setting and the training record: the
    content of metrics.json."""
    trajectory: Trajectory | None
    """The closed loop from the plant's φ (``None`` when every member's training diverged)."""


class ADPAgent:
    """An iterative ADP controller for a plant with state delay: identify, iterate, evaluate (Algorithm 1).

    The model network x̂(k+1) is identified on samples of the true plant (Section 4.1), then the critic
    and the action network iterate on the frozen model: DHP trains the critic towards eq. (26), HDP
    towards eq. (12), the action towards eq. (28), until ‖critic_{i+1} − critic_i‖ < ε or i_max.

    Parameters
    ----------
    plant
        A :class:`Plant` (:func:`make_plant`, :func:`linear_plant`), a ``configs/plant/`` name or a
        plant config.
    delay
        The training delay τ(k): an int τ, a ``configs/delay/`` name, a delay config or a
        :class:`DelaySchedule` (:func:`make_delay`).
    seed
        Seeds the networks' initial weights, the identification samples and the training states;
        member j of an ensemble is the run of seed ``seed + j``.
    eval_delay
        The evaluation delay (``eval.delay``); default the training delay.
    **settings
        The keys of the config groups, as the CLI takes them: a group's key by itself (``i_max=10``,
        ``samples=2000``, ``state="window"``, ``critic={"hidden": 16}``), a dotted key
        (``**{"trainer.i_max": 10}``), or a whole group (``trainer={"i_max": 10}``); and the top-level
        ``ensemble``, ``threads``, ``device``, ``train_cache``, ``resume``, ``logger``
        (``logger={"enabled": True}`` writes TensorBoard events into the run directory of
        :meth:`learn`). Defaults are those of ``configs/``, but the logger is off. Every key and value
        is checked before any work, with the CLI's checks: a mistake raises :class:`ConfigError`
        naming the key. ``threads``/``device``, when given, set torch's thread count and device as
        the CLI does; otherwise they are left as they are.

    Attributes
    ----------
    plant, delay, eval_delay
        What it trains and evaluates on.
    algorithm
        The :class:`~dhp_torch.algorithms.adp.ADPAlgorithm` (its ``view``: ``algo.state``).
    model, critic, action
        The networks (``(members, …)`` weights for an ensemble).
    training
        The training record (status, iterations, final change, V_i(x0)) once learned, else ``None``.
    cfg
        The full configuration, as ``configs/train.yaml`` composes it.
    """

    algo_name: str = "dhp"
    """The ``configs/algo/`` file the defaults come from."""

    def __init__(
        self,
        plant: PlantSpec,
        delay: DelaySpec = 2,
        *,
        seed: int = 0,
        eval_delay: DelaySpec | None = None,
        **settings: Any,
    ) -> None:
        plant = load_plant(plant)
        delay = make_delay(delay, plant)
        eval_delay = delay if eval_delay is None else make_delay(eval_delay, plant, key="eval.delay")
        cfg = compose_settings(self.algo_name, settings, type(self).__name__)
        cfg.seed = random_seed(seed, "seed")  # an int: numpy's np.int64(3) is one too
        cfg.plant = plant_config(plant) or {"name": plant.name, "info": plant.info()}
        cfg.delay = delay_config(delay)
        if eval_delay is not delay:
            cfg.eval = {"delay": delay_config(eval_delay)}
        if plant_config(plant) is None and cfg.get("train_cache"):
            raise ConfigError(
                "train_cache", "needs a plant built from a config (make_plant, linear_plant) to key entries"
            )
        if "threads" in settings or "device" in settings:
            configure(cfg.get("threads"), cfg.get("device", "cpu"))
        self._setup(cfg, plant, delay, eval_delay)

    @classmethod
    def from_config(
        cls,
        cfg: DictConfig,
        plant: Plant | None = None,
        delay: DelaySchedule | None = None,
        eval_delay: DelaySchedule | None = None,
    ) -> ADPAgent:
        """An agent from a composed ``train`` config (the CLI's): plant and delays built from it unless given.

        Everything a user can get wrong is checked here, before any training.
        """
        plant = build_plant(cfg.plant) if plant is None else plant
        delay = build_delay(cfg.delay, dt=plant.dt, n=plant.n) if delay is None else delay
        if eval_delay is None:
            eval_cfg = (cfg.get("eval") or {}).get("delay")
            eval_delay = delay
            if eval_cfg:
                eval_delay = build_delay(eval_cfg, dt=plant.dt, key="eval.delay", n=plant.n)
        agent = cls.__new__(AGENTS.get(str(cfg.algo.get("_target_", "")).rpartition(".")[2].lower(), cls))
        agent._setup(cfg, plant, delay, eval_delay)
        return agent

    @classmethod
    def from_env(
        cls,
        env: Any,
        delay: DelaySpec = 2,
        *,
        seed: int = 0,
        box: Any = None,
        samples: int = 10_000,
        steps: int | None = None,
        **settings: Any,
    ) -> ADPAgent:
        """An agent trained on random-input data of a Gymnasium env whose observation is x(k).

        Collects ``samples`` steps, then identifies, trains and verifies on the model as
        ``plant=from_data`` does; see :func:`dhp_torch.data.from_env` for the parameters.
        """
        from dhp_torch.data import from_env

        return from_env(cls, env, delay, seed=seed, box=box, samples=samples, steps=steps, **settings)

    def _setup(self, cfg: DictConfig, plant: Plant, delay: DelaySchedule, eval_delay: DelaySchedule) -> None:
        """Build (and so validate) algorithm, settings, networks and trainer: all a run checks first."""
        self.cfg, self.plant, self.delay, self.eval_delay = cfg, plant, delay, eval_delay
        self.seed = seed = random_seed(cfg.seed, "seed")
        torch.manual_seed(seed)
        # recorded data (plant=from_data, from_env): τ estimated if asked, transitions made and checked
        self._data_model, self._data_metrics = prepare_recorded(cfg, plant, delay, seed)
        plant.initial_history(max(delay.bound, eval_delay.bound))
        self.members = E = integer(cfg.get("ensemble", 1), "ensemble", minimum=1)
        model_cfg = {k: v for k, v in cfg.model.items() if k not in ("net", "checkpoint")}
        self.checkpoint = cfg.model.get("checkpoint")
        self.identification_settings = IdentificationSettings.from_config(model_cfg)
        _check_budget_of_members(self.identification_settings, plant, E)
        if seed + E - 1 > SEED_MAX:
            raise ConfigError(
                "seed", f"must be ≤ {SEED_MAX - E + 1} with ensemble={E} (member j has seed + j ≤ {SEED_MAX})"
            )
        self.seeds = [seed + j for j in range(E)]  # seed … seed + E − 1
        self.gens = [torch.Generator().manual_seed(s) for s in self.seeds]
        algo_cfg = {k: v for k, v in cfg.algo.items() if k not in ("critic", "action")}
        self.algorithm = instantiate_checked(OmegaConf.create(algo_cfg), "algo", plant=plant, delay=delay)
        self.view = self.algorithm.view
        check_window(self.view, eval_delay, "eval.delay")
        self.settings = TrainerSettings.from_config(cfg.trainer)
        self.verify_settings = VerifySettings.from_config(cfg.get("verify"))
        _check_sizes(cfg, self.settings, self.identification_settings, plant, self.algorithm, E)
        nets = _networks(cfg, plant, self.algorithm, self.seeds, self.checkpoint)
        self.critic, self.action, self.model = nets
        if isinstance(plant, DataPlant):
            plant.attach(self.model)  # its dynamics are the model network (unless a simulator is given)
        self.trainer = ADPTrainer(
            self.algorithm,
            plant,
            self.model,
            self.critic,
            self.action,
            delay,
            self.gens,
            self.settings,
            seeds=self.seeds,
            verify=self.verify_settings,
        )
        self.training: dict | None = None
        self.identification: dict | list | None = None
        self.out_dir: Path | None = None
        self._record: dict | None = None  # training.json as a run writes it
        self._finished_before = False
        self._writer = None
        self._cache = None
        self._lock: RunLock | None = None  # the run folder's, while a training or run() writes into it
        self._keep_lock = False

    # ----------------------------------------------------------------------------------------------
    # training

    def learn(self, run_dir: str | Path | None = None, resume: bool | None = None) -> ADPAgent:
        """Identify the model network (Section 4.1) and run the iteration of Algorithm 1; returns self.

        Parameters
        ----------
        run_dir
            Where the training keeps its files while it runs (networks.pt, resume.pt and training.json
            after every iteration, model.pt, run_config.json; TensorBoard events when the logger is
            on), as the CLI's run directory. ``None``: in memory only; :meth:`save` writes them later.
        resume
            Go on with the interrupted training in ``run_dir`` (``resume=true`` of the CLI); default
            the ``resume`` setting.

        A diverged training does not raise: :attr:`training` says ``status: diverged`` and why.
        """
        if self.training is not None:
            raise RuntimeError("this agent has learned already; build a new one to train again")
        cfg = self.cfg
        out_dir = None if run_dir is None else Path(run_dir)
        resume = bool(cfg.get("resume")) if resume is None else bool(resume)
        if resume and out_dir is None:
            raise ConfigError("resume", "needs the run directory: agent.learn(run_dir, resume=True)")
        if out_dir is None and cfg.get("train_cache"):
            raise ConfigError("train_cache", "needs a run directory to restore into: agent.learn(run_dir)")
        if out_dir is None and cfg.logger.get("enabled"):
            raise ConfigError("logger.enabled", "TensorBoard needs a run directory: agent.learn(run_dir)")
        state = load_resume(cfg, out_dir) if resume else None
        self.out_dir = out_dir
        if state is not None and state.finished and (out_dir / "metrics.json").is_file():
            self._finished_before = True
            self._train(state)
            return self
        cache = None
        if state is None and cfg.get("train_cache"):
            from dhp_torch.cache import TrainingCache

            cache = TrainingCache(cfg.train_cache, cfg, self.algorithm.name)
        self._cache = cache
        # Everything is checked: only now does the run leave files behind. It starts incomplete.
        if out_dir is not None:
            self._lock = RunLock(out_dir)
        try:
            if out_dir is not None:
                begin_run(out_dir, fresh=state is None)
            self._learn(cfg, out_dir, state, cache)
        finally:
            if not self._keep_lock:  # run() holds it through the evaluation
                self._release()
        return self

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _learn(self, cfg: DictConfig, out_dir: Path | None, state: Resume | None, cache) -> None:
        """The training itself, once everything is checked and the run folder is held and marked."""
        writer = None
        if out_dir is not None and cfg.logger.get("enabled"):
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(log_dir=str(out_dir))
            writer.add_text(TAG_CONFIG, "```yaml\n" + OmegaConf.to_yaml(cfg, resolve=True) + "\n```")
        self._writer = writer
        callbacks = [ProgressCallback(self.settings.progress), LogCallback()]
        if out_dir is not None:
            callbacks.append(CheckpointCallback(out_dir))
        if writer is not None:
            callbacks.append(TensorBoardCallback(writer))
        self.trainer.callbacks = callbacks
        with cache.lock() if cache else contextlib.nullcontext():
            if cache is not None and cache.hit():
                self._restore(cache)
            else:
                if state is None and out_dir is not None:
                    record_config(cfg, out_dir)
                self._train(state)
                if cache is not None:
                    cache.store(out_dir)
        reason = self.training.get("reason", "") if self.training.get("status") == "diverged" else ""
        if reason and self.members == 1:
            where = f"checkpoints and logs so far are in {out_dir}" if out_dir else "nothing was saved"
            print(f"training diverged: {reason}; {where}", file=sys.stderr)
        elif not all(self.action_fitted()):
            print(f"warning: the policy is {POLICY_0} (raise trainer.i_max to 2 or more)", file=sys.stderr)

    def _train(self, resume: Resume | None = None) -> None:
        """Identification (unless a checkpoint is given), then the iteration.

        A ``resume`` takes the identified model from model.pt and goes on from its state (a finished
        training only loads its networks). training.json keeps the identification beside the
        iteration's summary; :attr:`training` does not repeat it (metrics.json has it under
        ``model``). An ensemble's identification is a list, one entry per member.
        """
        trainer, model, out_dir, checkpoint = self.trainer, self.model, self.out_dir, self.checkpoint
        identification: dict | list = {"checkpoint": str(checkpoint)} if checkpoint else {}
        reason = ""
        if resume is not None and (resume.finished or resume.state is not None):
            identification = resume.training.get("identification", identification)
            model.load_state_dict(load_networks(out_dir / MODEL_FILE, key="resume")[0]["model"].state_dict())
            if resume.finished:
                nets, _ = load_networks(out_dir / NETWORKS_FILE, key="resume")
                trainer.critic.load_state_dict(nets["critic"].state_dict())
                trainer.action.load_state_dict(nets["action"].state_dict())
                self._record = resume.training
                self.training = _summary(resume.training)
                self.identification = identification
                return
        try:
            if not checkpoint and (resume is None or resume.state is None):
                progress = self.settings.progress
                found = _identify(
                    self.plant, model, self.gens, self._writer, self.identification_settings, progress
                )
                found = [{**f, **self._data_model} for f in found]
                identification = found[0] if len(found) == 1 else found
                if out_dir is not None:
                    self._save_model(out_dir, identification)
            model.requires_grad_(False)
            trainer.run(resume=None if resume is None else resume.state)
        except TrainingDivergedError as exc:  # identification; the iteration catches its own
            reason = str(exc)
        full = trainer.summary()
        if reason:
            full.update(status="diverged", diverged=True, reason=reason)
            for member in full.get("members", []):
                member.update(status="diverged", diverged=True, reason=reason)
        self._record = {**full, "identification": identification}
        if out_dir is not None:
            write_json(out_dir / "training.json", self._record)
        self.training = _summary(full)
        self.identification = identification

    def _save_model(self, out_dir: Path, identification: dict | list) -> None:
        meta = {"identification": identification, "plant": self.plant.name}
        save_networks(out_dir / MODEL_FILE, model=self.model, meta=meta)

    def _restore(self, cache) -> None:
        """Load a cached training into the networks and the run directory; replay its curves."""
        from dhp_torch.callbacks import log_iteration, member_suffix

        out_dir = self.out_dir
        cache.restore(out_dir)
        record_config(self.cfg, out_dir)  # the run folder stands alone: load() and resume=true read it
        summary = read_record(out_dir / "training.json", "train_cache")
        if (out_dir / NETWORKS_FILE).is_file():
            nets, _ = load_networks(out_dir / NETWORKS_FILE, key="train_cache")
            self.critic.load_state_dict(nets["critic"].state_dict())
            self.action.load_state_dict(nets["action"].state_dict())
            if "model" in nets:
                self.model.load_state_dict(nets["model"].state_dict())
        if self._writer is not None:
            members = summary.get("members", [summary])
            for j, member in enumerate(members):
                suffix = member_suffix(len(members), member.get("seed"), j)
                for row in member.get("history", []):
                    log_iteration(self._writer, self.algorithm.change_name, row, suffix)
        self._record = summary
        self.training = {**_summary(summary), "reused_from": str(cache.dir)}
        self.identification = summary.get("identification", {})

    # ----------------------------------------------------------------------------------------------
    # using the trained controller

    def _check_trained(self, what: str) -> None:
        """Refuse to use the action network before it was trained (its weights are random)."""
        if self.training is None:
            raise RuntimeError(
                f"{what}() needs a trained agent: call learn() first, or load() a trained run "
                "(the action network still has its random initial weights)"
            )

    @property
    def controller(self) -> NetworkController:
        """The action network as a :class:`~dhp_torch.algorithms.base.Controller`, u(k) = û of eq. (27)
        (for :func:`simulate`, :func:`~dhp_torch.evaluate.evaluate_controller`, the Gymnasium envs)."""
        return NetworkController(self.action, self.view, self.algorithm.name, self.action_fitted())

    def action_fitted(self) -> list[bool]:
        """Per member: was the action network fitted? Not when the training stopped after iteration 0
        (which fits only the critic, u_0 = 0 by eq. (8)); such a member's policy is u = 0."""
        training = self.training or {}
        members = training.get("members", [training]) if training else [{}] * self.members
        return [m.get("iterations") is None or int(m["iterations"]) >= 2 for m in members]

    def predict(self, x: Any, x_del: Any = None) -> np.ndarray:
        """u(k) = û of eq. (27) for one state or a batch, as a float64 array.

        Parameters
        ----------
        x
            The paper's view (``algo.state=current``): x(k), ``(n,)`` or ``(batch, n)``, with
            ``x_del`` = x(k−τ(k)) of the same shape; or, without ``x_del``, the observation
            [x(k), x(k−τ(k))] ``(2n,)`` of the ``current`` env. The window view: z(k) = [x(k), …, x(k−b)]
            as ``(b+1, n)`` newest first or flattened ``((b+1)·n,)`` (the ``window`` env's observation),
            or a batch of either.

        Returns
        -------
        numpy.ndarray
            u(k), ``(m,)`` or ``(batch, m)``; an ensemble's is ``(members, …, m)``.
        """
        self._check_trained("predict")
        n, b = self.plant.n, self.view.history_len
        x = torch.as_tensor(_finite_array(x, "x"))
        if x_del is not None:
            x_del = _finite_array(x_del, "x_del")
        if b == 0:  # [x(k), x(k−τ(k))]
            if x_del is None:
                if x.shape[-1] != 2 * n:
                    shape = tuple(x.shape)
                    raise ValueError(
                        f"expected [x(k), x(k−τ)] of {2 * n} entries or x and x_del, got {shape}"
                    )
                x, x_del = x[..., :n], x[..., n:]
            x_del = torch.as_tensor(np.asarray(x_del, dtype=np.float64))
            if x.ndim not in (1, 2) or x.shape[-1] != n or x_del.shape != x.shape:
                shapes = f"{tuple(x.shape)}, {tuple(x_del.shape)}"
                raise ValueError(f"x and x_del must be (n={n},) or (batch, {n}), got {shapes}")
            window, single = x.unsqueeze(-2), x.ndim == 1
        else:
            L = b + 1
            if x.shape[-1] == L * n and (x.ndim == 1 or x.shape[-2] != L):
                x = x.unflatten(-1, (L, n))
            if x.ndim not in (2, 3) or tuple(x.shape[-2:]) != (L, n):
                want = f"z(k) = [x(k), …, x(k−{b})]: ({L}, {n}) or ({L * n},)"
                raise ValueError(f"the window view reads {want}, got {tuple(x.shape)}")
            window, single = x, x.ndim == 2
            x_del = window[..., 0, :]  # unread by the window view
        window, x_del = window.reshape(-1, *window.shape[-2:]), x_del.reshape(-1, n)
        E = self.members
        if E > 1:
            window, x_del = window.repeat(E, 1, 1), x_del.repeat(E, 1)
        u = self.controller(0, x_del, window).numpy()
        if E > 1:
            u = u.reshape(E, -1, u.shape[-1])
            return u[:, 0] if single else u
        return u[0] if single else u

    def evaluate(self, delay: DelaySpec | None = None, out_dir: str | Path | None = None) -> Evaluation:
        """Simulate the closed loop on the true plant from its φ over its horizon; (metrics, trajectory).

        Parameters
        ----------
        delay
            The evaluation delay; default ``eval_delay`` (the training delay unless given).
        out_dir
            Also write trajectory.csv, states.png (delay.png where τ(k) varies) and metrics.json there.

        Returns
        -------
        Evaluation
            ``metrics``: settling time t_s, steady-state error e_ss, the cost J of eq. (2), diverged,
            settled, horizon, the setting, and the training record (metrics.json of a run);
            ``trajectory``: the :class:`Trajectory`.
        """
        self._check_trained("evaluate")
        if delay is None:
            delay = self.eval_delay
        else:
            delay = make_delay(delay, self.plant, key="eval.delay")
            check_window(self.view, delay, "eval.delay")
            self.plant.initial_history(delay.bound)
        metrics, traj = self._evaluate(delay)
        if out_dir is not None:
            if traj is not None:
                name = self.algorithm.name
                write_evaluation(out_dir, self.plant, name, delay, traj, metrics, seeds=self.seeds)
            write_json(Path(out_dir) / "metrics.json", metrics)
        return Evaluation(metrics, traj)

    def _evaluate(self, delay: DelaySchedule) -> tuple[dict, Trajectory | None]:
        E, plant = self.members, self.plant
        training = self.training or {}
        records = training.get("members", [training]) if training else []
        # a diverged member that kept a verified iterate has a controller to evaluate; the others do not
        failed = [_failed(m) for m in records]
        traj = None
        if failed and all(failed):  # nothing to evaluate
            failure = _diverged_metrics(plant)
            metrics = failure if E == 1 else ensemble_metrics([failure] * E, self.seeds)
            metrics.update(setting(plant, self.algorithm.name, delay))
        else:
            metrics, traj = evaluation(plant, self.controller, delay, seeds=self.seeds)
            if E > 1 and any(failed):  # a diverged member counts as a failure, not as evaluated
                members = [
                    _diverged_metrics(plant) if fail else {k: v for k, v in m.items() if k != "seed"}
                    for fail, m in zip(failed, metrics["members"], strict=True)
                ]
                metrics.update(ensemble_metrics(members, self.seeds))
        fitted = self.action_fitted()
        metrics.update(
            action_fitted=fitted[0] if E == 1 else fitted,
            seed=self.seed,
            training=self.training,
            model=self.identification,
            train_delay=self.delay.label(),
            training_diverged=bool(failed) and all(failed),
            **self._data_metrics,
        )
        if E > 1:
            metrics["ensemble"] = E
        if self._cache is not None:
            metrics["train_cache"] = str(self._cache.dir)
        return metrics, traj

    def analyze(self, out_dir: str | Path | None = None, **settings: Any) -> dict:
        """Stability, robustness and the gap to the clairvoyant bound of the trained controller.

        The record ``python -m dhp_torch.analyze run=…`` writes as analysis.json
        (:func:`dhp_torch.analysis.analyze`; keys ``linearization``, ``spectral_radius``, ``robustness``,
        ``bound``, ``gap``); ``settings`` are :class:`~dhp_torch.analysis.AnalysisSettings` fields
        (``histories=16``, ``restarts=8``, …); with ``out_dir`` also analysis.json, .png and .md there.
        """
        from dhp_torch.analysis import AnalysisSettings, analyze

        return analyze(self, AnalysisSettings(**settings), out_dir=out_dir)

    # ----------------------------------------------------------------------------------------------
    # files

    def save(self, path: str | Path) -> Path:
        """Write the run directory the CLI writes: the training's files and the evaluation's.

        networks.pt, model.pt, training.json, run_config.json, resume.pt (those of :meth:`learn`'s run
        directory, copied when it was another one) and the evaluation under ``eval_delay``:
        metrics.json, trajectory.csv, states.png (delay.png where τ(k) varies). :func:`load` reads it
        back. Returns the directory.
        """
        if self.training is None:
            raise RuntimeError("nothing to save: call learn() first")
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise ConfigError("path", f"{path} is a file, not a folder: save() writes a run folder")
        try:
            path.mkdir(parents=True, exist_ok=True)
            probe = atomic_write(path / ".write_test", lambda p: p.write_text(""))
            probe.unlink()
        except OSError as exc:
            raise ConfigError("path", f"cannot write into {path}: {exc.strerror or exc}") from None
        if self.out_dir is None:
            self.trainer.save(path)  # networks.pt, resume.pt, training.json (summary)
            if not self.checkpoint:
                self._save_model(path, self.identification)
            write_json(path / "training.json", self._record)
            record_config(self.cfg, path)
        elif path.resolve() != self.out_dir.resolve():
            for name in TRAINING_FILES:
                if (self.out_dir / name).is_file():
                    atomic_write(path / name, lambda p, src=self.out_dir / name: shutil.copyfile(src, p))
        from dhp_torch.provenance import stamp

        stamp(self._finish(path), path / "metrics.json")
        return path

    def run(self, out_dir: str | Path) -> dict:
        """The CLI's run: :meth:`learn` in ``out_dir``, evaluate, write metrics.json; returns the metrics."""
        out_dir = Path(out_dir)
        self._keep_lock = True
        try:
            self.learn(out_dir)
            if self._finished_before:
                training = self.training or {}
                statuses = sorted({m["status"] for m in training.get("members", [training])})
                print(
                    f"{out_dir}: this training already finished ({', '.join(statuses)}); nothing to resume",
                    file=sys.stderr,
                )
                return read_json(out_dir / "metrics.json")
            return self._finish(out_dir)
        finally:
            self._keep_lock = False
            self._release()

    def _finish(self, out_dir: Path) -> dict:
        """Evaluate under ``eval_delay`` into ``out_dir``, write metrics.json and TensorBoard; the metrics."""
        metrics, _ = self.evaluate(out_dir=out_dir)
        if self._writer is not None:
            _log_evaluation(self._writer, self.cfg, metrics, out_dir)
            self._writer.close()
            self._writer = None
        return read_json(out_dir / "metrics.json")

    def __repr__(self) -> str:
        status = "not trained" if self.training is None else self.training.get("status")
        return (
            f"{type(self).__name__}(plant={self.plant.name!r}, delay={self.delay.label()!r}, "
            f"seed={self.seed}, state={self.view.kind!r}, members={self.members}: {status})"
        )


class DHP(ADPAgent):
    """Iterative Dual Heuristic Programming (Sections 3-4): the critic λ̂ ≈ ∂V/∂x(k) of eq. (25) is trained
    towards eq. (26), the action towards eq. (28). See :class:`ADPAgent` for the parameters.

    Examples
    --------
    >>> agent = DHP("example1", delay=2, seed=0, i_max=10, samples=2000).learn()
    >>> metrics, trajectory = agent.evaluate()
    """

    algo_name = "dhp"


class HDP(ADPAgent):
    """Iterative Heuristic Dynamic Programming ([17]): a scalar critic V̂ trained towards eq. (12), the same
    action target (28) with λ̂ = ∂V̂/∂x by autograd. See :class:`ADPAgent` for the parameters."""

    algo_name = "hdp"


AGENTS = {"dhp": DHP, "hdp": HDP}


def load(
    path: str | Path,
    plant: Plant | None = None,
    eval_delay: DelaySpec | None = None,
    *,
    trust: Sequence[str] = (),
) -> ADPAgent:
    """The trained agent of a run directory (of :meth:`ADPAgent.save`, :meth:`ADPAgent.learn` or the CLI).

    The plant and the training delay are rebuilt from ``run_config.json``, the networks read from
    ``networks.pt`` and the training record from ``training.json``: no Plant object is needed.

    A run folder is data (it may come from anyone): ``run_config.json`` is rebuilt only if every
    ``_target_`` in it names one of dhp_torch's own classes at its place and ``plant.f`` is one of
    dhp_torch's functions (:func:`~dhp_torch.config.check_run_data`), checked before anything is
    built; anything else is a one-line :class:`ConfigError`. networks.pt is read with
    ``weights_only=True`` and its sizes and weights checked.

    Parameters
    ----------
    path
        The run directory.
    plant
        Only for a plant that cannot be rebuilt from its config (one built in Python whose f is a lambda).
    eval_delay
        The evaluation delay; default the training delay.
    trust
        User code the run names that you vouch for: ``"module:function"`` of a ``plant.f`` or the
        dotted name of a user class (``"mymodule.MyPlant"``).
    """
    path = Path(path)
    if not (path / RUN_CONFIG).is_file() or not (path / NETWORKS_FILE).is_file():
        raise ConfigError("path", f"{path} holds no trained run ({RUN_CONFIG} and {NETWORKS_FILE})")
    recorded = read_record(path / RUN_CONFIG, "path")
    record = read_record(path / "training.json", "path")
    if plant is not None:  # the caller's plant is used as is: its recorded config is not rebuilt
        name = (recorded.get("plant") or {}).get("name") if isinstance(recorded.get("plant"), dict) else None
        recorded = {**recorded, "plant": {"name": name if isinstance(name, str) else plant.name}}
    check_run_data(recorded, str(path / RUN_CONFIG), trust)
    cfg = OmegaConf.create(recorded)
    cfg.update({"logger": {"enabled": False}, "resume": False, "train_cache": None})
    if plant is None:
        try:
            plant = build_plant(cfg.plant)
        except ConfigError as exc:
            raise ConfigError(
                exc.key,
                f"{str(exc).split(': ', 1)[1]} (the plant of {path} cannot be rebuilt from its "
                f"{RUN_CONFIG}; pass load(path, plant=…))",
            ) from None
    elif plant.name != cfg.plant.get("name", plant.name):
        raise ConfigError("plant", f"{path} was trained on plant {cfg.plant.name!r}, not {plant.name!r}")
    delay = build_delay(cfg.delay, dt=plant.dt, n=plant.n)
    eval_schedule = None if eval_delay is None else make_delay(eval_delay, plant, key="eval.delay")
    agent = ADPAgent.from_config(cfg, plant, delay, eval_schedule)
    nets, _ = load_networks(path / NETWORKS_FILE, key="path")
    for name in ("model", "critic", "action"):
        getattr(agent, name).load_state_dict(nets[name].state_dict())
    agent._record = record
    agent.training = _summary(agent._record)
    agent.identification = agent._record.get("identification", {})
    agent.out_dir = path
    return agent


def compose_settings(algo: str, settings: dict, owner: str = "ADPAgent") -> DictConfig:
    """The ``train`` config of an agent: ``configs/`` defaults of the groups, the settings merged in.

    A key of a group (``i_max``) goes into that group (every group key is unique across algo, model,
    trainer); a dotted key (``trainer.i_max``) or a group's mapping (``trainer={…}``) as written; an
    unknown key is a :class:`ConfigError` naming it, with the nearest settings.
    """
    cfg = OmegaConf.create(
        {
            "seed": 0,
            "ensemble": 1,
            "threads": None,
            "device": "cpu",
            "train_cache": None,
            "resume": False,
            "algo": config_file("algo", algo),
            "model": config_file("model", "default"),
            "trainer": config_file("trainer", "default"),
            "verify": config_file("verify", "default"),
            "logger": {"enabled": False},
        }
    )
    owners = {key: group for group in GROUPS for key in cfg[group]}
    owners.update({f.name: "trainer" for f in fields(TrainerSettings)})
    for key, value in settings.items():
        value = str(value) if isinstance(value, Path) else value
        if isinstance(value, dict | DictConfig) and key in (*GROUPS, "logger"):
            for sub, v in value.items():
                OmegaConf.update(cfg, f"{key}.{sub}", v, merge=True, force_add=True)
        elif key in TOP_LEVEL:
            cfg[key] = value
        elif "." in key and key.partition(".")[0] in (*GROUPS, "logger"):
            OmegaConf.update(cfg, key, value, merge=True, force_add=True)
        elif key in owners:
            OmegaConf.update(cfg, f"{owners[key]}.{key}", value, merge=True, force_add=True)
        else:
            known = sorted(owners) + list(TOP_LEVEL)
            near = difflib.get_close_matches(key.rpartition(".")[2], known, n=3)
            named = [f"{k} ({owners[k]}.{k})" if k in owners else k for k in near]
            hint = f"; did you mean {', '.join(named)}?" if near else ""
            raise ConfigError(
                key,
                f"is not a setting of {owner}{hint or '.'} Settings are the keys of trainer.*, model.*, "
                f"algo.* (e.g. i_max, samples, state) and {', '.join(TOP_LEVEL)}",
            )
    return cfg


def _summary(record: dict) -> dict:
    """The training record without its history and identification (what metrics.json keeps)."""
    training = {k: v for k, v in record.items() if k not in ("history", "identification")}
    if "members" in training:
        training["members"] = [{k: v for k, v in m.items() if k != "history"} for m in training["members"]]
    return training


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
    K = algorithm.planning.K if algorithm.planning.mode == "ensemble" else None
    if checkpoint:
        model = load_model(checkpoint, plant)
        if model.members != len(seeds):  # one identified model for every member
            model = type(model).stack([model.member(0)] * len(seeds)) if len(seeds) > 1 else model.member(0)
        have = model.K if isinstance(model, ModelEnsemble) else None
        if K is not None and have != K:
            raise ConfigError(
                "model.checkpoint",
                f"algo.uncertainty=ensemble with algo.models={K} needs a model ensemble of {K} members; "
                f"{checkpoint} holds {'a plain model network' if have is None else f'{have} members'}",
            )
        if K is None and have is not None:
            model = model.nominal  # the ensemble's nominal model is the paper's model network
    elif K is not None:
        model = ModelEnsemble.around(model, K)
    return critic, action, model


def _failed(member: dict) -> bool:
    """A member's training diverged and left no verified controller behind."""
    return member.get("status") == "diverged" and not member.get("verified")


MIN_TRAIN_SAMPLES = 10
"""The fewest identification samples the model network is fitted on (model.samples' own minimum)."""
K_MAX = 2**53
"""The largest ``model.k_max``: every step k below it is exact in float64, where F(k) = cos k is computed."""


def _check_budget_of_members(settings: IdentificationSettings, plant: Plant, E: int) -> None:
    """The identification data of E members fit in memory; one member's not fitting is ``model.samples``'."""
    n_val = max(1, round(settings.val_fraction * settings.samples))  # as identification splits them
    if settings.samples - n_val < MIN_TRAIN_SAMPLES:
        raise ConfigError(
            "model.val_fraction",
            f"leaves {settings.samples - n_val} of model.samples={settings.samples} to train the model "
            f"network on; at least {MIN_TRAIN_SAMPLES} are needed (lower it or raise model.samples)",
        )
    settings.check_memory(plant, 1)
    try:
        settings.check_memory(plant, E)
    except ConfigError as exc:
        raise ConfigError("ensemble", f"{E} members: {str(exc).split(': ', 1)[1]}") from None
    if settings.k_max > K_MAX:
        raise ConfigError(
            "model.k_max", f"must be ≤ 2**53 = {K_MAX} (k exact in float64), got {settings.k_max}"
        )


def _check_sizes(
    cfg: DictConfig, s: TrainerSettings, ident: IdentificationSettings, plant: Plant, algorithm, E: int
) -> None:
    """Every size a run allocates by, checked before any work (a size of 1e30 is one line, not a hang).

    A rollout longer than the states an iteration keeps is cut (:mod:`dhp_torch.sampling`), so
    ``trainer.rollout_steps`` ≤ ``trainer.states``. A network's fit builds, per member, a Gauss–Newton
    matrix of P² numbers for its P weights (:mod:`dhp_torch.lm`) and Jacobian rows of P numbers for
    its Gauss–Newton states; that must fit in memory for every member.
    """
    if s.rollout_steps > s.states:
        raise ConfigError(
            "trainer.rollout_steps",
            f"must be ≤ trainer.states={s.states} (a rollout longer than the states an iteration keeps "
            f"is cut), got {s.rollout_steps}",
        )
    view, n, m = algorithm.view, plant.n, plant.m
    K = algorithm.planning.K if algorithm.planning.mode == "ensemble" else 1
    rows = min(s.gn_states, s.states)
    nets = [
        ("algo.critic", cfg.algo.critic, view.critic_in, algorithm.critic_dim, E, rows),
        ("algo.action", cfg.algo.action, view.action_in, m, E, rows),
    ]
    if not cfg.model.get("checkpoint"):
        nets.append(("model.net", cfg.model.net, 2 * n + m, n, E * K, min(ident.gn_samples, ident.samples)))
    for key, net, i, o, members, gn_rows in nets:
        h = net.get("hidden", 8)
        if isinstance(h, bool) or not isinstance(h, int | float) or h < 1 or h != int(h):
            continue  # the network's own check names it
        h = int(h)
        P = h * (i + 1) + h * o + o
        need = members * (P * P + gn_rows * P)
        what = f"the fit of a {i}-{h}-{o} network ({P} weights, a {P}×{P} Gauss–Newton matrix) × {members}"
        affordable(need, f"{key}.hidden", what)


def _finite_array(value: Any, name: str) -> np.ndarray:
    """``value`` as a float64 array of finite numbers (a NaN state has no action); else ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite entries (NaN or inf): a state must be finite")
    return arr


def _diverged_metrics(plant: Plant) -> dict:
    keys = ("settling_time", "steady_state_error_pct", "cost")
    return {**dict.fromkeys(keys), "diverged": True, "settled": False, "horizon": plant.horizon}


def _identify(
    plant: Plant, model, gens, writer, settings: IdentificationSettings, progress: bool | None
) -> list[dict]:
    from tqdm.auto import tqdm

    from dhp_torch.identification import identify_model

    disable = None if progress is None else not progress
    fits = 3 if isinstance(model, ModelEnsemble) else 1  # the nominal model, then mean and covariance heads
    total = fits * settings.iterations
    with tqdm(total=total, desc="model identification", disable=disable, leave=False) as bar:
        data = plant.identification_data() if isinstance(plant, DataPlant) else None
        results = identify_model(plant, model, gens, settings, writer=writer, progress=bar, transitions=data)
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
        if r.ensemble is not None:
            log.info(
                "model ensemble%s: %d members, validation MSE of the means %s; variance per state: "
                "aleatoric (tr Σ/n) %s, epistemic (across the means) %.3e",
                "" if len(results) == 1 else f" {j}",
                r.ensemble["models"],
                " ".join(f"{v:.3e}" for v in r.ensemble["mean_val_mse"]),
                " ".join(f"{v:.3e}" for v in r.ensemble["aleatoric_variance"]),
                r.ensemble["epistemic_variance"],
            )
    return [r.as_dict() for r in results]


def _log_evaluation(writer, cfg: DictConfig, metrics: dict, out_dir: Path) -> None:
    """eval/* scalars, the evaluation's state figure, and the HParams entry of this run."""
    from dhp_torch.figures import state_figure
    from dhp_torch.hparams import log_hparams

    for key in ("settling_time", "steady_state_error_pct", "cost"):
        if metrics.get(key) is not None:
            writer.add_scalar(TAG_EVAL.format(key), metrics[key], 0)
    writer.add_scalar(TAG_EVAL.format("diverged"), float(metrics["diverged"]), 0)
    csv = out_dir / "trajectory.csv"
    if csv.exists():
        data = np.genfromtxt(csv, delimiter=",", names=True)
        column = lambda prefix: np.stack([data[c] for c in data.dtype.names if c.startswith(prefix)], 1)  # noqa: E731
        title = f"{metrics['plant']}, {metrics['controller']}, {metrics['delay']}"
        writer.add_figure("eval/states", state_figure(column("x_"), title, u=column("u_")[:-1]), 0)
    log_hparams(writer, cfg, metrics)
    writer.flush()
