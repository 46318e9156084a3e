"""Job folders of a run or multirun directory, each read into one :class:`Job`.

A job folder holds ``metrics.json``, ``error.json`` (refused for a bad config) or a ``.hydra/`` folder;
its setting (controller, plant, evaluation delay, ρ, seed, training delay, overrides) comes from its
metrics.json, else from ``.hydra/config.yaml`` and ``.hydra/overrides.yaml``.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf

from dhp_torch.artifacts import read_json
from dhp_torch.config import ERROR_FILE

UNKNOWN = "unknown"
INVALID = "invalid config"
CONTROLLER_OF_CLASS = {
    "DHP": "dhp", "HDP": "hdp", "GuaranteedCost": "guaranteed_cost", "OutputFeedback": "output_feedback",
    "AugmentedLQR": "lqr", "ZeroController": "zero",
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

    @property
    def status(self) -> str:
        return "ok" if self.metrics is not None else INVALID if self.error is not None else "failed"

    def runs(self) -> list[dict]:
        """One record per run: the job itself, or each member of a seed ensemble."""
        if self.metrics is None:
            return [{"seed": self.seed, **_outcome(None)}]
        if self.members:
            return [{"seed": _int(m.get("seed"), self.seed), **_outcome(m)} for m in self.members]
        return [{"seed": self.seed, **_outcome(self.metrics)}]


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
    return {
        "settled": settled,
        "t_s": t_s if settled else nan,
        "e_ss": nan if value["steady_state_error_pct"] is None else value["steady_state_error_pct"],
        "J": nan if value["cost"] is None else value["cost"],
    }


def find_jobs(root: Path, exclude: Path | None = None) -> list[Path]:
    """Job directories under ``root`` (itself included): with metrics.json, error.json or ``.hydra/``."""
    found = {p.parent for name in ("metrics.json", ERROR_FILE, ".hydra") for p in root.rglob(name)}
    skip = exclude.resolve() if exclude is not None else None
    return sorted(
        p for p in found if skip is None or not (p.resolve() == skip or skip in p.resolve().parents)
    )


def load_job(path: Path) -> Job:
    """Read a job's metrics.json (or error.json); the setting of a job without one is from ``.hydra/``."""
    m = _read_dict(path / "metrics.json")
    hydra = _setting_from_hydra(path)
    if m is None:
        error = _read_dict(path / ERROR_FILE)
        if error is None and (path / ERROR_FILE).exists():
            error = {"message": f"unreadable {ERROR_FILE}"}
        return Job(path, **hydra, error=error)
    info = m.get("plant_info") if isinstance(m.get("plant_info"), dict) else {}
    members = m.get("members") if isinstance(m.get("members"), list) else []
    name = m.get("controller")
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
    )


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
    }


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
