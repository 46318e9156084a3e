"""``resume=true``: go on with a killed or interrupted training in its run directory.

A training writes, after every complete iteration, ``resume.pt`` (the trainer's state: networks,
critic_i, every member's generator state, the fixed training states, the records; see
:meth:`~dhp_torch.training.trainer.ADPTrainer.state_dict`) beside ``networks.pt`` and ``training.json``, whose
``status`` is ``running`` until the training ends (``converged``, ``stopped_at_i_max``, ``diverged``) or is
interrupted (``interrupted``). At its start it records the configuration that determines it in
``run_config.json``. Resuming checks that configuration against the new one (a difference is an error
naming the keys), loads the identified model from ``model.pt`` and the state from ``resume.pt``, and
iterates on from the iteration after the last complete one: with the same threads the finished run's
numbers are those of a run that was never stopped. A finished run is not trained again.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig

from dhp_torch.config import ConfigError, check_run_data, moved_targets, short_reason
from dhp_torch.config.schema import defaults, research_keys
from dhp_torch.core.artifacts import read_json, write_json
from dhp_torch.data import load_recording
from dhp_torch.runs.cache import read_record, training_config, user_code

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


def unfinished_note(run_dir: str | Path) -> str | None:
    """One warning line for a tool that reads ``run_dir`` (export, evaluate, analyze) when its training
    never finished (``running``: killed or still going; ``interrupted``), else ``None``. Its networks.pt is
    then its last complete iteration's, usable (e.g. to look at a long run) but not the run's result."""
    try:
        training = read_json(Path(run_dir) / "training.json")
        statuses = {str(m.get("status")) for m in training.get("members", [training])}
    except (OSError, ValueError, AttributeError, TypeError):
        return None  # no record to judge by: the tool's own checks speak
    left = sorted(statuses - set(FINISHED))
    if not left:
        return None
    return (
        f"warning: the training in {run_dir} never finished (status {', '.join(left)}): these are the "
        f"networks of its last complete iteration; resume=true hydra.run.dir={run_dir} finishes it"
    )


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
    """``key (before → now)`` for every dotted key whose value differs. A key that only the schema's
    defaults fill (a research key a config leaves out, or one a later version added, such as
    ``sizing``) counts as its default where one side does not have it."""
    a, b = _flat(before), _flat(now)
    for k, default in unlisted_defaults().items():
        if k in a or k in b:
            a.setdefault(k, default)
            b.setdefault(k, default)
    for flat in (a, b):  # the recorded data by its digest: the same file given under another path
        if (
            digest := _recorded_digest(flat.get("plant.source") and {"source": flat["plant.source"]})
        ) is not None:
            flat["plant.source"] = f"sha256 {digest}"
    return [
        f"{k} ({a.get(k, '—')} → {b.get(k, '—')})" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)
    ]


@functools.cache
def unlisted_defaults() -> dict:
    """The defaults of the keys a run's record may leave out: the research keys and ``sizing``."""
    every = _flat(defaults())
    return {k: every[k] for k in (*research_keys(), "sizing") if k in every}


def load(cfg: DictConfig, out_dir: Path) -> Resume:
    """Check that ``out_dir`` holds a training of this same configuration and read where it stopped."""
    if not (out_dir / "training.json").is_file() or not (out_dir / RUN_CONFIG).is_file():
        raise ConfigError(
            "resume",
            f"{out_dir} holds no training to resume (no training.json or {RUN_CONFIG}); point "
            f"hydra.run.dir at the run directory, or start a training without resume=true",
        )
    training = read_record(out_dir / "training.json", "resume")
    recorded = moved_targets(read_record(out_dir / RUN_CONFIG, "resume"))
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

    The parts that determine the training (plant, delay, algo, model, trainer, verify, sizing, seed,
    ensemble) are replaced by those the run recorded in ``run_config.json`` (checked by
    :func:`~dhp_torch.config.check_run_data` first, as a run folder is data), so that the original
    overrides need not be repeated. An override the user gave (``explicit``, default Hydra's task
    overrides) that contradicts the recorded run is still an error naming the keys; outside Hydra
    with ``explicit=None`` the config is taken as complete and returned as it is. A folder without
    ``run_config.json`` is left to :func:`load`'s message.

    A key the run derived at its start is not contradicted by the command that started it: a null
    (``plant.box.x``, ``plant.Q``, ``delay.tau`` of ``delay=estimate``: "from the data") or absent
    value, and ``plant.data`` (with ``plant.columns``) when it holds the data the run recorded (its
    sha256). A run on recorded data stopped before its first iteration ended identifies its model
    again, from the data given again on the command line (:func:`_data_again`).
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
    recorded = moved_targets(read_record(out_dir / RUN_CONFIG, "resume"))
    check_run_data(recorded, str(out_dir / RUN_CONFIG), trusted_code(training_config(cfg)))
    given = training_config(cfg)
    mine = _flat(given)
    theirs = _flat(recorded)
    named = {o.lstrip("+~").partition("=")[0] for o in explicit}
    data, clash = _data_again(given, recorded, out_dir)
    inputs = ("plant.data", "plant.columns.") if data is not None or clash else ()
    clash += [
        f"{k} ({theirs.get(k, '—')} → {mine.get(k, '—')})"
        for k in sorted(set(mine) | set(theirs))
        if mine.get(k) != theirs.get(k)
        and mine.get(k) is not None  # null or absent: derived at the run's start, recorded since
        and not k.startswith(inputs)
        and any(k == n or k.startswith(n + ".") for n in named)
    ]
    if clash:
        raise ConfigError(
            "resume",
            f"the run in {out_dir} was trained with another configuration: {'; '.join(clash)} "
            "(resume=true goes on with the run's own; drop those overrides)",
        )
    if data is None and _identifies_again(recorded, out_dir):
        raise ConfigError(
            "plant.data",
            f"the run in {out_dir} stopped before its first iteration ended, so its model is identified "
            f"again: give its data again (plant.data=<the file of {recorded['plant'].get('source')}>)",
        )
    out = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    with open_dict(out):
        for key, value in recorded.items():
            if isinstance(value, dict) and isinstance(out.get(key), DictConfig):
                for ignored in ("progress",):  # settings that do not change the result stay the user's
                    if ignored in out[key]:
                        value = {**value, ignored: out[key][ignored]}
            out[key] = value
        if data is not None and _identifies_again(recorded, out_dir):
            out.plant.data, out.plant.columns = data
    return out


def _digest(source: object) -> str | None:
    """The sha256 prefix in a data plant's ``source`` (``run.csv (sha256 3263…)``), else None."""
    found = re.search(r"\(sha256 ([0-9a-f]+)\)$", source) if isinstance(source, str) else None
    return found.group(1) if found else None


def _recorded_digest(plant: object) -> str | None:
    """The digest a run on recorded data keeps of its data, rebuilt without it (``data`` null), else None."""
    if not isinstance(plant, dict) or plant.get("data") is not None:
        return None
    return _digest(plant.get("source"))


def _data_again(given: dict, recorded: dict, out_dir: Path) -> tuple[tuple | None, list[str]]:
    """The data file the resume command names for a run on recorded data, checked against the run's:
    ((plant.data, plant.columns), []) when it holds the same data, (None, [why]) when not, (None, [])
    when the command names none or the run is not on recorded data."""
    digest = _recorded_digest(recorded.get("plant"))
    plant = given.get("plant") if isinstance(given.get("plant"), dict) else {}
    if digest is None or plant.get("data") is None:
        return None, []
    columns = plant.get("columns")
    try:
        found = load_recording(str(plant["data"]), columns).digest()
    except ConfigError as exc:
        return None, [f"plant.data ({exc})"]
    if not found.startswith(digest):
        source = recorded["plant"].get("source")
        return None, [f"plant.data ({source} → {plant['data']}, other data: sha256 {found[:16]})"]
    return (plant["data"], columns), []


def _identifies_again(recorded: dict, out_dir: Path) -> bool:
    """A run on recorded data (rebuilt without it) that has to identify its model again: it stopped
    before its first iteration ended (no resume.pt) and did not finish."""
    if _recorded_digest(recorded.get("plant")) is None or (out_dir / RESUME_FILE).is_file():
        return False
    try:
        training = read_record(out_dir / "training.json", "resume")
        return not all(str(m.get("status")) in FINISHED for m in training.get("members", [training]))
    except (ConfigError, AttributeError):
        return False  # left to load()'s message
