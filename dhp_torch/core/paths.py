"""Every path built from a name: checked names, and a join that never leaves its root.

A name that becomes part of a path (``plant.name``, a controller's name in a checkpoint, a row of a
report) must match :data:`NAME_PATTERN`: a letter or digit, then letters, digits, ``.``, ``_`` or
``-``, with no ``..`` and at most :data:`NAME_MAX` characters. :func:`child` is the one place that
joins such names to a root folder; it checks each name and that the result stays inside the root,
and raises :class:`~dhp_torch.core.errors.ConfigError` naming the config key otherwise. :func:`config_name`
checks a name that selects a file of ``configs/`` (``plant.simulator=example2``, a Hydra group option
such as ``experiment=table1``), and :func:`existing_file` a user's file that is read (``plant.data``,
``model.checkpoint``): the one rule for every name that selects a file, whether typed or read back
from a run folder. :func:`slug` turns free text (a table row such as ``Rand[1,5]``) into a name that
passes.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from dhp_torch.core.errors import ConfigError

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
"""What a name may be: letters, digits, ``.``, ``_``, ``-``; not starting with ``.``, ``_`` or ``-``."""
NAME_MAX = 100
"""Longest name in characters, well below the usual 255-byte limit of one path component."""
ALLOWED = "letters, digits, '.', '_' and '-', starting with a letter or digit, no '..'"


def check_name(name: object, key: str) -> str:
    """``name`` if it is a valid path component by :data:`NAME_PATTERN`, else a ConfigError on ``key``."""
    text = str(name)
    if not NAME_PATTERN.fullmatch(text) or ".." in text or len(text) > NAME_MAX:
        problem = f"{text!r} cannot name a file or folder; allowed: {ALLOWED}, at most {NAME_MAX} characters"
        raise ConfigError(key, problem)
    return text


def child(root: str | Path, *names: str, key: str) -> Path:
    """``root / name / …`` with every name checked, refused (ConfigError on ``key``) if it leaves ``root``.

    The check after joining also catches a symbolic link inside ``root`` that points outside it.
    """
    root = Path(root).expanduser()
    path = root.joinpath(*(check_name(n, key) for n in names))
    resolved, base = path.resolve(), root.resolve()
    if resolved != base and base not in resolved.parents:
        raise ConfigError(key, f"{path} leads outside {root}")
    return path


def config_name(name: object, key: str) -> str:
    """A name of a file of ``configs/``, possibly in a subgroup (``hydra/launcher``): each ``/`` part checked.

    ``../../x``, ``/abs/x``, ``a//b`` and an empty name are refused, so no option reaches a YAML file
    outside its group's folder.
    """
    text = str(name)
    for part in text.split("/"):
        check_name(part, key)
    return text


def existing_file(path: str | Path, key: str) -> Path:
    """``path`` (``~`` expanded) if it is a regular file after following links, else a ConfigError on ``key``.

    A folder, a device (``/dev/zero`` would be read for ever), a FIFO (a read would wait for ever) or
    a socket is refused before any read.
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise ConfigError(key, f"no such file: {p}")
    if not p.is_file():
        raise ConfigError(key, f"{p} is not a regular file (a folder, a device or a pipe)")
    return p


def slug(text: str, limit: int = 60) -> str:
    """A readable name from free text: ``Rand[1,5]`` → ``Rand1-5``, ``ρ=0.1`` → ``rho0.1``.

    Characters outside :data:`NAME_PATTERN` are dropped (``,`` becomes ``-``, a space ``_``), runs of
    dots become one; a result that is empty or longer than ``limit`` ends in a hash of ``text``.
    """
    name = text.replace("ρ", "rho").replace(",", "-").replace(" ", "_").replace("/", "_")
    name = re.sub(r"\.{2,}", ".", re.sub(r"[^A-Za-z0-9._-]", "", name)).lstrip("._-")
    if not name or len(name) > limit:
        digest = hashlib.sha256(text.encode()).hexdigest()[:8]
        name = f"{name[: limit - 9].rstrip('._-')}-{digest}".lstrip("-")
    return name
