"""The apps' edge: a user's mistake, whether found by the app or by Hydra, is one line and status 2.

A rejected single run leaves no folder behind; a rejected sweep job leaves :data:`ERROR_FILE`.
A mistyped key is answered with the nearest keys of its group (:func:`near_keys`) or the option
that has it (:func:`key_homes`).
"""

from __future__ import annotations

import difflib
import errno
import functools
import os
import re
import shutil
import sys
import traceback
from pathlib import Path
from typing import Any

import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.errors import (
    ConfigCompositionException,
    MissingConfigException,
    OverrideParseException,
    SearchPathException,
)
from hydra.types import RunMode
from omegaconf import OmegaConf

from dhp_torch.config.location import CONFIG_DIR
from dhp_torch.config.schema import research_keys, research_overrides
from dhp_torch.config.trust import check_choices
from dhp_torch.core.artifacts import write_json
from dhp_torch.core.errors import ConfigError

ERROR_FILE = "error.json"
"""A sweep job that failed on a config error leaves this file in its folder: {"key", "message"}."""


def exit_on_config_error(fn):
    """Wrap a Hydra ``main``: a :class:`ConfigError` prints its one line and exits with status 2.

    In a multirun, the job instead writes :data:`ERROR_FILE` into its own folder and returns, so
    that the other jobs run; :class:`dhp_torch.core.sweeps.ConfigErrorSummary` (a Hydra callback) then
    lists the failed jobs and makes the sweep exit with status 2.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        job_dir = _multirun_job_dir()
        if job_dir is not None:
            (job_dir / ERROR_FILE).unlink(missing_ok=True)  # from an earlier sweep into this folder
        try:
            check_choices()
            return fn(*args, **kwargs)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            if job_dir is None:
                _remove_if_only_hydra(_run_dir())
                raise SystemExit(2) from None
            write_json(job_dir / ERROR_FILE, {"key": exc.key, "message": str(exc)})
            return None

    return wrapper


def exit_on_hydra_error(hydra_main=None, *, research: bool = False):
    """Wrap a ``@hydra.main`` entry point: a composition error prints one line and exits with status 2.

    Hydra reports an unknown group option, an unknown key, an override it cannot parse or a YAML
    file it cannot read with several lines and status 1, before the app runs, so the app's own
    :class:`ConfigError` handling never sees them. ``HYDRA_FULL_ERROR=1`` is Hydra's documented
    switch to raise those errors instead of printing them; it is set while ``hydra_main`` runs, and
    the errors :func:`hydra_error_line` knows become one line each. Any other exception (a fault
    inside the app) is reported as Hydra reports it, the traceback from the job down, and status 1.
    A user who sets ``HYDRA_FULL_ERROR=1`` themselves gets Hydra's own reports unchanged.

    ``research`` (the ``train`` app: ``@exit_on_hydra_error(research=True)``): a research key
    given as ``key=value`` is passed on as ``++key=value``
    (:func:`~dhp_torch.config.schema.research_overrides`), since the shipped YAML leaves it out.
    """
    if hydra_main is None:
        return functools.partial(exit_on_hydra_error, research=research)

    @functools.wraps(hydra_main)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if research:  # algo.phase=3 → ++algo.phase=3
            sys.argv[1:] = research_overrides(sys.argv[1:])
        try:
            check_choices(sys.argv[1:])
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            return hydra_main(*args, **kwargs)
        previous = os.environ.get("HYDRA_FULL_ERROR")
        os.environ["HYDRA_FULL_ERROR"] = "1"
        try:
            return hydra_main(*args, **kwargs)
        except Exception as exc:
            line = hydra_error_line(exc) or os_error_line(exc)
            if line is not None:
                print(line, file=sys.stderr)
                raise SystemExit(2) from None
            tb = exc.__traceback__  # as Hydra does: drop its own frames above run_job
            while tb is not None and tb.tb_frame.f_code.co_name != "run_job":
                tb = tb.tb_next
            traceback.print_exception(type(exc), exc, tb.tb_next if tb else exc.__traceback__)
            hint = "Set the environment variable HYDRA_FULL_ERROR=1 for a complete stack trace."
            print(f"\n{hint}", file=sys.stderr)
            raise SystemExit(1) from None
        finally:
            if previous is None:
                os.environ.pop("HYDRA_FULL_ERROR", None)
            else:
                os.environ["HYDRA_FULL_ERROR"] = previous

    return wrapper


OS_ERRORS = ("ENOSPC", "EDQUOT", "EACCES", "EPERM", "EROFS", "ENAMETOOLONG", "EEXIST", "ENOTDIR", "EISDIR")
"""Errors of the file system a run writes into (full, read-only, a name too long, a file in the way)."""


def os_error_line(exc: BaseException) -> str | None:
    """One line for a run folder that cannot be written (full disk, read-only, a too-long name, a file
    where a folder should be), ``None`` for any other exception.

    A training that stops this way leaves ``training.json`` with ``status: running`` and no
    ``metrics.json``: the run folder says it is incomplete.
    """
    codes = {getattr(errno, name) for name in OS_ERRORS if hasattr(errno, name)}
    if not isinstance(exc, OSError) or exc.errno not in codes:
        return None
    where = exc.filename or "the run folder"
    reason = exc.strerror or errno.errorcode.get(exc.errno, "")
    return f"error: {ConfigError('hydra.run.dir', f'cannot write {where}: {reason}')}"


def hydra_error_line(exc: BaseException) -> str | None:
    """The one-line report of a Hydra composition or YAML error, ``None`` for any other exception."""

    def flat(text: str) -> str:
        return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())

    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file and exc.options is not None:
        group, _, option = exc.missing_cfg_file.rpartition("/")
        problem = f"unknown option {option!r}; allowed: {', '.join(exc.options)}"
        return f"error: {ConfigError(group or option, problem)}"
    if isinstance(exc, OverrideParseException):
        key = exc.override.partition("=")[0] or exc.override
        detail = flat(re.sub(r"^Error parsing override '.*'\n", "", exc.message)).replace("; See ", "; see ")
        return f"error: {ConfigError(key, f'cannot parse the override {exc.override!r}: {detail}')}"
    if isinstance(exc, SearchPathException):
        key = "--config-dir" if str(exc).startswith("Additional config directory") else "hydra.searchpath"
        return f"error: {ConfigError(key, flat(exc))}"
    if isinstance(exc, ConfigCompositionException):
        message = str(exc)
        m = re.search(r"'([^']+)'", message)
        key = m.group(1).partition("=")[0] if m else "overrides"
        cause = exc.__cause__
        if m and message.startswith("Could not override") and "not in struct" in str(cause):
            near, homes = near_keys(key), key_homes(key)
            if homes:  # a real key, of another app or option: suggesting the key itself would contradict
                problem = f"is not in this config; it is a key of {', '.join(homes)}"
            elif near:  # a typo: the API's advice, not Hydra's "+key" (which would add the typo)
                problem = f"is not in the config; did you mean {', '.join(near)}?"
            else:
                problem = f"is not in the config; to add it, write +{m.group(1)}=<value>"
            return f"error: {ConfigError(key, problem)}"
        detail = "; ".join([flat(message), *str(cause or "").splitlines()[:1]])
        return f"error: {ConfigError(key, detail)}"
    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem_mark is not None:
        mark = exc.problem_mark
        context = f" ({exc.context})" if exc.context else ""
        where = f"'{mark.name}', line {mark.line + 1}, column {mark.column + 1}"
        return f"error: config file {where}: {exc.problem}{context}"
    if isinstance(exc, yaml.YAMLError):
        return f"error: a config file is not valid YAML: {flat(exc)}"
    return None


def _group_keys(key: str) -> tuple[str, str, dict[str, set[str]]]:
    """``key``'s group, its last part and the keys of every file of the group (``configs/trainer/*.yaml``,
    or the apps' configs for a key without a group), by file stem."""
    group, _, name = key.rpartition(".")
    folder = CONFIG_DIR / group.replace(".", "/") if group else CONFIG_DIR
    keys: dict[str, set[str]] = {}
    for path in sorted(folder.glob("*.yaml")):
        try:
            keys[path.stem] = {str(k) for k in OmegaConf.load(path) if k != "defaults"}
        except Exception:  # an unreadable file is not this key's concern
            continue
    return group, name, keys


def near_keys(key: str, n: int = 3) -> list[str]:
    """The keys of ``configs/`` nearest to a mistyped dotted ``key`` (``trainer.i_maks`` → ``trainer.i_max``).

    The candidates are the keys of every file of the key's group (``configs/trainer/*.yaml``), or the
    top-level keys of the apps' configs for a key without a group, and the group's research keys that
    the files leave out (``trainer.gn_state`` → ``trainer.gn_states``); never ``key`` itself (a key
    refused here that another file has is :func:`key_homes`'s case).
    """
    group, name, keys = _group_keys(key)
    research = {p.rpartition(".")[2] for p in research_keys() if p.rpartition(".")[0] == group}
    candidates = sorted(set().union(*keys.values(), research) - {name})
    found = difflib.get_close_matches(name, candidates, n=n)
    return [f"{group}.{k}" if group else k for k in found]


def key_homes(key: str) -> list[str]:
    """Where a key this config refuses is a key: ``run`` → ``the analyze app``, ``plant.data`` →
    ``plant=from_data`` (the options of its group, or the apps, whose files have it)."""
    group, name, keys = _group_keys(key)
    homes = [stem for stem, names in keys.items() if name in names]
    return [f"{group}={stem}" for stem in homes] if group else [f"the {stem} app" for stem in homes]


def app_keys(app: str) -> list[str]:
    """The settings of an app's config (``configs/<app>.yaml``: its keys but ``defaults`` and ``hydra``)."""
    return [str(k) for k in OmegaConf.load(CONFIG_DIR / f"{app}.yaml") if k not in ("defaults", "hydra")]


HYDRA_ONLY = {".hydra"}
"""What Hydra writes into a run folder before the app starts (and the job's log file, ``<job>.log``)."""


def _run_dir() -> Path | None:
    """The single run's output folder, else None (no Hydra)."""
    return Path(HydraConfig.get().runtime.output_dir) if HydraConfig.initialized() else None


def _remove_if_only_hydra(folder: Path | None) -> None:
    """Remove a run folder that a rejected config left holding nothing but Hydra's own files.

    A folder with anything else in it (an earlier run's files) is left as it is. The folders above it
    that are empty then (``outputs/train/<date>/``) go too, up to the working directory, never above.
    """
    if folder is None or not folder.is_dir():
        return

    if {p.name for p in folder.iterdir()} <= HYDRA_ONLY | {f"{HydraConfig.get().job.name}.log"}:
        above, cwd = folder.resolve().parents, Path.cwd().resolve()
        shutil.rmtree(folder, ignore_errors=True)
        for parent in above:  # outputs/train/<date>/ … while empty, below the working directory
            if cwd not in parent.parents or any(parent.iterdir()):
                break
            parent.rmdir()


def _multirun_job_dir() -> Path | None:
    """The job's output folder in a Hydra multirun, else None (a single run, or no Hydra)."""
    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return None
    return Path(HydraConfig.get().runtime.output_dir)
