"""User-facing validation of configuration values.

Every mistake a user can make in a config raises :class:`ConfigError` with one line that names the
key and says what is allowed, before any simulation or training starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dhp_torch import DTYPE

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
"""The ``configs/`` folder, found by package location (editable install), never by cwd."""


class ConfigError(ValueError):
    """A configuration value a user can get wrong; the message names the key."""

    def __init__(self, key: str, problem: str) -> None:
        self.key = key
        super().__init__(f"config key '{key}': {problem}")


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


def integer(value: Any, key: str, minimum: int | None = None) -> int:
    """An integer, optionally at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(key, f"expected an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(key, f"must be ≥ {minimum}, got {value}")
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

    try:
        return instantiate(cfg, _convert_="all", **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__
        if isinstance(cause, ConfigError):
            raise cause from None
        if isinstance(cause, TypeError) and (
            m := re.search(r"unexpected keyword argument '(\w+)'", str(cause))
        ):
            raise ConfigError(f"{group}.{m.group(1)}", f"is not a setting of {cfg.get('_target_')}") from None
        raise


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
            return fn(*args, **kwargs)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            if job_dir is None:
                raise SystemExit(2) from None
            from dhp_torch.artifacts import write_json

            write_json(job_dir / ERROR_FILE, {"key": exc.key, "message": str(exc)})
            return None

    return wrapper


def _multirun_job_dir() -> Path | None:
    """The job's output folder in a Hydra multirun, else None (a single run, or no Hydra)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return None
    return Path(HydraConfig.get().runtime.output_dir)


def job_dirname(overrides: str, limit: int = 120) -> str:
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


def _register_resolvers() -> None:
    from omegaconf import OmegaConf

    OmegaConf.register_new_resolver("dirname", job_dirname, replace=True)


_register_resolvers()
