"""``resume=true``: go on with a killed or interrupted training in its run directory.

A training writes, after every complete iteration, ``resume.pt`` (the trainer's state: networks,
critic_i, every member's generator state, the fixed training states, the records; see
:meth:`~dhp_torch.trainer.ADPTrainer.state_dict`) beside ``networks.pt`` and ``training.json``, whose
``status`` is ``running`` until the training ends (``converged``, ``stopped_at_i_max``, ``diverged``) or is
interrupted (``interrupted``). At its start it records the configuration that determines it in
``run_config.json``. Resuming checks that configuration against the new one (a difference is an error
naming the keys), loads the identified model from ``model.pt`` and the state from ``resume.pt``, and
iterates on from the iteration after the last complete one: with the same threads the finished run's
numbers are those of a run that was never stopped. A finished run is not trained again.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig

from dhp_torch.artifacts import read_json, write_json
from dhp_torch.cache import training_config, user_code
from dhp_torch.config import ConfigError, check_run_data, short_reason

RUN_CONFIG = "run_config.json"
RESUME_FILE = "resume.pt"
FINISHED = ("converged", "unstable_on_model", "unverified", "stopped_at_i_max", "diverged")


@dataclass
class Resume:
    """What a resumed run starts from: the trainer's ``state`` (None before the first iteration ended),
    the ``training`` record as it was left, and whether the training had already ``finished``."""

    state: dict | None
    training: dict
    finished: bool


def read_record(path: Path, key: str) -> dict:
    """A run folder's JSON file as a dict; a missing, damaged or non-object file is a :class:`ConfigError`."""
    try:
        data = read_json(path)
    except FileNotFoundError:
        raise ConfigError(key, f"no such file: {path}") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(key, f"cannot read {path} as JSON (damaged?): {short_reason(exc)}") from None
    if not isinstance(data, dict):
        problem = f"{path} is not a JSON object (got a {type(data).__name__}): damaged or not a run's"
        raise ConfigError(key, problem)
    return data


def trusted_code(part: dict) -> list[str]:
    """The user code the caller's own config names (``plant.f=mymodule:f``): the user typed it."""
    return list(user_code(part))


def record_config(cfg: DictConfig, out_dir: Path) -> None:
    """Keep the configuration this training is determined by, for a later ``resume=true``."""
    write_json(out_dir / RUN_CONFIG, training_config(cfg))


def _flat(tree: object, prefix: str = "") -> dict:
    if isinstance(tree, dict):
        out: dict = {}
        for k, v in tree.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: tree}


def differences(before: dict, now: dict) -> list[str]:
    """``key (before → now)`` for every dotted key whose value differs."""
    a, b = _flat(before), _flat(now)
    return [
        f"{k} ({a.get(k, '—')} → {b.get(k, '—')})" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)
    ]


def load(cfg: DictConfig, out_dir: Path) -> Resume:
    """Check that ``out_dir`` holds a training of this same configuration and read where it stopped."""
    if not (out_dir / "training.json").is_file() or not (out_dir / RUN_CONFIG).is_file():
        raise ConfigError(
            "resume",
            f"{out_dir} holds no training to resume (no training.json or {RUN_CONFIG}); point "
            f"hydra.run.dir at the run directory, or start a training without resume=true",
        )
    training = read_record(out_dir / "training.json", "resume")
    recorded = read_record(out_dir / RUN_CONFIG, "resume")
    check_run_data(recorded, str(out_dir / RUN_CONFIG), trusted_code(training_config(cfg)))
    changed = differences(recorded, training_config(cfg))
    if changed:
        raise ConfigError(
            "resume", f"the run in {out_dir} was trained with another configuration: {'; '.join(changed)}"
        )
    try:
        statuses = [str(m["status"]) for m in training.get("members", [training])]
    except (TypeError, KeyError):
        raise ConfigError("resume", f"{out_dir / 'training.json'} is damaged (no status)") from None
    finished = all(status in FINISHED for status in statuses)
    state = None
    if not finished and (out_dir / RESUME_FILE).is_file():
        try:
            state = torch.load(out_dir / RESUME_FILE, weights_only=True)
        except Exception as exc:  # a file cut short by the kill: the last good one was replaced atomically
            raise ConfigError("resume", f"cannot read {out_dir / RESUME_FILE}: {short_reason(exc)}") from None
    return Resume(state, training, finished)


def resumed_config(cfg: DictConfig, out_dir: Path, explicit: list[str] | None = None) -> DictConfig:
    """``resume=true hydra.run.dir=<run>`` from the run folder alone: ``cfg`` with the run's own training.

    The parts that determine the training (plant, delay, algo, model, trainer, seed, ensemble) are
    replaced by those the run recorded in ``run_config.json`` (checked by
    :func:`~dhp_torch.config.check_run_data` first, as a run folder is data), so that the original
    overrides need not be repeated. An override the user gave (``explicit``, default Hydra's task
    overrides) that contradicts the recorded run is still an error naming the keys; outside Hydra
    with ``explicit=None`` the config is taken as complete and returned as it is. A folder without
    ``run_config.json`` is left to :func:`load`'s message.
    """
    from omegaconf import OmegaConf, open_dict

    if not cfg.get("resume"):
        return cfg
    if explicit is None:
        from hydra.core.hydra_config import HydraConfig

        if not HydraConfig.initialized():
            return cfg
        explicit = list(HydraConfig.get().overrides.task)
    if not (out_dir / RUN_CONFIG).is_file():
        return cfg
    recorded = read_record(out_dir / RUN_CONFIG, "resume")
    check_run_data(recorded, str(out_dir / RUN_CONFIG), trusted_code(training_config(cfg)))
    given = training_config(cfg)
    mine = _flat(given)
    theirs = _flat(recorded)
    named = {o.lstrip("+~").partition("=")[0] for o in explicit}
    clash = [
        f"{k} ({theirs.get(k, '—')} → {mine.get(k, '—')})"
        for k in sorted(set(mine) | set(theirs))
        if mine.get(k) != theirs.get(k) and any(k == n or k.startswith(n + ".") for n in named)
    ]
    if clash:
        raise ConfigError(
            "resume",
            f"the run in {out_dir} was trained with another configuration: {'; '.join(clash)} "
            "(resume=true goes on with the run's own; drop those overrides)",
        )
    out = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    with open_dict(out):
        for key, value in recorded.items():
            if isinstance(value, dict) and isinstance(out.get(key), DictConfig):
                for ignored in ("progress",):  # settings that do not change the result stay the user's
                    if ignored in out[key]:
                        value = {**value, ignored: out[key][ignored]}
            out[key] = value
    return out
