"""The run's settings, built once from the composed ``train`` config at the edge, and their checks.

A Hydra config (or an agent's keyword settings, :func:`compose_settings`) becomes one
:class:`RunSettings`: the identification's, the trainer's and the verification's settings (the classes
of :mod:`dhp_torch.config.settings`, where each key's default, meaning and check sit), the members'
seeds, the networks' specifications as plain mappings, and the run-folder switches. The stages below it
take these, never the config. Everything a user can get wrong is checked here, before any work, naming
its key (:class:`ConfigError`).
"""

from __future__ import annotations

import difflib
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

import dhp_torch.variants  # noqa: F401  (registers the research members before a config is read)
from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.config import SEED_MAX, ConfigError, affordable, instantiate_checked, integer, random_seed
from dhp_torch.config.schema import research_keys
from dhp_torch.config.settings.model import IdentificationSettings
from dhp_torch.config.settings.sizing import DEFAULT, PAPER_I_MAX, SIZED_PATIENCE, sizes_config
from dhp_torch.config.settings.trainer import TrainerSettings
from dhp_torch.config.settings.verify import VerifySettings
from dhp_torch.config.values import boolean
from dhp_torch.dynamics.builders import config_file, delay_config, plant_config
from dhp_torch.dynamics.operating_box import fitted, sampled_period
from dhp_torch.dynamics.spread import SIZED_PHASE, sized_relaxation, sized_uncertainty
from dhp_torch.dynamics.state import check_window
from dhp_torch.models.delay_estimate import prepare_recorded
from dhp_torch.models.identification import check_period
from dhp_torch.models.parts import LINEAR_PARTS, parts_name
from dhp_torch.pipeline.source import Source
from dhp_torch.pipeline.view_choice import trains, with_view
from dhp_torch.plants import Plant
from dhp_torch.variants.terminal import DualModeSettings, check_dual_mode

log = logging.getLogger(__name__)

GROUPS = ("algo", "model", "trainer", "verify")
"""The config groups whose keys an agent takes as settings (``trainer.*``, ``model.*``, ``algo.*``)."""
TOP_LEVEL = ("sizing", "ensemble", "threads", "device", "train_cache", "resume", "logger")
"""Top-level keys of ``configs/train.yaml`` an agent takes as settings (seed is an argument)."""
EVAL_KEYS = ("dual_mode", "figures")
"""The ``eval.*`` keys an agent takes as settings (its evaluation delay is an argument)."""
MIN_TRAIN_SAMPLES = 10
"""The fewest identification samples the model network is fitted on (model.samples' own minimum)."""
K_MAX = 2**53
"""The largest ``model.k_max``: every step k below it is exact in float64, where F(k) = cos k is computed."""


@dataclass(frozen=True)
class NetworkSpecs:
    """The ``_target_`` mappings the networks are built from (plain dicts, resolved): ``algo.critic``,
    ``algo.action`` and ``model.net``."""

    critic: dict
    action: dict
    model: dict | None


@dataclass
class RunSettings:
    """Everything a run's stages take from the config, checked (:func:`run_settings`).

    Attributes
    ----------
    seed, seeds, members
        The run's seed; member j of an ensemble of ``members`` is the run of seed ``seeds[j] = seed + j``.
    identification, trainer, verify
        The settings of the identification (``model.*``), the iteration (``trainer.*``) and the
        verification (``verify.*``).
    checkpoint
        ``model.checkpoint``: a model.pt to load instead of identifying, or ``None``.
    networks
        The networks' specifications.
    train_cache, resume, logger
        The content-keyed cache folder (or ``None``), ``resume``, and whether TensorBoard is on.
    data_model, data_metrics
        What a run on recorded data adds to its identification record and to its metrics.
    dual_mode
        ``eval.dual_mode``: evaluate the dual-mode law of :mod:`dhp_torch.variants.terminal` instead of the
        action alone (``None``: the action alone).
    start
        ``algo.start``: where the iteration starts, V_0 = 0 (``zero``) or the identified model's LQR
        (``lqr``; :mod:`dhp_torch.training.warm_start`).
    figures
        ``eval.figures``: the evaluation draws states.png (and delay.png); ``False``: its trajectory.csv
        and metrics.json only (a sweep of many runs need not render one figure per run).
    views
        ``both``: the run trains the paper's view and the window and keeps one (``algo.state: null``
        under a delay that changes or a constant τ ≥ 3); ``fallback``: the window only where the
        paper's view does not converge (a constant τ ≤ 2); ``None``: one view
        (:mod:`dhp_torch.pipeline.views`).
    """

    seed: int
    seeds: list[int]
    members: int
    identification: IdentificationSettings
    trainer: TrainerSettings
    verify: VerifySettings
    checkpoint: str | None
    networks: NetworkSpecs
    train_cache: str | None = None
    resume: bool = False
    logger: bool = False
    dual_mode: DualModeSettings | None = None
    start: str = "zero"
    figures: bool = True
    views: str | None = None
    data_model: dict = field(default_factory=dict)
    """Recorded data: what the identification record gains (the delay estimate's scores)."""
    data_metrics: dict = field(default_factory=dict)
    """Recorded data: what metrics.json gains (``evaluated_on``, ``data``, ``delay_estimate``,
    ``plant_info``)."""

    def generators(self) -> list[torch.Generator]:
        """One seeded stream per member, for every random draw of its identification and training."""
        return member_generators(self.seeds)


def member_generators(seeds: list[int]) -> list[torch.Generator]:
    """One seeded stream per member seed (:meth:`RunSettings.generators`; the period check of
    :func:`with_period` draws from copies of the same streams before the settings exist)."""
    return [torch.Generator().manual_seed(s) for s in seeds]


def run_settings(cfg: DictConfig, source: Source) -> tuple[RunSettings, ADPAlgorithm]:
    """The :class:`RunSettings` and the algorithm of a composed ``train`` config, in the order a run
    checks them (the first mistake is the one reported). Seeds torch's global stream with ``seed``."""
    plant = source.plant
    seed = random_seed(cfg.seed, "seed")
    torch.manual_seed(seed)
    # recorded data (plant=from_data, from_env): τ estimated if asked, the transitions made and checked
    data_model, data_metrics = prepare_recorded(cfg, plant, source.delay, seed, source.eval_delay)
    if data_metrics:  # the plant as its data made it (naming the file), kept for a resume without it
        data_metrics["plant_info"] = plant.info()
    if getattr(plant, "box_record", None) and "operating_box" not in data_metrics:
        data_metrics["operating_box"] = plant.box_record  # a plant of equations' sized box
    source.prepare()
    E = integer(cfg.get("ensemble", 1), "ensemble", minimum=1)
    identification = IdentificationSettings.from_config(_plain(cfg.model))
    checkpoint = identification.checkpoint
    _check_budget_of_members(identification, plant, E)
    if seed + E - 1 > SEED_MAX:
        raise ConfigError(
            "seed", f"must be ≤ {SEED_MAX - E + 1} with ensemble={E} (member j has seed + j ≤ {SEED_MAX})"
        )
    seeds = [seed + j for j in range(E)]  # seed … seed + E − 1
    algo_cfg = {k: v for k, v in cfg.algo.items() if k not in ("critic", "action", "start")}
    raw = (cfg.get("eval") or {}).get("dual_mode")
    raw = OmegaConf.to_container(raw, resolve=True) if isinstance(raw, DictConfig) else raw
    dual = DualModeSettings.from_config(raw, "eval.dual_mode")
    per_delay = bool((cfg.algo.get("action") or {}).get("per_delay"))
    reads_delay = LINEAR_PARTS.get(parts_name(per_delay)).reads_delay  # the action reads τ(k)
    if algo_cfg.get("phase", 0) is None:  # algo.phase: null is not given: sized below, else 0
        del algo_cfg["phase"]
    view_sized = "state" in algo_cfg and algo_cfg["state"] is None  # algo.state: null, sized below
    if view_sized:
        algo_cfg["state"] = "current"  # the planning's checks in the paper's view; the view comes after
    sized = "uncertainty" in algo_cfg and algo_cfg["uncertainty"] is None  # not given: from the data
    planned = (
        sized_planning(sizes_config(cfg) and not checkpoint, plant, source.delay.bound) if sized else None
    )
    algorithm = None
    if planned is not None and planned["mode"] != "none":
        try:  # a run whose other settings cannot plan with the spread (algo.phase, a look-ahead costate)
            algorithm = instantiate_checked(
                OmegaConf.create({**algo_cfg, "uncertainty": planned["mode"]}),
                "algo",
                plant=plant,
                delay=source.delay,
            )
        except ConfigError as exc:
            planned = {**planned, "mode": "none", "why": str(exc)}
    if planned is not None and planned["mode"] == "ensemble" and "phase" not in algo_cfg:
        members = member_generators(seeds)
        start, dual_mode = cfg.algo.get("start", "zero"), (dual, reads_delay)
        plan = (planned, plant, algo_cfg, source, start, dual_mode, members, identification)
        planned, clocked = with_period(*plan)
        if clocked is not None:
            algorithm, algo_cfg["phase"] = clocked, planned["phase"]
            OmegaConf.update(cfg, "algo.phase", planned["phase"], force_add=True)  # the phase it ran
    if planned is not None:
        algo_cfg["uncertainty"] = planned["mode"]
        OmegaConf.update(cfg, "algo.uncertainty", planned["mode"])  # the run's config: the mode it ran
        data_metrics["uncertainty_sized"] = planned
    views = None  # algo.state: null: both views, or the window where the paper's fails (with_view)
    if view_sized:
        clocked = planned is not None and planned.get("phase") is not None
        window, views = with_view(
            sizes_config(cfg), algo_cfg, source, clocked, cfg.trainer.get("i_max") is None
        )
        if window is not None:
            algorithm, algo_cfg["state"] = window, "window"
            trains(cfg, "window")  # the view it ran (a null one ran the paper's)
        data_metrics["state_sized"] = {"state": views or algo_cfg["state"], "clocked": clocked}
    if algorithm is None:
        algorithm = instantiate_checked(OmegaConf.create(algo_cfg), "algo", plant=plant, delay=source.delay)
    check_window(algorithm.view, source.eval_delay, "eval.delay")
    if dual is not None:
        check_dual_mode(source.eval_delay, algorithm.view.phase, reads_delay, "eval.delay", "eval.dual_mode")
    figures = eval_figures(cfg)
    trainer = TrainerSettings.from_config(cfg.trainer)
    if trainer.relaxation is None:  # sized with the planning mode; a β ≠ 1 is recorded as it ran
        trainer = replace(trainer, relaxation=sized_relaxation(planned))
        if trainer.relaxation != 1:  # (β = 1 is what a null resolves to again: the mode is recorded)
            OmegaConf.update(cfg, "trainer.relaxation", trainer.relaxation, force_add=True)
    if trainer.patience is None:  # sized with the run (from ``sizing``, so a resume sizes it alike)
        trainer = replace(trainer, patience=SIZED_PATIENCE if sizes_config(cfg) else 1)
    if trainer.i_max is None and not sizes_config(cfg):
        trainer = replace(trainer, i_max=PAPER_I_MAX)  # the paper's budget, not sized
    verify = VerifySettings.from_config(cfg.get("verify"))
    networks = NetworkSpecs(*(_plain(net) for net in (cfg.algo.critic, cfg.algo.action, cfg.model.net)))
    _check_sizes(networks, checkpoint, trainer, identification, plant, algorithm, E)
    settings = RunSettings(
        seed=seed,
        seeds=seeds,
        members=E,
        identification=identification,
        trainer=trainer,
        verify=verify,
        checkpoint=checkpoint,
        networks=networks,
        train_cache=cfg.get("train_cache"),
        resume=bool(cfg.get("resume")),
        logger=bool(cfg.logger.get("enabled")),
        data_model=data_model,
        data_metrics=data_metrics,
        dual_mode=dual,
        start=str(cfg.algo.get("start", "zero")),
        figures=figures,
        views=views,
    )
    return settings, algorithm


def sized_planning(sizes: bool, plant: Plant, b: int) -> dict:
    """``algo.uncertainty: null``: the mode sized from the spread of the plant's sizing transitions
    (:func:`~dhp_torch.dynamics.spread.sized_uncertainty`); ``sizes`` is False under ``sizing=paper`` or
    with a ``model.checkpoint``: ``none``, Algorithm 1's certainty equivalence (the checkpoint's nominal)."""
    record = fitted(plant, b)
    return sized_uncertainty(None if record is None else record.get("spread"), sizes)


PERIOD_CLOCK = (
    "%s: F(k) in the samples has a period (ω = %.4f; the clock explains %.0f %% of the phase-blind "
    "residual): the controller reads the clock of k (algo.phase=%d, certainty equivalence) instead of "
    "planning with the spread, and needs k at run time (predict(…, k=k)); algo.phase=0 plans with the "
    "spread"
)
PERIOD_KEPT = "%s: F(k) in the samples has a period (ω = %.4f), but %s: planning with the spread"


def with_period(
    planned: dict,
    plant: Plant,
    algo_cfg: dict,
    source: Source,
    start: str,
    dual_mode: tuple[DualModeSettings | None, bool],
    generators: list[torch.Generator],
    identification: IdentificationSettings,
) -> tuple[dict, ADPAlgorithm | None]:
    """A plan with the spread, and whether F(k) of the plant's samples has a period
    (:func:`~dhp_torch.dynamics.operating_box.sampled_period`, recorded as ``period``). Where it has
    one, and every member's identification samples show it too (:func:`check_period`, the check a
    phase-aware run makes before it writes a file, so that the default never refuses), the plan
    becomes the clock (:data:`~dhp_torch.dynamics.spread.SIZED_PHASE`, certainty equivalence; the
    plan's ``phase``), with its algorithm, and one line says so. A run whose other settings cannot
    read the clock (an LQR start, a look-ahead costate, ``eval.dual_mode``) or whose members' samples
    show no period keeps the spread and says why (``phase_why``). A recording, whose transitions carry
    no step k, is left as it is."""
    if getattr(plant, "recording", None) is not None:
        return planned, None
    period = sampled_period(plant)
    if period is None:
        return planned, None
    planned = {**planned, "period": period}
    if not period["identifiable"]:
        return planned, None
    try:
        if start != "zero":
            raise ConfigError("algo.start", f"{start} is not a start of a phase-aware run")
        if dual_mode[0] is not None:  # the local law's model reads no clock
            check_dual_mode(source.eval_delay, SIZED_PHASE, dual_mode[1], "eval.delay", "eval.dual_mode")
        clocked = {**algo_cfg, "uncertainty": "none", "phase": SIZED_PHASE}
        algorithm = instantiate_checked(OmegaConf.create(clocked), "algo", plant=plant, delay=source.delay)
        if algorithm.omega is None:  # learnt from each member's samples
            check_period(plant, generators, identification)
    except ConfigError as exc:
        log.info(PERIOD_KEPT, plant.name, period["omega"], exc)
        return {**planned, "phase_why": str(exc)}, None
    log.info(PERIOD_CLOCK, plant.name, period["omega"], 100 * period["fit_gain"], SIZED_PHASE)
    return {**planned, "mode": "none", "phase": SIZED_PHASE, "spread_mode": "ensemble"}, algorithm


def eval_figures(cfg: DictConfig) -> bool:
    """``eval.figures`` of a ``train`` config, checked: whether the evaluation draws its figures."""
    return boolean((cfg.get("eval") or {}).get("figures", RunSettings.figures), "eval.figures")


def agent_config(algo: str, owner: str, source: Source, seed: Any, settings: dict) -> DictConfig:
    """The ``train`` config of an agent (:class:`~dhp_torch.api.ADPAgent`): :func:`compose_settings`
    with the seed, and the plant and delays of ``source`` recorded as their configs."""
    cfg = compose_settings(algo, settings, owner)
    cfg.seed = random_seed(seed, "seed")  # an int: numpy's np.int64(3) is one too
    cfg.plant = plant_config(source.plant) or {"name": source.plant.name, "info": source.plant.info()}
    cfg.delay = delay_config(source.delay)
    if source.eval_delay is not source.delay:
        given = {k: v for k, v in (cfg.get("eval") or {}).items() if k in EVAL_KEYS}
        cfg.eval = {"delay": delay_config(source.eval_delay), **given}
    if plant_config(source.plant) is None and cfg.get("train_cache"):
        raise ConfigError(
            "train_cache", "needs a plant built from a config (make_plant, linear_plant) to key entries"
        )
    return cfg


def check_run_dir(settings: RunSettings, run_dir: Path | None, resume: bool) -> None:
    """What needs a run directory has one: ``resume``, ``train_cache``, ``logger.enabled``."""
    if resume and run_dir is None:
        raise ConfigError("resume", "needs the run directory: agent.learn(run_dir, resume=True)")
    if run_dir is None and settings.train_cache:
        raise ConfigError("train_cache", "needs a run directory to restore into: agent.learn(run_dir)")
    if run_dir is None and settings.logger:
        raise ConfigError("logger.enabled", "TensorBoard needs a run directory: agent.learn(run_dir)")


def _plain(section: Any) -> dict | None:
    """A config section as a plain mapping, resolved (the networks' builders never see the config)."""
    if isinstance(section, DictConfig):
        return OmegaConf.to_container(section, resolve=True)
    return None if section is None else dict(section)


def compose_settings(algo: str, settings: dict, owner: str = "ADPAgent") -> DictConfig:
    """The ``train`` config of an agent: ``configs/`` defaults of the groups, the settings merged in.

    A key of a group (``i_max``) goes into that group (every group key is unique across algo, model,
    trainer); a dotted key (``trainer.i_max``) or a group's mapping (``trainer={…}``) as written; an
    unknown key is a :class:`ConfigError` naming it, with the nearest settings.
    """
    cfg = OmegaConf.create(
        {
            "seed": 0,
            "sizing": DEFAULT,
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
    # the research keys the shipped YAML leaves out (algo.phase, model.k_max, verify.u_margin, …)
    owners.update({p.partition(".")[2]: p.partition(".")[0] for p in research_keys() if p.count(".") == 1})
    for name in EVAL_KEYS:  # the evaluation's, given as "eval.dual_mode", "eval.figures"
        owners.pop(name, None)
    for key, value in settings.items():
        value = str(value) if isinstance(value, Path) else value
        if isinstance(value, dict | DictConfig) and key in (*GROUPS, "logger"):
            for sub, v in value.items():
                OmegaConf.update(cfg, f"{key}.{sub}", v, merge=True, force_add=True)
        elif key in TOP_LEVEL:
            cfg[key] = value
        elif key in (f"eval.{name}" for name in EVAL_KEYS):  # the evaluation delay is eval_delay
            OmegaConf.update(cfg, key, value, force_add=True)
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
                f"algo.* (e.g. i_max, samples, state), {', '.join(f'eval.{k}' for k in EVAL_KEYS)} and "
                f"{', '.join(TOP_LEVEL)}",
            )
    return cfg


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
    networks: NetworkSpecs,
    checkpoint: str | None,
    s: TrainerSettings,
    ident: IdentificationSettings,
    plant: Plant,
    algorithm: ADPAlgorithm,
    E: int,
) -> None:
    """Every size a run allocates by, checked before any work (a size of 1e30 is one line, not a hang).

    A rollout longer than the states an iteration keeps is cut (:mod:`dhp_torch.dynamics.sampling`), so
    ``trainer.rollout_steps`` ≤ ``trainer.states``. A network's fit builds, per member, a Gauss–Newton
    matrix of P² numbers for its P weights (:mod:`dhp_torch.models.lm`) and Jacobian rows of P numbers for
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
    nets: list[tuple[str, Mapping, int, int, int, int]] = [
        ("algo.critic", networks.critic, view.critic_in, algorithm.critic_dim, E, rows),
        ("algo.action", networks.action, view.action_in, m, E, rows),
    ]
    if not checkpoint:
        gn_rows = min(ident.gn_samples, ident.samples)
        nets.append(("model.net", networks.model, 2 * n + m, n, E * K, gn_rows))
    for key, net, i, o, members, gn_rows in nets:
        h = net.get("hidden", 8)
        if isinstance(h, bool) or not isinstance(h, int | float) or h < 1 or h != int(h):
            continue  # the network's own check names it
        h = int(h)
        P = h * (i + 1) + h * o + o
        need = members * (P * P + gn_rows * P)
        what = f"the fit of a {i}-{h}-{o} network ({P} weights, a {P}×{P} Gauss–Newton matrix) × {members}"
        affordable(need, f"{key}.hidden", what)
