"""Where the apps' ``configs/`` folder is: found by package location, never by the working directory."""

from __future__ import annotations

import importlib.resources
from pathlib import Path


def find_config_dir() -> Path:
    """The ``configs/`` folder, found by package location, never by cwd.

    A wheel carries it as the package data ``dhp_torch/configs`` (pyproject.toml maps the repository's
    ``configs/`` there); a checkout (an editable install, or the repository on PYTHONPATH) has it
    beside the package.
    """
    packaged = importlib.resources.files("dhp_torch") / "configs"
    if isinstance(packaged, Path) and packaged.is_dir():
        return packaged.resolve()
    return Path(__file__).resolve().parents[2] / "configs"


CONFIG_DIR = find_config_dir()
"""The ``configs/`` folder the apps compose from and :func:`dhp_torch.dynamics.builders.make_plant` reads."""
