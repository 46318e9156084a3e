"""The ``--help`` of the Hydra apps: each config group an app accepts, with its options.

Hydra's ``$APP_CONFIG_GROUPS`` lists every group of ``configs/``, which the two apps share
(``evaluate`` would list ``algo``, ``train`` would list ``controller``). The help templates in
``configs/hydra/help/`` list their own groups instead, one ``${dhp_options:<group>}`` each; the
resolver below expands it to the group's options, read from Hydra's config search path when it
runs, each with the first sentence of its file's header comment, and the selected one starred.
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Sequence

from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from dhp_torch.config import CONFIG_DIR

RESOLVER = "dhp_options"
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
    selected) and description."""
    out = []
    indent = " " * (2 + _NAME_WIDTH)
    for option in group_options(group) if options is None else options:
        name = f"{option} *" if option == selected else option
        first = f"  {name:<{_NAME_WIDTH - 1}} "
        out.append(
            textwrap.fill(
                description(group, option) or "-",
                width=WIDTH,
                initial_indent=first,
                subsequent_indent=indent,
            )
        )
    return "\n".join(out).replace("$", "$$")  # Hydra fills the template with string.Template


def _resolve_options(group: str, *, _root_) -> str:
    choices = OmegaConf.select(_root_, "hydra.runtime.choices", default=None) or {}
    config_name = OmegaConf.select(_root_, "hydra.job.config_name", default=None)
    overrides = OmegaConf.select(_root_, "hydra.overrides.hydra", default=None) or []
    options = group_options(group, config_name, [str(o) for o in overrides])
    return format_options(group, choices.get(group), options)


def register_resolver() -> None:
    """Register ``${dhp_options:<group>}`` (idempotent)."""
    OmegaConf.register_new_resolver(RESOLVER, _resolve_options, replace=True)


register_resolver()
