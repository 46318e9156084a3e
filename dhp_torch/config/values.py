"""The checks of a config value a user writes: numbers, integers, options, matrices, seeds, sizes.

Each returns the value as the code uses it, or raises :class:`ConfigError` with one line that names
the key and says what is allowed.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from dhp_torch.core.constants import DTYPE
from dhp_torch.core.errors import ConfigError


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
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    return value
