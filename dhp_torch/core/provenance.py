"""Where a result came from: library versions, the source tree's git commit, the thread count.

``train.run`` and ``evaluate.run`` store :func:`provenance` in metrics.json under ``provenance``,
so that a number in a table can be traced to the code and libraries that produced it.
"""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

import hydra
import numpy as np
import omegaconf
import torch

from dhp_torch.core.artifacts import write_json
from dhp_torch.core.constants import PACKAGE_DIR, VERSION

GIT_TIMEOUT = 10.0  # seconds; a hung git (a network file system) must not hang a run


def _git(source: Path, *args: str) -> str | None:
    """stdout of ``git -C source args``, or None if git is missing, fails or times out."""
    try:
        proc = subprocess.run(
            ["git", "-C", str(source), *args], capture_output=True, text=True, timeout=GIT_TIMEOUT
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout if proc.returncode == 0 else None


def git_state(source: Path) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the git checkout that ``source``'s ``__init__.py`` is tracked in.

    (None, None) when it is not a git checkout, or when ``source`` lies inside some other
    repository without being tracked by it (a copy installed into a venv inside a project).
    ``dirty`` is True when a tracked file differs from the commit or an untracked, not ignored
    file exists, anywhere in that checkout.
    """
    if _git(source, "ls-files", "--error-unmatch", "__init__.py") is None:
        return None, None
    commit = _git(source, "rev-parse", "HEAD")
    status = _git(source, "status", "--porcelain")
    if commit is None or status is None:
        return None, None
    return commit.strip(), bool(status.strip())


def provenance() -> dict:
    """Versions of dhp_torch, torch, numpy, hydra, omegaconf, Python; git commit and dirty; threads."""
    commit, dirty = git_state(PACKAGE_DIR)
    return {
        "dhp_torch": VERSION,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "hydra": hydra.__version__,
        "omegaconf": omegaconf.__version__,
        "python": platform.python_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "torch_threads": torch.get_num_threads(),
    }


def stamp(metrics: dict, path: str | Path) -> dict:
    """Add :func:`provenance` to a run's ``metrics`` and (re)write them to ``path``; returns them."""
    metrics["provenance"] = provenance()
    write_json(path, metrics)
    return metrics
