"""The Python API: train, evaluate, save and load a DHP or HDP controller, as Stable-Baselines3 reads.

::

    from dhp_torch import DHP, load, make_plant
    from dhp_torch.dynamics import simulate

    plant = make_plant("example1")
    agent = DHP(plant, delay=2, seed=0, i_max=10, samples=2000).learn()
    metrics, trajectory = agent.evaluate()
    agent.save("runs/example1")
    agent = load("runs/example1")            # no Plant needed: the run knows its plant
    u = agent.predict([1.0, -1.0], [1.0, -1.0])

:class:`ADPAgent` is a facade over the run's stages (:mod:`dhp_torch.pipeline`: source → identify →
train → verify → evaluate → analyze → save), and it is also the CLI's code path: ``python -m
dhp_torch.train`` builds the plant and the delays from its config and calls
:meth:`ADPAgent.from_config` and :meth:`ADPAgent.run`, so that an agent and a CLI run with the same
settings and seed train the same networks and write the same artifacts (networks.pt, model.pt,
training.json, run_config.json, resume.pt, metrics.json, trajectory.csv, states.png; TensorBoard
events when ``logger.enabled``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from dhp_torch.algorithms.base import Controller
from dhp_torch.config import ConfigError, check_run_data, moved_targets
from dhp_torch.config.settings.sizing import DEFAULT as DEFAULT_SIZING
from dhp_torch.core.artifacts import RunLock, read_json
from dhp_torch.core.provenance import stamp
from dhp_torch.core.runtime import configure
from dhp_torch.dynamics.builders import DelaySpec, PlantSpec, linear_plant, make_delay, make_plant
from dhp_torch.dynamics.delays import DelaySchedule, build_delay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.pipeline.evaluate import (
    Evaluation,
    evaluate_env,
    evaluate_trained,
    policy_action,
    policy_inputs,
    require_trained,
    usable,
)
from dhp_torch.pipeline.identify import build_networks, copy_model
from dhp_torch.pipeline.save import (
    RunFolder,
    copy_training,
    held,
    save_training,
    writable,
    write_metrics,
)
from dhp_torch.pipeline.settings import agent_config, compose_settings, run_settings
from dhp_torch.pipeline.source import Source
from dhp_torch.pipeline.train import (
    Trained,
    build_trainer,
    finished_note,
    learn,
    learn_in,
    observers,
    outcome_note,
)
from dhp_torch.pipeline.views import learn_views, run_views
from dhp_torch.plants import DataPlant, Plant, build_plant
from dhp_torch.plants.from_data import from_env
from dhp_torch.runs.checkpoint import NETWORKS_FILE, load_networks
from dhp_torch.runs.resume import RUN_CONFIG, read_record
from dhp_torch.tools import ControllerTools
from dhp_torch.variants.terminal import check_dual_mode, dual_mode

__all__ = [
    "DHP",
    "HDP",
    "ADPAgent",
    "Evaluation",
    "compose_settings",
    "linear_plant",
    "load",
    "make_delay",
    "make_plant",
    "simulate",
]


class ADPAgent(ControllerTools):
    """An iterative ADP controller for a plant with state delay: identify, iterate, evaluate (Algorithm 1).

    The model network x̂(k+1) is identified on samples of the true plant (Section 4.1), then the critic
    and the action network iterate on the frozen model: DHP trains the critic towards eq. (26), HDP
    towards eq. (12), the action towards eq. (28), until ‖critic_{i+1} − critic_i‖ < ε or i_max. The
    agent is a facade over the run's stages (:mod:`dhp_torch.pipeline`).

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
        The keys of the config groups as the CLI takes them (:func:`compose_settings`): ``i_max=10``,
        ``**{"trainer.i_max": 10}`` or ``trainer={"i_max": 10}``; and the top-level ``sizing``
        (``"paper"``: the paper's Algorithm 1 as its tables run it,
        :mod:`~dhp_torch.config.settings.sizing`), ``ensemble``, ``threads``, ``device``,
        ``train_cache``, ``resume``, ``logger`` (``logger={"enabled": True}``: TensorBoard events in
        :meth:`learn`'s run directory). Defaults are ``configs/``'s, the logger off. Every key and
        value is checked before any work with the CLI's checks (a mistake raises :class:`ConfigError`
        naming the key); ``threads``/``device``, when given, are set as the CLI does.

    Attributes
    ----------
    plant, delay, eval_delay
        What it trains and evaluates on (its :class:`~dhp_torch.pipeline.source.Source`).
    algorithm
        The :class:`~dhp_torch.algorithms.adp.ADPAlgorithm` (its ``view``: ``algo.state``).
    model, critic, action
        The networks (``(members, …)`` weights for an ensemble).
    training
        The training record (status, iterations, final change, V_i(x0)) once learned, else ``None``.
    run_settings, cfg
        The :class:`~dhp_torch.pipeline.settings.RunSettings` the stages take; the full configuration.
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
        source = Source.from_specs(plant, delay, eval_delay, settings.get("sizing", DEFAULT_SIZING))
        cfg = agent_config(self.algo_name, type(self).__name__, source, seed, settings)
        if "threads" in settings or "device" in settings:
            configure(cfg.get("threads"), cfg.get("device", "cpu"))
        self._setup(cfg, source)

    @classmethod
    def from_config(
        cls,
        cfg: DictConfig,
        plant: Plant | None = None,
        delay: DelaySchedule | None = None,
        eval_delay: DelaySchedule | None = None,
    ) -> ADPAgent:
        """An agent from a composed ``train`` config (the CLI's): plant and delays built from it unless
        given. Everything a user can get wrong is checked here, before any training."""
        source = Source.from_config(cfg, plant, delay, eval_delay)
        agent = cls.__new__(AGENTS.get(str(cfg.algo.get("_target_", "")).rpartition(".")[2].lower(), cls))
        agent._setup(cfg, source)
        return agent

    @classmethod
    def from_env(cls, env: Any, delay: DelaySpec = 2, *, seed: int = 0, **settings: Any) -> ADPAgent:
        """An agent that learns from random-input data of a Gymnasium env whose observation is x(k), as
        ``plant=from_data`` does (:func:`dhp_torch.plants.from_data.from_env`: ``box``, ``steps``, …)."""
        return from_env(cls, env, delay, seed=seed, **settings)

    def _setup(self, cfg: DictConfig, source: Source) -> None:
        """Settings, algorithm, networks and trainer, built (and so validated) before any work."""
        self.cfg, self.source = cfg, source
        self.plant, self.delay, self.eval_delay = source.plant, source.delay, source.eval_delay
        self.run_settings, self.algorithm = run_settings(cfg, source)
        rs = self.run_settings
        self.seed, self.seeds, self.members, self.view = rs.seed, rs.seeds, rs.members, self.algorithm.view
        self.gens = rs.generators()
        self.networks = build_networks(rs.networks, source.plant, self.algorithm, rs.seeds, rs.checkpoint)
        source.attach(self.networks.model)  # recorded data: its dynamics are the model (or its simulator)
        self.critic, self.action, self.model = self.networks.critic, self.networks.action, self.networks.model
        self.trainer = build_trainer(self.algorithm, source, self.networks, self.gens, rs)
        self.folder, self.out_dir = RunFolder(None, cfg), None
        self._take(Trained(None, None, None))  # training.json's record, its summary, the identification

    def _take(self, trained: Trained) -> None:
        self._told: set[str] = set()  # the warnings of usable() said already
        self._record, self.training, self.view = trained.record, trained.training, self.algorithm.view
        self.identification = trained.identification

    # the stages: identify → train (→ verify, inside the loop) → evaluate → analyze → save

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

        A diverged training does not raise: :attr:`training` says ``status: diverged`` and why. Without
        ``algo.state`` it may train both views and keep one (:mod:`dhp_torch.pipeline.views`)."""
        if self.run_settings.views:
            return learn_views(self, run_dir, resume)
        self._open(run_dir, resume)
        if not self.folder.finished:
            with held(self.out_dir, fresh=self.folder.state is None):  # only now are files written
                self._learn()
        return self

    def _open(self, run_dir: str | Path | None, resume: bool | None) -> None:
        """Everything checked before a training writes a file; a finished resumed run is loaded."""
        if self.training is not None:
            raise RuntimeError("this agent has learned already; build a new one to train again")
        rs, resume = self.run_settings, self.run_settings.resume if resume is None else bool(resume)
        folder = self.folder = RunFolder.open(self.cfg, rs, run_dir, resume, self.algorithm.name)
        self.out_dir = folder.path
        if folder.finished:
            self._take(learn(self.trainer, self.networks, None, folder.path, folder.state))
        _precheck(self, folder)

    def _learn(self) -> None:
        """The training itself, once everything is checked and the run folder is held and marked."""
        rs = self.run_settings
        writer = self.folder.open_writer(rs.logger)
        self.trainer.callbacks = observers(rs.trainer.progress, self.out_dir, writer)
        self._take(learn_in(self.folder, self.trainer, self.networks, rs))
        if note := outcome_note(self.training, self.members, self.out_dir, self.action_fitted(), self.plant):
            print(note, file=sys.stderr)

    def predict(
        self, x: Any, x_del: Any = None, k: int | None = None, tau: Any = None, unverified: bool = False
    ) -> np.ndarray:
        """u(k) = û of eq. (27) for one state or a batch, as a float64 array.

        Parameters
        ----------
        x, x_del, k, tau
            The paper's view (``algo.state=current``): x(k) ``(n,)`` or ``(batch, n)`` with ``x_del`` =
            x(k−τ(k)), or [x(k), x(k−τ(k))] ``(2n,)`` alone (the ``current`` env's observation). The
            window view: z(k) = [x(k), …, x(k−b)] ``(b+1, n)`` newest first or flattened (the ``window``
            env's observation), or a batch; ``action_delayed``: x(k−τ(k)) as ``x_del`` or appended.
            The plant's step k (0 at φ's end): needed by a phase-aware controller (``algo.phase``, the
            default where F(k) has a period); τ(k): by ``algo.action.per_delay``; others ignore them.
        unverified
            Use a controller that never passed the verification (refused without: :func:`usable`).

        Returns
        -------
        numpy.ndarray
            u(k), ``(m,)`` or ``(batch, m)``; an ensemble's is ``(members, …, m)``.
        """
        require_trained(self.training, "predict")
        window, x_del, single = policy_inputs(x, x_del, self.plant.n, self.view, self.members)
        usable(self.training, "predict", unverified, self._told)
        return policy_action(self.controller, self.view.phase, (self.members, single), k, x_del, window, tau)

    def evaluate(
        self, delay: Any = None, out_dir: str | Path | None = None, unverified: bool = False, **options: Any
    ) -> Evaluation:
        """Simulate the closed loop on the true plant from its φ over its horizon; (metrics, trajectory).

        Parameters
        ----------
        delay
            The evaluation delay; default ``eval_delay`` (the training delay unless given). Or a
            Gymnasium env that observes x(k): ``evaluate(env, seed=…, options=…, horizon=…)``, one
            episode per member (:func:`~dhp_torch.pipeline.evaluate.evaluate_env`).
        out_dir
            Also write trajectory.csv, states.png (delay.png where τ(k) varies) and metrics.json there.
        unverified
            Evaluate a controller that never passed the verification (refused without: :func:`usable`).

        Returns
        -------
        Evaluation
            ``metrics``: t_s, e_ss, the cost J of eq. (2), diverged, settled, horizon, the setting and
            the training record (metrics.json of a run); ``trajectory``: the :class:`Trajectory`.
        """
        usable(self.training, "evaluate", unverified, self._told)
        if hasattr(delay, "step") and hasattr(delay, "reset"):  # a Gymnasium env
            on_env = (self.controller, self.plant, self.eval_delay, delay, self.seeds, self.training)
            return evaluate_env(*on_env, out_dir, **options)
        if options:
            raise TypeError(f"{', '.join(options)}: options of evaluate(env), not of the plant's")
        delay = self.eval_delay if delay is None else self.source.evaluation_delay(delay, self.view)
        records = (self.training, self.identification, self.delay.label(), self.folder.cache)
        found = evaluate_trained(
            self.plant, _evaluated(self, delay), delay, self.seeds, *records, self.run_settings.data_metrics
        )
        if out_dir is not None:
            _write(self, out_dir, delay, found)
        return found

    def save(self, path: str | Path) -> Path:
        """Write the run directory the CLI writes (:func:`load` reads it back) and return it: the training's
        files (copied from :meth:`learn`'s run directory) and the evaluation under ``eval_delay``."""
        if self.training is None:
            raise RuntimeError("nothing to save: call learn() first")
        with RunLock(path := writable(Path(path)), key="path"):  # not into a folder another run writes
            if self.out_dir is None:
                ident = None if self.run_settings.checkpoint else self.identification
                save_training(path, self.trainer, self._record, ident, self.plant.name)
                RunFolder(path, self.cfg).record_config()
            elif path.resolve() != self.out_dir.resolve():
                copy_training(self.out_dir, path)
            stamp(self._finish(path), path / "metrics.json")
        return path

    def run(self, out_dir: str | Path) -> dict:
        """The CLI's run: :meth:`learn` in ``out_dir``, evaluate, write metrics.json; returns the metrics."""
        if self.run_settings.views:
            return run_views(self, out_dir)
        self._open(out_dir, None)
        if self.folder.finished:
            print(finished_note(self.out_dir, self.training or {}), file=sys.stderr)
            return read_json(self.out_dir / "metrics.json")
        with held(self.out_dir, fresh=self.folder.state is None):  # through the evaluation
            self._learn()
            return self._finish(self.out_dir)

    def _finish(self, out_dir: Path) -> dict:
        """Evaluate under ``eval_delay`` into ``out_dir``, write metrics.json and TensorBoard; the metrics."""
        metrics, _ = self.evaluate(out_dir=out_dir, unverified=True)  # the run's record: its verdict says it
        self.folder.close(metrics, out_dir)
        return read_json(out_dir / "metrics.json")

    def __repr__(self) -> str:
        status = "not trained" if self.training is None else self.training.get("status")
        where = f"plant={self.plant.name!r}, delay={self.delay.label()!r}, seed={self.seed}"
        return f"{type(self).__name__}({where}, state={self.view.kind!r}, members={self.members}: {status})"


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


def _write(agent: ADPAgent, out_dir: str | Path, delay: DelaySchedule, found: Evaluation) -> None:
    """The files of ``evaluate(out_dir=…)``: metrics.json and trajectory.csv, states.png unless
    ``eval.figures=false``."""
    rs = agent.run_settings
    write_metrics(out_dir, agent.plant, agent.algorithm.name, delay, found, rs.seeds, rs.figures)


def _evaluated(agent: ADPAgent, delay: DelaySchedule) -> Controller:
    """The controller :meth:`ADPAgent.evaluate` plays: the action, or with ``eval.dual_mode`` the dual-mode
    law (:mod:`dhp_torch.variants.terminal`) of the action and the identified model at ``delay``'s τ."""
    dual = agent.run_settings.dual_mode
    if dual is None:
        return agent.controller
    controller = agent.controller
    tau = check_dual_mode(delay, agent.view.phase, controller.reads_delay, "delay", "eval.dual_mode")
    return dual_mode(controller, agent.model, agent.plant, tau, dual)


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
    recorded = moved_targets(read_record(path / RUN_CONFIG, "path"))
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
    _check_sizes(agent, nets, path)
    for name in ("critic", "action"):
        getattr(agent, name).load_state_dict(nets[name].state_dict())
    copy_model(agent.model, nets["model"])
    agent.trainer.bind_clock()  # a phase-aware agent: its members' ω, as its model holds them
    agent._take(Trained.from_record(record))
    agent.out_dir = path
    return agent


def _check_sizes(agent: ADPAgent, nets: dict, path: Path) -> None:
    """networks.pt's networks have the sizes the run's config builds (a tampered or mixed-up folder)."""
    for name in ("critic", "action", "model"):
        built = {k: tuple(v.shape) for k, v in getattr(agent, name).state_dict().items()}
        stored = {k: tuple(v.shape) for k, v in nets[name].state_dict().items()}
        if built != stored:
            k = next((k for k in built if built[k] != stored.get(k)), None) or next(iter(stored))
            shape = lambda t: "×".join(map(str, t)) if t else "missing"  # noqa: E731
            raise ConfigError(
                "path",
                f"{path}: the {name} network of {NETWORKS_FILE} does not fit its {RUN_CONFIG} (plant n="
                f"{agent.plant.n}, m={agent.plant.m}): {k} is {shape(stored.get(k))} there, "
                f"{shape(built.get(k))} as configured",
            )


def _precheck(agent: ADPAgent, folder: RunFolder) -> None:
    """A fresh training that identifies its model from samples of the plant: what the view's columns
    refuse of those samples, before it writes a file (a phase-aware one that learns ω: samples that
    show no period, :func:`~dhp_torch.models.identification.check_period`)."""
    rs = agent.run_settings
    sampled = not isinstance(agent.plant, DataPlant)  # recorded data carry no step k (refused later)
    clocked = (rs.data_metrics.get("uncertainty_sized") or {}).get("phase")  # sized: checked already
    if not rs.checkpoint and sampled and folder.state is None and not folder.finished and not clocked:
        omega = agent.trainer.algo.omega
        agent.view.columns.precheck(agent.plant, agent.trainer.gens, rs.identification, omega)
