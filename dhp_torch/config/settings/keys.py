"""The helpers a settings class declares its keys with: a default and a one-line meaning per field.

The meaning is what ``--help`` and docs/config.md print (:mod:`dhp_torch.config.reference`); a field
marked ``research`` is a research or solver setting that the shipped YAML leaves out
(:mod:`dhp_torch.config.schema`).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import field
from typing import Any

from dhp_torch.core.errors import ConfigError

HELP = "help"
RESEARCH = "research"


def key(default: Any, meaning: str, *, research: bool = False) -> Any:
    """A field with its default, its one-line ``meaning`` and whether it is a research setting."""
    metadata = {HELP: meaning, RESEARCH: research}
    if isinstance(default, list | dict):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def group(cls: type, meaning: str) -> Any:
    """A nested group (a dataclass) with its one-line meaning."""
    return field(default_factory=cls, metadata={HELP: meaning, RESEARCH: False})


def known_keys(cls: type, section: Mapping, prefix: str, owner: str, shown: Sequence[str] = ()) -> dict:
    """``section`` as keyword arguments of ``cls``; a key that is no field of ``cls`` is a
    :class:`ConfigError` naming it (``prefix.key``) and listing the allowed ones (``shown`` first)."""
    names = [f.name for f in dataclasses.fields(cls)]
    for name in section:
        if name not in names:
            allowed = ", ".join([*shown, *(n for n in names if n not in shown)])
            raise ConfigError(f"{prefix}.{name}", f"is not a setting of {owner}; allowed: {allowed}")
    return dict(section)
