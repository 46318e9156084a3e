"""Job folders of a run or multirun directory, each read into one :class:`Job`.

A job folder holds a ``.hydra/`` folder, ``error.json`` (refused for a bad config), a ``metrics.json``
that names its setting (a plant or a controller: a stray ``{"cost": 1}`` is no job), or a
``training.json`` beside ``run_config.json`` (a run directory of the Python API). Its setting
(controller, plant, evaluation delay, ρ, seed, training delay, overrides) comes from its metrics.json,
else from ``.hydra/config.yaml`` and ``.hydra/overrides.yaml``.

A job is *incomplete* (:data:`INCOMPLETE`) when its training has not finished: training.json exists
but metrics.json does not, metrics.json is older than training.json (a training resumed or rerun after
the evaluation: the metrics are of an older network), or a member's training status is ``running`` or
``interrupted`` (:data:`UNFINISHED`). Such a member has no result: it is never a success.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf

from dhp_torch.config import ERROR_FILE
from dhp_torch.core.artifacts import VIEWS_DIR, read_json
from dhp_torch.core.labels import sized_uncertainty
from dhp_torch.models.parts import LINEAR_PARTS, parts_name

UNKNOWN = "unknown"
INVALID = "invalid config"
INCOMPLETE = "incomplete"
UNFINISHED = ("running", "interrupted")
"""Training statuses (trainer.py) of a member whose training has not finished."""
TRAINING_FILE = "training.json"
RUN_CONFIG = "run_config.json"
SIZED_KEYS = ("uncertainty", "phase")
"""The ``algo`` keys a training sizes from its data when not given (null in ``.hydra/config.yaml``):
the report reads them from the run's run_config.json, which records what ran."""
CONTROLLER_OF_CLASS = {
    "DHP": "dhp", "HDP": "hdp", "GuaranteedCost": "guaranteed_cost", "OutputFeedback": "output_feedback",
    "AugmentedLQR": "lqr", "ZeroController": "zero", "StochasticLQR": "stochastic_lqr",
    "Clairvoyant": "clairvoyant",
}  # fmt: skip


@dataclass
class Job:
    """One job directory; ``metrics`` is None for a job that crashed or was refused (``error``)."""

    path: Path
    controller: str
    delay: str
    plant: str | None = None
    rho: float | None = None
    seed: int | None = None
    metrics: dict | None = None
    overrides: dict[str, str] | None = None  # None: no readable .hydra/overrides.yaml
    train_delay: str | None = None
    error: dict | None = None  # error.json of a job refused for a bad config
    row: str = UNKNOWN
    members: list[dict] = field(default_factory=list)
    incomplete: str | None = None  # why the job's training has not finished, else None
    stale: bool = False  # metrics.json missing or older than training.json: no member has a result
    training: list[list[dict]] = field(default_factory=list)  # per source: [{seed, status}] per member
    plant_config: str = ""  # short hash of the resolved plant config ("" when unknown)
    eval_delay_config: str = ""  # short hash of the resolved evaluation delay config
    uncertainty: str | None = None  # algo.uncertainty of a trained controller
    state: str | None = None  # algo.state (the critic view: current, window) of a trained controller
    distribution: str | None = None  # the law of F a controller assumes (algo/controller.distribution)
    ensemble: int = 1  # members the job was to train (the runs of a crashed ensemble job)
    phase: int = 0  # algo.phase of a trained controller (≥ 1: it reads the step k's clock)
    scheduled: bool = False  # algo.action.per_delay of a trained controller: it reads τ(k) at run time

    @property
    def status(self) -> str:
        if self.incomplete is not None:
            return INCOMPLETE
        return "ok" if self.metrics is not None else INVALID if self.error is not None else "failed"

    def runs(self) -> list[dict]:
        """One record per run: the job itself, or each member of a seed ensemble.

        Besides :func:`_outcome`'s fields: ``training`` (the member's training status, "" if none),
        ``incomplete`` (its training has not finished), ``success`` (settled on the true plant, hence
        did not diverge, and not incomplete) and ``J_all`` (J of a success, +∞ for any other run).
        """
        if self.metrics is None or self.stale:  # one run per member it was to train, none with a result
            listed = next((t for t in self.training if t), None)
            seeds = (
                [t.get("seed") for t in listed]
                if listed
                else [None if self.seed is None else self.seed + j for j in range(self.ensemble)]
            )
            return [self._run(i, _int(s, self.seed), None) for i, s in enumerate(seeds)]
        if self.members:
            return [self._run(i, _int(m.get("seed"), self.seed), m) for i, m in enumerate(self.members)]
        return [self._run(0, self.seed, self.metrics)]

    def _run(self, i: int, seed: int | None, m: dict | None) -> dict:
        training = self.training_status(i, seed)
        unfinished = self.status == INCOMPLETE and (self.stale or training in UNFINISHED)
        outcome = _outcome(None if unfinished else m)
        success = outcome["settled"]  # an unfinished member has no outcome, so never settled
        J_all = outcome["J"] if success and math.isfinite(outcome["J"]) else math.inf
        return {
            "seed": seed,
            **outcome,
            "training": training or "",
            "incomplete": unfinished,
            "success": success,
            "J_all": J_all,
        }

    def training_status(self, i: int, seed: int | None) -> str | None:
        """Member i's training status (matched by seed where the records have seeds), the unfinished
        one if training.json and metrics.json disagree; None for a controller that is not trained."""
        found = []
        for records in self.training:
            by_seed = [r for r in records if seed is not None and _int(r.get("seed")) == seed]
            record = by_seed[0] if by_seed else records[i] if i < len(records) else None
            if record is not None and isinstance(record.get("status"), str):
                found.append(record["status"])
        return next((s for s in found if s in UNFINISHED), found[0] if found else None)


def _num(v: object) -> float | None:
    try:
        v = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _int(v: object, default: int | None = None) -> int | None:
    v = _num(v)
    return default if v is None else int(v)


def _outcome(m: dict | None) -> dict:
    """settled, t_s (settled runs), e_ss and J (non-diverged runs) of one run's metrics; NaN = none."""
    diverged = m is None or bool(m.get("diverged"))
    t_s = None if diverged else _num(m.get("settling_time"))
    settled = t_s is not None and bool(m.get("settled", True))
    value = {k: None if diverged else _num(m.get(k)) for k in ("steady_state_error_pct", "cost")}
    nan = float("nan")
    info = m.get("controller_info") if m is not None and isinstance(m.get("controller_info"), dict) else {}
    fixed = _num(info.get("fixed_cost"))  # a clairvoyant run's c (dhp_torch.core.metrics.fixed_cost)
    return {
        "settled": settled,
        "t_s": t_s if settled else nan,
        "e_ss": nan if value["steady_state_error_pct"] is None else value["steady_state_error_pct"],
        "J": nan if value["cost"] is None else value["cost"],
        "fixed_cost": nan if fixed is None else fixed,
    }


def find_jobs(root: Path, exclude: Path | None = None) -> list[Path]:
    """Job directories under ``root`` (itself included): with ``.hydra/``, error.json, a metrics.json
    that names a plant or a controller, or training.json beside run_config.json; a view's own folder
    inside a run that trained both views is part of that run (:func:`_a_view_of`)."""
    found = {p.parent for name in (ERROR_FILE, ".hydra") for p in root.rglob(name)}
    found |= {p.parent for p in root.rglob("metrics.json") if _names_a_setting(p)}
    found |= {p.parent for p in root.rglob(TRAINING_FILE) if (p.parent / RUN_CONFIG).is_file()}
    found = {p for p in found if not _a_view_of(p)}
    skip = exclude.resolve() if exclude is not None else None
    return sorted(
        p for p in found if skip is None or not (p.resolve() == skip or skip in p.resolve().parents)
    )


def _a_view_of(path: Path) -> bool:
    """Whether ``path`` is one view's run folder inside a run that trained both (``views/<view>``): that
    run is the job, not each of its views."""
    return path.parent.name == VIEWS_DIR and (path.parent.parent / RUN_CONFIG).is_file()


def _names_a_setting(path: Path) -> bool:
    """Whether a metrics.json is a job's: a damaged one counts (its folder's .hydra/ says which job)."""
    m = _read_dict(path)
    return m is None or any(m.get(k) for k in ("controller", "plant", "plant_info"))


def load_job(path: Path) -> Job:
    """Read a job's metrics.json (or error.json); the setting of a job without one is from ``.hydra/``."""
    m = _read_dict(path / "metrics.json")
    hydra = _setting_from_hydra(path)
    training_json = _read_dict(path / TRAINING_FILE)
    incomplete, stale = _incomplete(path, training_json, m)
    training = [_training_records(training_json), _training_records((m or {}).get("training"))]
    if m is None:
        error = _read_dict(path / ERROR_FILE)
        if error is None and (path / ERROR_FILE).exists():
            error = {"message": f"unreadable {ERROR_FILE}"}
        return Job(path, **hydra, error=error, incomplete=incomplete, stale=stale, training=training)
    info = m.get("plant_info") if isinstance(m.get("plant_info"), dict) else {}
    members = m.get("members") if isinstance(m.get("members"), list) else []
    name = m.get("controller")
    controller_info = m.get("controller_info") if isinstance(m.get("controller_info"), dict) else {}
    return Job(
        path,
        controller=str(CONTROLLER_OF_CLASS.get(name, name) or hydra["controller"]),
        delay=m.get("delay") or hydra["delay"],
        plant=m.get("plant") or info.get("name") or hydra["plant"],
        rho=_num(info.get("rho")) if "rho" in info else hydra["rho"],
        seed=_int(m.get("seed"), hydra["seed"]),
        metrics=m,
        overrides=hydra["overrides"],
        train_delay=m.get("train_delay") if "train_delay" in m else hydra["train_delay"],
        members=[x for x in members if isinstance(x, dict)],
        incomplete=incomplete,
        stale=stale,
        training=training,
        plant_config=hydra["plant_config"],
        eval_delay_config=hydra["eval_delay_config"],
        uncertainty=hydra["uncertainty"] or sized_uncertainty(m),  # algo.uncertainty: null, as sized
        state=_state_of(m.get("training")) or hydra["state"],
        distribution=hydra["distribution"] or controller_info.get("distribution"),
        ensemble=hydra["ensemble"],
        phase=hydra["phase"],
        scheduled=hydra["scheduled"],
    )


def _incomplete(path: Path, training: dict | None, metrics: dict | None) -> tuple[str | None, bool]:
    """(why the job's training has not finished or None, whether metrics.json is stale or missing)."""
    if not (path / TRAINING_FILE).is_file():
        return None, False
    if not (path / "metrics.json").exists():
        return f"{TRAINING_FILE} but no metrics.json: still running, or killed", True
    sources = [_training_records(training), _training_records((metrics or {}).get("training"))]
    older = (path / "metrics.json").stat().st_mtime_ns < (path / TRAINING_FILE).stat().st_mtime_ns
    if older and (not sources[1] or _facts(sources[0]) != _facts(sources[1])):
        # metrics.json's own copy of the training record, where it has one, decides: a folder copied
        # without its timestamps (cp -r) stays complete; a training resumed after the evaluation does not
        return f"metrics.json is older than {TRAINING_FILE}: the evaluation is of an earlier training", True
    statuses = sorted({r.get("status") for records in sources for r in records} & set(UNFINISHED))
    if statuses:
        return f"training {' and '.join(statuses)}", False
    return None, False


def _facts(records: list[dict]) -> list[tuple]:
    """What identifies a training's state per member: seed, status and iterations run."""
    return [tuple(r.get(k) for k in ("seed", "status", "iterations")) for r in records]


def _training_records(training: object) -> list[dict]:
    """[{seed, status, …}] per member of a training record (training.json or metrics.json's)."""
    if not isinstance(training, dict):
        return []
    members = training.get("members")
    if isinstance(members, list) and members:
        return [m for m in members if isinstance(m, dict)]
    return [training] if "status" in training else []


def _read_dict(path: Path) -> dict | None:
    try:
        data = read_json(path)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _load_yaml(path: Path) -> object:
    try:
        return OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    except Exception:  # a missing or broken file: recover what we can elsewhere
        return None


def _setting_from_hydra(job: Path) -> dict:
    """controller, delay, plant, rho, seed, training delay and overrides from ``.hydra/``."""
    cfg = _load_yaml(job / ".hydra" / "config.yaml")
    cfg = cfg if isinstance(cfg, dict) else {}
    listed = _load_yaml(job / ".hydra" / "overrides.yaml")
    overrides = _parse_overrides(listed) if isinstance(listed, list) else None
    given = overrides or {}
    plant = cfg.get("plant") if isinstance(cfg.get("plant"), dict) else {}
    eval_cfg = cfg.get("eval") if isinstance(cfg.get("eval"), dict) else {}
    dt = _num(plant.get("dt"))
    delay = eval_cfg.get("delay") or cfg.get("delay")
    law = cfg.get("algo") if isinstance(cfg.get("algo"), dict) else cfg.get("controller")
    law = law if isinstance(law, dict) else {}
    ran = (_read_dict(job / RUN_CONFIG) or {}).get("algo")  # what a training ran: its sized modes
    if _trains(law) and isinstance(ran, dict):  # (algo.uncertainty, algo.phase: null in .hydra)
        law = {**law, **{k: ran[k] for k in SIZED_KEYS if ran.get(k) is not None}}
    distribution = given.get("algo.distribution", given.get("controller.distribution"))
    resolved = _resolved(job / ".hydra" / "config.yaml", ("plant", "eval.delay", "delay"))
    if not resolved.get("plant"):  # a run directory of the Python API
        recorded = _read_dict(job / RUN_CONFIG) or {}
        resolved = {k: recorded.get(k) for k in ("plant", "delay")}
    return {
        "controller": _controller_of(cfg.get("algo") or cfg.get("controller"))
        or given.get("algo")
        or given.get("controller")
        or UNKNOWN,
        "delay": _delay_label(delay, dt) or UNKNOWN,
        "plant": plant.get("name") or given.get("plant"),
        "rho": _num(plant.get("rho", given.get("plant.rho"))),
        "seed": _int(cfg.get("seed", given.get("seed"))),
        "overrides": overrides,
        "train_delay": _delay_label(cfg.get("delay"), dt) if _trains(cfg.get("algo")) else None,
        "plant_config": _short_hash(resolved.get("plant")),
        "eval_delay_config": _short_hash(resolved.get("eval.delay") or resolved.get("delay")),
        "uncertainty": law.get("uncertainty", given.get("algo.uncertainty")) if _trains(law) else None,
        "state": law.get("state", given.get("algo.state")) if _trains(law) else None,
        "distribution": law.get("distribution", distribution),
        "ensemble": max(_int(cfg.get("ensemble"), 1) or 1, 1) if _trains(cfg.get("algo")) else 1,
        "phase": (_int(law.get("phase", given.get("algo.phase"))) or 0) if _trains(law) else 0,
        "scheduled": _trains(law) and _scheduled(law, given),
    }


def _scheduled(law: dict, given: dict) -> bool:
    """Whether a trained controller's action reads τ(k) at run time, as the member of
    :data:`~dhp_torch.models.parts.LINEAR_PARTS` its ``algo.action.per_delay`` names says."""
    action = law.get("action")
    value = action.get("per_delay") if isinstance(action, dict) else None
    value = given.get("algo.action.per_delay") if value is None else value
    return LINEAR_PARTS.get(parts_name(value is True or str(value).lower() == "true")).reads_delay


def _state_of(training: object) -> str | None:
    """The critic view (``state.kind``: current, window) a training record names, else None."""
    state = training.get("state") if isinstance(training, dict) else None
    kind = state.get("kind") if isinstance(state, dict) else None
    return kind if isinstance(kind, str) else None


def _resolved(path: Path, keys: tuple[str, ...]) -> dict:
    """{key: the resolved subtree at ``key``} of a Hydra config.yaml, unresolved where it cannot be
    (an interpolation such as ``${hydra:…}`` needs Hydra's resolvers); {} for a missing file."""
    try:
        cfg = OmegaConf.load(path)
    except Exception:  # missing or broken: the hashes stay unknown
        return {}
    out = {}
    for key in keys:
        node = OmegaConf.select(cfg, key, default=None, throw_on_resolution_failure=False)
        if not OmegaConf.is_config(node):
            out[key] = node
            continue
        try:
            out[key] = OmegaConf.to_container(node, resolve=True)
        except Exception:  # an unresolvable interpolation: its text identifies the config just as well
            out[key] = OmegaConf.to_container(node, resolve=False)
    return out


def _short_hash(cfg: object) -> str:
    """8 hex digits of the sha256 of a config as canonical JSON; "" for none."""
    if not cfg:
        return ""
    text = json.dumps(cfg, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _parse_overrides(listed: list) -> dict[str, str]:
    """{key: value} of Hydra override strings, parsed as Hydra does (``0.10`` and ``0.1`` are one value).

    ``delay@eval.delay=tau1`` has the key ``delay@eval.delay``; ``+key=v`` the key ``key``; a deletion
    ``~key`` the key ``~key``. A value reads as typed for a string, else as JSON (``false``, ``[1, 2]``).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser, parsed = OverridesParser.create(), {}
    for text in (o for o in listed if isinstance(o, str)):
        try:
            (o,) = parser.parse_overrides([text])
        except Exception:  # not Hydra's syntax (a hand-written file): key=value as it stands
            key, _, value = text.partition("=")
            parsed[key.lstrip("+")] = value
            continue
        key = o.key_or_group + (f"@{o.package}" if o.package else "")
        value = o.value()
        parsed[f"~{key}" if o.is_delete() else key] = value if isinstance(value, str) else json.dumps(value)
    return parsed


def _trains(algo: object) -> bool:
    """Whether an ``algo`` config trains networks (DHP, HDP: it has a critic), so has a training delay."""
    return isinstance(algo, dict) and "critic" in algo


def _controller_of(cfg: object) -> str | None:
    """The controller name from a config's ``_target_``: ``dhp_torch.algorithms.dhp.DHP`` → "dhp"."""
    if not isinstance(cfg, dict) or not isinstance(cfg.get("_target_"), str):
        return None
    name = cfg["_target_"].rsplit(".", 1)[-1]
    if name == "trained_controller" and cfg.get("run_dir"):  # re-evaluation of a training run
        trained = _read_dict(Path(cfg["run_dir"]) / "metrics.json")
        return None if trained is None else trained.get("controller")
    return CONTROLLER_OF_CLASS.get(name, re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower())


def _delay_label(cfg: object, dt: float | None) -> str | None:
    """The DelaySchedule.label() of a ``delay/`` config: "tau=2", "Rand[1,5]", "sin[1,4]"."""
    if not isinstance(cfg, dict) or not isinstance(cfg.get("_target_"), str):
        return None
    scale = dt if cfg.get("unit") == "time" and dt else 1.0

    def steps(key: str, default: int) -> int | None:
        v = _num(cfg.get(key, default))
        return None if v is None else round(v / scale)

    kind = cfg["_target_"].rsplit(".", 1)[-1]
    if kind == "ConstantDelay" and steps("tau", 2) is not None:
        return f"tau={steps('tau', 2)}"
    prefix = {"RandomDelay": "Rand", "TimeVaryingDelay": "sin"}.get(kind)
    a, b = steps("a", 1), steps("b", 5 if kind == "RandomDelay" else 4)
    return f"{prefix}[{a},{b}]" if prefix and a is not None and b is not None else None
