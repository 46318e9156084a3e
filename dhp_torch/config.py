"""User-facing validation of configuration values.

Every mistake a user can make in a config raises :class:`ConfigError` with one line that names the
key and says what is allowed, before any simulation or training starts.
"""

from __future__ import annotations

import importlib.resources
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dhp_torch.constants import DTYPE
from dhp_torch.errors import ConfigError
from dhp_torch.paths import check_name, config_name


def find_config_dir() -> Path:
    """The ``configs/`` folder, found by package location, never by cwd.

    A wheel carries it as the package data ``dhp_torch/configs`` (pyproject.toml maps the repository's
    ``configs/`` there); a checkout (an editable install, or the repository on PYTHONPATH) has it
    beside the package.
    """
    packaged = importlib.resources.files("dhp_torch") / "configs"
    if isinstance(packaged, Path) and packaged.is_dir():
        return packaged.resolve()
    return Path(__file__).resolve().parent.parent / "configs"


CONFIG_DIR = find_config_dir()
"""The ``configs/`` folder the apps compose from and :func:`dhp_torch.builders.make_plant` reads."""


def short_reason(exc: BaseException, limit: int = 160) -> str:
    """The first line of a library's exception, cut to ``limit`` characters, for a one-line error."""
    first = next((line.strip() for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
    return first if len(first) <= limit else first[: limit - 1] + "…"


def matrix(value: Any, key: str, shape: tuple[int | None, int | None] | None = None) -> torch.Tensor:
    """A 2-D float64 tensor from a YAML scalar, list or nested list, checked against ``shape``.

    A scalar becomes 1×1, a flat list a column vector; ``None`` in ``shape`` accepts any size.
    """
    try:
        arr = np.asarray(_plain(value), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(key, f"expected a number or a matrix of numbers, got {value!r}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    elif arr.ndim != 2:
        raise ConfigError(key, f"expected a matrix (2-D), got an array with {arr.ndim} dimensions")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(key, "all entries must be finite numbers")
    if shape is not None:
        rows, cols = shape
        if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
            want = f"{'any' if rows is None else rows}×{'any' if cols is None else cols}"
            raise ConfigError(
                key, f"shape {arr.shape[0]}×{arr.shape[1]} does not fit eq. (1); expected {want}"
            )
    return torch.as_tensor(arr, dtype=DTYPE)


def vector(value: Any, key: str, length: int | None = None) -> torch.Tensor:
    """A 1-D float64 tensor of ``length`` entries from a YAML scalar or list."""
    try:
        arr = np.atleast_1d(np.asarray(_plain(value), dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise ConfigError(key, f"expected a list of numbers, got {value!r}") from exc
    if arr.ndim != 1:
        raise ConfigError(key, f"expected a flat list of numbers, got shape {arr.shape}")
    if length is not None and arr.shape[0] != length:
        raise ConfigError(key, f"expected {length} entries, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(key, "all entries must be finite numbers")
    return torch.as_tensor(arr, dtype=DTYPE)


def positive_definite(M: torch.Tensor, key: str) -> torch.Tensor:
    """Check that a square matrix is symmetric positive definite."""
    if M.shape[0] != M.shape[1]:
        raise ConfigError(key, f"must be square, got {M.shape[0]}×{M.shape[1]}")
    if not torch.allclose(M, M.T, atol=1e-12):
        raise ConfigError(key, "must be symmetric")
    if torch.linalg.eigvalsh(M).min() <= 0:
        raise ConfigError(key, "must be positive definite (all eigenvalues > 0)")
    return M


def one_of(value: Any, key: str, allowed: Sequence[str]) -> str:
    """Check a string option against its allowed values."""
    if value not in allowed:
        raise ConfigError(key, f"unknown option {value!r}; allowed: {', '.join(map(str, allowed))}")
    return str(value)


def boolean(value: Any, key: str) -> bool:
    """A YAML boolean (``true``/``false``), not a string or a number that reads as one."""
    if not isinstance(value, bool):
        raise ConfigError(key, f"expected true or false, got {value!r}")
    return value


def integer(value: Any, key: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer, optionally within [``minimum``, ``maximum``]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(key, f"expected an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(key, f"must be ≥ {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ConfigError(key, f"must be ≤ {maximum}, got {value}")
    return int(value)


def number(value: Any, key: str, minimum: float | None = None, strict: bool = False) -> float:
    """A finite real number, optionally ≥ (or > when ``strict``) ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise ConfigError(key, f"expected a number, got {value!r}")
    value = float(value)
    if not np.isfinite(value):
        raise ConfigError(key, f"must be finite, got {value}")
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise ConfigError(key, f"must be {'>' if strict else '≥'} {minimum}, got {value}")
    return value


SEED_MAX = 2**64 - 1
"""The largest seed both ``torch.manual_seed`` and ``numpy.random.default_rng`` accept."""


def random_seed(value: Any, key: str) -> int:
    """A random seed: an integer in 0 … :data:`SEED_MAX` (what torch and numpy both accept)."""
    return integer(value, key, minimum=0, maximum=SEED_MAX)


MEMORY_FRACTION = 0.5
"""The share of the machine's physical memory one array may take before it is refused."""


def physical_memory() -> int | None:
    """Bytes of physical memory, from ``os.sysconf``; ``None`` where the platform does not say."""
    import os

    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def affordable(elements: int, key: str, what: str, bytes_per: int = 8) -> int:
    """Check that ``elements`` numbers of ``bytes_per`` bytes fit in memory; returns the bytes.

    A size such as ``plant.horizon=1e12`` must fail at once with one line, not after minutes of
    swapping or in the allocator; the limit is :data:`MEMORY_FRACTION` of :func:`physical_memory`.
    ``what`` names the array, e.g. ``"a trajectory of 1000 steps"``.
    """
    need = int(elements) * bytes_per
    total = physical_memory()
    if total is not None and need > MEMORY_FRACTION * total:
        raise ConfigError(
            key,
            f"{what} would take {_bytes(need)} of memory; this machine has {_bytes(total)} "
            f"(at most {MEMORY_FRACTION:.0%} of it for one array)",
        )
    return need


def _bytes(n: float) -> str:
    units = ("B", "kB", "MB", "GB", "TB", "PB", "EB")
    i = 0
    while n >= 1000 and i < len(units) - 1:
        n, i = n / 1000, i + 1
    return f"{n:.3g} {units[i]}"


def _plain(value: Any) -> Any:
    """OmegaConf containers to plain Python lists."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    return value


def instantiate_checked(cfg: Any, group: str, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate`` that surfaces a :class:`ConfigError` as itself.

    Hydra wraps every constructor error; a user's mistake must read as one line naming the key, so
    the original ConfigError is re-raised and an unknown keyword becomes one naming ``group``.
    """
    import re

    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    target = cfg.get("_target_")
    try:
        return instantiate(cfg, _convert_="all", **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__
        if isinstance(cause, ConfigError):
            if cause.key.startswith("."):  # a key relative to the group (e.g. a network's ".hidden")
                raise ConfigError(group + cause.key, str(cause).split(": ", 1)[1]) from None
            raise cause from None
        if str(exc).startswith("Error locating target"):
            reason = str(getattr(cause, "__cause__", None) or cause).splitlines()[0]
            raise ConfigError(f"{group}._target_", f"cannot import {target!r}: {reason}") from None
        if isinstance(cause, TypeError):
            if m := re.search(r"unexpected keyword argument '(\w+)'", str(cause)):
                raise ConfigError(f"{group}.{m.group(1)}", f"is not a setting of {target}") from None
            if m := re.search(r"missing \d+ required (?:\w+ )?arguments?: '(\w+)'", str(cause)):
                raise ConfigError(f"{group}.{m.group(1)}", f"is not set; {target} needs it") from None
        raise


def target_class(target: object, key: str, base: type) -> type:
    """The class a ``_target_`` ``package.module.Class`` names, checked to be a subclass of ``base``."""
    import importlib

    module, _, name = str(target).rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ConfigError(key, f"cannot import the class {target!r}: {exc}") from None
    if not isinstance(cls, type) or not issubclass(cls, base):
        raise ConfigError(key, f"must name a subclass of {base.__module__}.{base.__name__}, got {target!r}")
    return cls


RUN_TARGETS = {
    "plant": ("dhp_torch.plants", "Plant"),
    "delay": ("dhp_torch.delays", "DelaySchedule"),
    "eval.delay": ("dhp_torch.delays", "DelaySchedule"),
    "algo": ("dhp_torch.algorithms.adp", "ADPAlgorithm"),
    "algo.critic": ("dhp_torch.networks", "CriticNet"),
    "algo.action": ("dhp_torch.networks", "ActionNet"),
    "model.net": ("dhp_torch.networks", "ModelNet"),
}
"""Where a config read from a run folder may hold a ``_target_``, and the base class it must name."""

HYDRA_KEYS = ("_target_", "_args_", "_partial_", "_recursive_", "_convert_")


def own_classes(module: str, base: str) -> frozenset[str]:
    """Every dotted name under which dhp_torch exports a subclass of ``module.base`` it defines itself.

    ``dhp_torch.plants.DelayedLinearPlant`` and ``dhp_torch.plants.delayed_linear.DelayedLinearPlant``
    both name the same class. Only the package's own modules are imported here, never a name from
    the config being checked.
    """
    import importlib
    import sys

    for name in ("plants", "delays", "algorithms.dhp", "algorithms.hdp"):
        importlib.import_module(f"dhp_torch.{name}")
    root = getattr(importlib.import_module(module), base)
    found, todo = set(), [root]
    while todo:
        cls = todo.pop()
        todo.extend(cls.__subclasses__())
        if not cls.__module__.startswith("dhp_torch.") or getattr(cls, "__abstractmethods__", None):
            continue
        found.add(f"{cls.__module__}.{cls.__qualname__}")
        parts = cls.__module__.split(".")
        for i in range(1, len(parts)):
            package = sys.modules.get(".".join(parts[:i]))
            if package is not None and getattr(package, cls.__name__, None) is cls:
                found.add(f"{'.'.join(parts[:i])}.{cls.__name__}")
    return frozenset(found)


CODE_KEYS = ("plant.f", "plant.simulator")
"""Keys of a run folder's config whose value selects code or a file: a name or ``module:function``."""

OWN_FUNCTIONS = ("dhp_torch.plants.nonlinearities", "dhp_torch.benchmarks")
"""The modules (and their submodules) whose functions a run folder may name in :data:`CODE_KEYS`."""


def check_code_name(value: Any, key: str, source: str, trusted: Sequence[str] = ()) -> None:
    """``plant.f`` / ``plant.simulator`` from a run folder: a plain name or a dhp_torch plant function.

    A plain name selects a ``configs/plant/`` file or a named nonlinearity: it must be a file name
    (no ``/``, no ``..``; :func:`~dhp_torch.paths.check_name`), so it never reaches a YAML outside the
    package. ``module:function`` must name a module-level function of :data:`OWN_FUNCTIONS` (any other
    dhp_torch function, an app's ``main`` say, could do anything when called) unless ``trusted``.
    """
    if not isinstance(value, str):
        raise ConfigError(key, f"{source}: must be a name or 'module:function', got a {type(value).__name__}")
    if ":" not in value:
        check_name(value, key)
        return
    if value in trusted:
        return
    module, _, name = value.partition(":")
    own = any(module == m or module.startswith(m + ".") for m in OWN_FUNCTIONS)
    if not own or not name.isidentifier() or not all(p.isidentifier() for p in module.split(".")):
        raise ConfigError(
            key,
            f"{source} names the function {value!r}, which is not one of dhp_torch's plant functions "
            f"({', '.join(OWN_FUNCTIONS)}); a run folder is data, so nothing else is imported from it; "
            f"pass load(path, plant=…), or trust=[{value!r}] if you trust it",
        )


def check_choices(overrides: Sequence[str] | None = None) -> None:
    """Every config group option of a run names a file inside its group's folder (``paths.config_name``).

    Hydra joins an option to its group's folder as given, so ``experiment=../../x/evil`` would compose
    a YAML from anywhere, whose ``_target_`` fields the app would build. ``overrides`` (the command line,
    checked before Hydra composes anything): every ``group=option`` whose group is a folder of
    ``configs/`` (a sweep's ``a,b`` each); without them, the options Hydra chose for this run (also
    those a config file's defaults list names), read from its runtime choices.
    """
    if overrides is None:
        from hydra.core.hydra_config import HydraConfig

        if not HydraConfig.initialized():
            return
        for group, option in HydraConfig.get().runtime.choices.items():
            if option is not None:
                config_name(option, str(group))
        return
    for text in overrides:
        if text.startswith("-") or "=" not in text:
            continue
        key, _, value = text.lstrip("+~").partition("=")
        group = key.partition("@")[0]
        if not group or not (CONFIG_DIR / group).is_dir() or "(" in value:
            continue
        for option in value.split(","):
            if option not in ("", "null"):
                config_name(option, key)


def check_run_data(tree: Any, source: str, trusted: Sequence[str] = ()) -> None:
    """Refuse a config read from a run folder unless it names only dhp_torch's own code.

    A run folder is data: its ``run_config.json`` may have been written by anyone, and Hydra would
    instantiate any nested ``_target_`` as it stands (``builtins.open`` truncates a file). So before
    anything is built or written, every ``_target_`` must sit where the package puts one
    (:data:`RUN_TARGETS`) and name one of the package's own classes of that kind; no other Hydra key
    (``_args_``, ``_partial_``, …), no ``${…}`` interpolation (a resolver such as ``oc.create`` could
    build a ``_target_`` after this check) and no ``plant.f`` outside dhp_torch. ``trusted`` names
    user code the caller vouches for (``"mymodule:f"``, ``"mymodule.MyPlant"``). Raises
    :class:`ConfigError` naming the key, in one line.
    """
    trusted = set(trusted)
    why = "a run folder is data: only dhp_torch's own classes are rebuilt from it (nothing built or written)"

    def walk(node: Any, path: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                key = f"{path}.{k}" if path else str(k)
                if not isinstance(k, str) or not k.isidentifier():  # a config key is a name
                    raise ConfigError(key, f"is not a config key ({source})")
                if k in HYDRA_KEYS and k != "_target_":
                    raise ConfigError(key, f"{source} uses Hydra's {k}; {why}")
                if k == "_target_":
                    if not isinstance(v, str):
                        raise ConfigError(key, f"must name a class, got {v!r} ({source})")
                    if v in trusted:
                        continue
                    if path not in RUN_TARGETS:
                        raise ConfigError(key, f"{source} names {v!r} where no class belongs; {why}")
                    allowed = own_classes(*RUN_TARGETS[path])
                    if v not in allowed:
                        hint = f"; if you trust {v!r}, pass trust=[{v!r}]" if path == "plant" else ""
                        raise ConfigError(
                            key, f"{source} names {v!r}; {why} (allowed: {', '.join(sorted(allowed))}){hint}"
                        )
                    continue
                if key in CODE_KEYS and v is not None:
                    check_code_name(v, key, source, trusted)
                    continue
                walk(v, key)
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{path}[{i}]")
        elif isinstance(node, str) and "${" in node:
            raise ConfigError(path or "config", f"{source} holds the interpolation {node!r}; {why}")
        elif node is not None and not isinstance(node, bool | int | float | str):
            raise ConfigError(path or "config", f"{source} holds a {type(node).__name__}, not JSON data")

    if not isinstance(tree, dict):
        raise ConfigError("path", f"{source} is not a JSON object (got a {type(tree).__name__})")
    walk(tree, "")


ERROR_FILE = "error.json"
"""A sweep job that failed on a config error leaves this file in its folder: {"key", "message"}."""


def exit_on_config_error(fn):
    """Wrap a Hydra ``main``: a :class:`ConfigError` prints its one line and exits with status 2.

    In a multirun, the job instead writes :data:`ERROR_FILE` into its own folder and returns, so
    that the other jobs run; :class:`dhp_torch.sweeps.ConfigErrorSummary` (a Hydra callback) then
    lists the failed jobs and makes the sweep exit with status 2.
    """
    import functools
    import sys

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
            from dhp_torch.artifacts import write_json

            write_json(job_dir / ERROR_FILE, {"key": exc.key, "message": str(exc)})
            return None

    return wrapper


def exit_on_hydra_error(hydra_main):
    """Wrap a ``@hydra.main`` entry point: a composition error prints one line and exits with status 2.

    Hydra reports an unknown group option, an unknown key, an override it cannot parse or a YAML
    file it cannot read with several lines and status 1, before the app runs, so the app's own
    :class:`ConfigError` handling never sees them. ``HYDRA_FULL_ERROR=1`` is Hydra's documented
    switch to raise those errors instead of printing them; it is set while ``hydra_main`` runs, and
    the errors :func:`hydra_error_line` knows become one line each. Any other exception (a fault
    inside the app) is reported as Hydra reports it, the traceback from the job down, and status 1.
    A user who sets ``HYDRA_FULL_ERROR=1`` themselves gets Hydra's own reports unchanged.
    """
    import functools
    import os
    import sys
    import traceback

    @functools.wraps(hydra_main)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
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
    import errno

    codes = {getattr(errno, name) for name in OS_ERRORS if hasattr(errno, name)}
    if not isinstance(exc, OSError) or exc.errno not in codes:
        return None
    where = exc.filename or "the run folder"
    reason = exc.strerror or errno.errorcode.get(exc.errno, "")
    return f"error: {ConfigError('hydra.run.dir', f'cannot write {where}: {reason}')}"


def hydra_error_line(exc: BaseException) -> str | None:
    """The one-line report of a Hydra composition or YAML error, ``None`` for any other exception."""
    import re

    import yaml
    from hydra.errors import (
        ConfigCompositionException,
        MissingConfigException,
        OverrideParseException,
        SearchPathException,
    )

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
    from omegaconf import OmegaConf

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
    top-level keys of the apps' configs for a key without a group; never ``key`` itself (a key refused
    here that another file has is :func:`key_homes`'s case).
    """
    import difflib

    group, name, keys = _group_keys(key)
    candidates = sorted(set().union(*keys.values()) - {name})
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
    from omegaconf import OmegaConf

    return [str(k) for k in OmegaConf.load(CONFIG_DIR / f"{app}.yaml") if k not in ("defaults", "hydra")]


HYDRA_ONLY = {".hydra"}
"""What Hydra writes into a run folder before the app starts (and the job's log file, ``<job>.log``)."""


def _run_dir() -> Path | None:
    """The single run's output folder, else None (no Hydra)."""
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir) if HydraConfig.initialized() else None


def _remove_if_only_hydra(folder: Path | None) -> None:
    """Remove a run folder that a rejected config left holding nothing but Hydra's own files.

    A folder with anything else in it (an earlier run's files) is left as it is. The folders above it
    that are empty then (``outputs/train/<date>/``) go too, up to the working directory, never above.
    """
    import shutil

    if folder is None or not folder.is_dir():
        return
    from hydra.core.hydra_config import HydraConfig

    if {p.name for p in folder.iterdir()} <= HYDRA_ONLY | {f"{HydraConfig.get().job.name}.log"}:
        above, cwd = folder.resolve().parents, Path.cwd().resolve()
        shutil.rmtree(folder, ignore_errors=True)
        for parent in above:  # outputs/train/<date>/ … while empty, below the working directory
            if cwd not in parent.parents or any(parent.iterdir()):
                break
            parent.rmdir()


def _multirun_job_dir() -> Path | None:
    """The job's output folder in a Hydra multirun, else None (a single run, or no Hydra)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return None
    return Path(HydraConfig.get().runtime.output_dir)


def job_dirname(overrides: str, limit: int = 200) -> str:
    """A sweep job's folder name from ``hydra.job.override_dirname``: readable, one-to-one, ≤ ``limit`` bytes.

    ``delay.tau=4`` stays as it is; ``%``, ``/`` and ``~`` are percent-encoded (``a/b`` → ``a%2Fb``,
    so that it differs from ``a_b``). A name longer than ``limit`` bytes (UTF-8) is cut and ends in
    ``~`` and a hash of the whole; since a literal ``~`` is encoded, a cut name never equals an uncut one.
    """
    import hashlib

    name = overrides.replace("%", "%25").replace("/", "%2F").replace("~", "%7E") or "defaults"
    if len(name.encode()) > limit:
        digest = hashlib.sha256(overrides.encode()).hexdigest()[:16]
        head = name.encode()[: limit - len(digest) - 1].decode(errors="ignore")
        name = f"{head}~{digest}"
    return name


def run_name(plant: object, algo: object, delay: Any) -> str:
    """A single training's folder name after its time: ``example1_dhp_tau2`` (plant, algorithm, delay).

    ``${run_name:${plant.name},${hydra:runtime.choices.algo},${delay}}`` in ``hydra.run.dir``; the delay
    reads ``tau2``, ``tau-estimate``, ``rand1-5`` (Rand[a, b]), ``tv1-4`` (time-varying) or
    ``taus1-2-3-4``. Each part keeps letters, digits, ``.``, ``_`` and ``-`` only, so the name is one
    valid path component.
    """

    def part(text: object) -> str:
        return re.sub(r"\.{2,}", ".", re.sub(r"[^A-Za-z0-9._-]+", "-", str(text))).strip("._-")[:40] or "x"

    delay = delay if delay is not None else {}
    kind = str(delay.get("_target_", "")).rpartition(".")[2]
    if delay.get("tau") is not None:
        label = f"tau{delay.get('tau')}"
    elif kind == "EstimatedDelay":
        label = "tau-estimate"
    elif delay.get("taus") is not None:
        label = "taus" + "-".join(str(t) for t in delay.get("taus"))
    elif delay.get("a") is not None and delay.get("b") is not None:
        label = f"{'rand' if kind == 'RandomDelay' else 'tv'}{delay.get('a')}-{delay.get('b')}"
    else:
        label = kind or "delay"
    return "_".join(part(x) for x in (plant, algo, label))


def _register_resolvers() -> None:
    from omegaconf import OmegaConf

    OmegaConf.register_new_resolver("dirname", job_dirname, replace=True)
    OmegaConf.register_new_resolver("run_name", run_name, replace=True)


_register_resolvers()
