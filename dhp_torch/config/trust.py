"""What a config may build: ``_target_`` classes and plant functions, checked before anything is built.

A run folder's config is data (anyone may have written it), so only the package's own classes and
plant functions are rebuilt from it; a config group option must name a file inside its group's folder.
"""

from __future__ import annotations

import importlib
import re
import sys
from collections.abc import Sequence
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import instantiate

from dhp_torch.config.location import CONFIG_DIR
from dhp_torch.core.errors import ConfigError
from dhp_torch.core.paths import check_name, config_name


def instantiate_checked(cfg: Any, group: str, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate`` that surfaces a :class:`ConfigError` as itself.

    Hydra wraps every constructor error; a user's mistake must read as one line naming the key, so
    the original ConfigError is re-raised and an unknown keyword becomes one naming ``group``.
    """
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
    "delay": ("dhp_torch.dynamics.delays", "DelaySchedule"),
    "eval.delay": ("dhp_torch.dynamics.delays", "DelaySchedule"),
    "algo": ("dhp_torch.algorithms.adp", "ADPAlgorithm"),
    "algo.critic": ("dhp_torch.models.networks", "CriticNet"),
    "algo.action": ("dhp_torch.models.networks", "ActionNet"),
    "model.net": ("dhp_torch.models.networks", "ModelNet"),
}
"""Where a config read from a run folder may hold a ``_target_``, and the base class it must name."""

MOVED = {
    "dhp_torch.delays.": "dhp_torch.dynamics.delays.",
    "dhp_torch.networks.": "dhp_torch.models.networks.",
}
"""Where the classes a run folder names moved when the package took its layers as folders (issue 36):
a ``run_config.json`` written before names ``dhp_torch.delays.ConstantDelay``."""


def moved_targets(tree: Any) -> Any:
    """``tree`` (a run folder's config) with every ``_target_`` of :data:`MOVED` renamed to its place
    today; nothing else changes, and the result is then checked as any run's config."""
    if isinstance(tree, dict):
        out = {k: moved_targets(v) for k, v in tree.items()}
        target = out.get("_target_")
        if isinstance(target, str):
            for old, new in MOVED.items():
                if target.startswith(old):
                    out["_target_"] = new + target[len(old) :]
        return out
    if isinstance(tree, list):
        return [moved_targets(v) for v in tree]
    return tree


HYDRA_KEYS = ("_target_", "_args_", "_partial_", "_recursive_", "_convert_")


def own_classes(module: str, base: str) -> frozenset[str]:
    """Every dotted name under which dhp_torch exports a subclass of ``module.base`` it defines itself.

    ``dhp_torch.plants.DelayedLinearPlant`` and ``dhp_torch.plants.delayed_linear.DelayedLinearPlant``
    both name the same class. Only the package's own modules are imported here, never a name from
    the config being checked.
    """
    for name in ("plants", "dynamics.delays", "algorithms.dhp", "algorithms.hdp"):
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
    (no ``/``, no ``..``; :func:`~dhp_torch.core.paths.check_name`), so it never reaches a YAML outside the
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
