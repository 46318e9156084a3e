"""The ``--help`` of the Hydra apps: each config group an app accepts, with its options.

Hydra's ``$APP_CONFIG_GROUPS`` lists every group of ``configs/``, which the two apps share
(``evaluate`` would list ``algo``, ``train`` would list ``controller``). The help templates in
``configs/hydra/app_help/`` list their own groups instead, one ``${dhp_options:<group>}`` each; the
resolver below expands it to the group's options, read from Hydra's config search path when it
runs, each with the first sentence of its file's header comment, and the selected one starred.
``${dhp_names:<group>}`` lists a group of many presets (``experiment``) by name in one wrapped list,
with the selected one's sentence below it.
``${dhp_keys:<group>}`` lists the group's keys with their meanings (:mod:`dhp_torch.config.schema`),
``${dhp_top:}`` the top-level ones.

The templates are the group ``hydra/app_help`` (package ``hydra.help``), which each app's defaults list
places after Hydra's own config, not an ``override hydra/help``: OmegaConf resolves a node that holds an
interpolation when a later config is merged into it, so a template merged before Hydra's config was
expanded, every resolver above, at every compose (a quarter of a training config's compose time);
now only ``--help`` expands it.
"""

from __future__ import annotations

import json
import re
import textwrap
from collections.abc import Sequence

from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from dhp_torch.config import schema
from dhp_torch.config.location import CONFIG_DIR

RESOLVER = "dhp_options"
NAMES_RESOLVER = "dhp_names"
KEYS_RESOLVER = "dhp_keys"
TOP_RESOLVER = "dhp_top"
WIDTH = 100
"""Help lines are wrapped to this many columns."""
_NAME_WIDTH = 18


def group_options(group: str, config_name: str | None = None, overrides: Sequence[str] = ()) -> list[str]:
    """The options of ``group`` on Hydra's config search path (``configs/`` when Hydra is not running).

    The search path is the app's (``configs/`` and ``--config-dir``) with the ``hydra.searchpath`` of
    the primary config ``config_name`` or of ``overrides`` (a user's own config folder) added.
    """
    if GlobalHydra.instance().is_initialized():
        loader = GlobalHydra.instance().config_loader()
        return sorted(loader.get_group_options(group, config_name=config_name, overrides=list(overrides)))
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def description(group: str, option: str) -> str:
    """First sentence of the header comment of ``configs/<group>/<option>.yaml`` ("" if none)."""
    path = CONFIG_DIR / group / f"{option}.yaml"
    if not path.is_file():  # an option from another search-path entry
        return ""
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        text = line.lstrip("#").strip()
        if not text.startswith("@package"):
            lines.append(text)
    text = " ".join(lines)
    return re.split(r"(?<=\.)\s+(?=[A-Za-z])", text, maxsplit=1)[0]  # not at "eq. (26)"


def format_options(group: str, selected: str | None = None, options: Sequence[str] | None = None) -> str:
    """One indented line per option of ``group`` (default: :func:`group_options`): name (``*`` when
    selected) and its description, cut to :data:`WIDTH` (``experiment=<name> --help`` or the file has it
    whole)."""
    out = []
    for option in group_options(group) if options is None else options:
        name = f"{option} *" if option == selected else option
        first = f"  {name:<{_NAME_WIDTH - 1}} "
        text = description(group, option) or "-"
        if len(first) + len(text) > WIDTH:
            text = textwrap.shorten(text, width=WIDTH - len(first), placeholder=" …")
        out.append(first + text)
    return "\n".join(out).replace("$", "$$")  # Hydra fills the template with string.Template


def format_names(group: str, selected: str | None = None, options: Sequence[str] | None = None) -> str:
    """The options of ``group`` (default: :func:`group_options`) in one line, by family, and below it
    the selected one's description: for a group of many presets, which would take a screen at one
    line each. A family is the options whose names start with the same part before ``_``: ``table1
    (+9)`` is table1 and 9 variants of it (``table1_each``, …), listed by ``ls configs/<group>/``."""
    options = list(group_options(group) if options is None else options)
    families: dict[str, list[str]] = {}
    for option in options:
        families.setdefault(option.partition("_")[0], []).append(option)
    parts = [head if len(names) == 1 else f"{head} (+{len(names) - 1})" for head, names in families.items()]
    out = f"  {len(options)} presets: {', '.join(parts)}"
    if selected in options:
        text = f"{selected} *: {description(group, selected) or '-'}"
        out += "\n" + textwrap.fill(text, width=WIDTH, initial_indent=" " * 4, subsequent_indent=" " * 4)
    return out.replace("$", "$$")


def inline(default: object) -> str:
    """A default as written on the command line (``cpu``, ``null``, ``0``)."""
    return default if isinstance(default, str) else json.dumps(default, ensure_ascii=False)


def help_keys(prefix: str, present: Sequence[str] | None = None) -> str:
    """The user keys (not research, not ``_target_``) under ``prefix`` with their meanings, wrapped.

    ``present`` (the keys of the composed config under ``prefix``): only these are listed, so that
    ``--help plant=reactor`` does not list Example 1's matrices; ``None`` lists the schema's.
    """
    items = []
    for k in schema.leaves():
        if not k.path.startswith(prefix + ".") or k.research or k.path.endswith("._target_"):
            continue
        if present is not None and k.path not in present:
            continue
        items.append(f"{k.path.removeprefix(prefix + '.')}: {k.meaning}")
    if not items:
        return "    keys: see --cfg job"
    return textwrap.fill(
        "; ".join(items), width=WIDTH, initial_indent="    keys: ", subsequent_indent=" " * 4
    )


def top_keys() -> str:
    """The top-level keys with their meanings, wrapped (``seed``, ``ensemble``, …)."""
    items = [f"{k.path}={inline(k.default)}: {k.meaning}" for k in schema.leaves() if "." not in k.path]
    return textwrap.fill("; ".join(items), width=WIDTH)


def _present(_root_, group: str) -> list[str]:
    """The dotted leaf keys of the composed config under ``group``."""
    node = OmegaConf.select(_root_, group, default=None)
    if node is None:
        return []
    found: list[str] = []

    def walk(value, path: str) -> None:
        if OmegaConf.is_dict(value) and len(value):
            for k in value:
                walk(value[k], f"{path}.{k}")
        else:
            found.append(path)

    walk(node, group)
    return found


def _search(_root_) -> tuple[str | None, list[str], dict]:
    """The primary config's name, Hydra's own overrides (``hydra.searchpath``) and the chosen options."""
    config_name = OmegaConf.select(_root_, "hydra.job.config_name", default=None)
    overrides = OmegaConf.select(_root_, "hydra.overrides.hydra", default=None) or []
    choices = OmegaConf.select(_root_, "hydra.runtime.choices", default=None) or {}
    return config_name, [str(o) for o in overrides], choices


def _resolve_options(group: str, *, _root_) -> str:
    config_name, overrides, choices = _search(_root_)
    return format_options(group, choices.get(group), group_options(group, config_name, overrides))


def _resolve_names(group: str, *, _root_) -> str:
    config_name, overrides, choices = _search(_root_)
    return format_names(group, choices.get(group), group_options(group, config_name, overrides))


def _resolve_keys(group: str, *, _root_) -> str:
    return help_keys(group, _present(_root_, group)).replace("$", "$$")


def _resolve_top(*, _root_) -> str:
    return top_keys().replace("$", "$$")


def register_resolver() -> None:
    """Register ``${dhp_options:…}``, ``${dhp_names:…}``, ``${dhp_keys:…}`` and
    ``${dhp_top:}`` (idempotent)."""
    OmegaConf.register_new_resolver(RESOLVER, _resolve_options, replace=True)
    OmegaConf.register_new_resolver(NAMES_RESOLVER, _resolve_names, replace=True)
    OmegaConf.register_new_resolver(KEYS_RESOLVER, _resolve_keys, replace=True)
    OmegaConf.register_new_resolver(TOP_RESOLVER, _resolve_top, replace=True)


register_resolver()
