"""Checking a table's columns and sorting its rows into a :class:`~dhp_torch.data.recording.Recording`.

What is refused, each one :class:`~dhp_torch.config.ConfigError` naming the file or the key
(``plant.data``, ``plant.columns.*``): missing columns, a column named twice in ``plant.columns`` or
used both as the step and as a state, two columns that both read as state i (``x1`` and ``x01``),
more than :data:`MAX_STATES` states or :data:`MAX_INPUTS` inputs, episode labels or steps that are
not whole numbers or reach 2⁵³ as floating-point numbers (float64 holds no larger integer
exactly: two episodes would merge), NaN or inf (u may be missing on an episode's last row only),
k not consecutive within an episode, and a state or an input that never changes.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dhp_torch.config import ConfigError
from dhp_torch.data.files import KEY, excerpt, names_excerpt, read_table
from dhp_torch.data.recording import Recording

DEFAULT_COLUMNS = {"episode": "episode", "k": "k", "state": None, "input": None}
"""``plant.columns``: ``state``/``input`` null means every column ``x<i>`` / ``u<i>``, ordered by i."""
MAX_STATES = 100
"""The most state columns n a recording may have: the model network reads 2n + m numbers and the
critic's and action's sizes grow with n (the paper's plants have n ≤ 3)."""
MAX_INPUTS = 100
"""The most input columns m a recording may have."""
EXACT_FLOAT = 2**53
"""Below this magnitude float64 holds every integer exactly; at 2⁵³ it cannot tell 2⁵³ from 2⁵³ + 1."""


def _names(value: Any, key: str) -> list[str] | None:
    """``plant.columns.state``/``input``: null, a column name, or a list of them."""
    if value is None:
        return None
    if isinstance(value, str):
        return [value]  # one column: state=x1 means [x1]
    if isinstance(value, Sequence) or type(value).__name__ == "ListConfig":
        names = list(value)
        if names and all(isinstance(c, str) for c in names):
            return names
    raise ConfigError(key, f"expected a column name or a non-empty list of them, got {excerpt(value)}")


def _numbered(columns: Sequence[str], prefix: str, key: str) -> list[str]:
    """Every column ``<prefix><i>``, ordered by i; two that read as the same i are refused."""
    found: dict[int, str] = {}
    for c in columns:
        if mt := re.fullmatch(rf"{prefix}(\d+)", c):
            i = int(mt.group(1))
            if i in found:
                raise ConfigError(
                    key,
                    f"columns {found[i]!r} and {c!r} both read as {prefix}{i}; say which is meant: "
                    f"{key}=[…] names the columns in order",
                )
            found[i] = c
    return [found[i] for i in sorted(found)]


def _whole(col: np.ndarray, name: str, source: str) -> np.ndarray:
    """An episode or step column as exact int64: integers as they are, floats only if whole and ≤ 2⁵³."""
    if col.dtype.kind in "iu":
        return col.astype(np.int64)
    if not np.all(np.isfinite(col)) or np.any(col != np.round(col)):
        raise ConfigError(KEY, f"{source}: column {name!r} must hold whole numbers (no NaN)")
    if col.size and np.abs(col).max() >= EXACT_FLOAT:
        raise ConfigError(
            KEY,
            f"{source}: column {name!r} holds floating-point numbers of 2⁵³ = {EXACT_FLOAT} or more, where "
            "float64 cannot tell two integers apart (two episodes would merge); store it as integers",
        )
    return col.astype(np.int64)


def recording(
    table: Mapping[str, np.ndarray], source: str, columns: Mapping[str, Any] | None = None
) -> Recording:
    """Check a table of columns and sort it into a :class:`Recording` (the checks: module docstring).

    ``columns`` maps ``episode``, ``k`` to column names and ``state``, ``input`` to a name or a list
    of them (``None``: every ``x<i>`` / ``u<i>`` column).
    """
    if columns is not None and not isinstance(columns, Mapping):
        raise ConfigError(
            "plant.columns", f"expected {{episode, k, state, input}} (a mapping), got {excerpt(columns)}"
        )
    spec = {**DEFAULT_COLUMNS, **dict(columns or {})}
    unknown = set(spec) - set(DEFAULT_COLUMNS)
    if unknown:
        raise ConfigError(
            f"plant.columns.{sorted(unknown)[0]}",
            f"is not a column setting; allowed: {', '.join(DEFAULT_COLUMNS)}",
        )
    for role in ("episode", "k"):
        if not isinstance(spec[role], str):
            raise ConfigError(f"plant.columns.{role}", f"expected one column name, got {excerpt(spec[role])}")
    names = list(table)
    states = _names(spec["state"], "plant.columns.state") or _numbered(names, "x", "plant.columns.state")
    inputs = _names(spec["input"], "plant.columns.input") or _numbered(names, "u", "plant.columns.input")
    _distinct(spec["episode"], spec["k"], states, inputs)
    for what, cols, most in (("state", states, MAX_STATES), ("input", inputs, MAX_INPUTS)):
        if len(cols) > most:
            raise ConfigError(
                f"plant.columns.{what}",
                f"{source} has {len(cols)} {what} columns; at most {most} are supported",
            )
    need = [spec["episode"], spec["k"], *states, *inputs]
    missing = [excerpt(c, 40) for c in need if c not in table]
    if not states:
        missing.append("x1 (no state columns x<i>; or set plant.columns.state)")
    if not inputs:
        missing.append("u1 (no input columns u<i>; or set plant.columns.input)")
    if missing:
        raise ConfigError(
            KEY, f"{source}: missing columns {', '.join(missing)}; it has {names_excerpt(names)}"
        )
    episode = _whole(table[spec["episode"]], spec["episode"], source)
    k = _whole(table[spec["k"]], spec["k"], source)
    x = np.stack([np.asarray(table[c], dtype=np.float64) for c in states], axis=1)
    u = np.stack([np.asarray(table[c], dtype=np.float64) for c in inputs], axis=1)
    if x.shape[0] == 0:
        raise ConfigError(KEY, f"{source}: has no rows")
    order = np.lexsort((k, episode))
    episode, k, x, u = episode[order], k[order], x[order], u[order]
    _finite_and_consecutive(episode, k, x, u, source)
    _varying(x, states, "state", source)
    _varying(u, inputs, "input", source)
    return Recording(source, episode, k, x, u, states, inputs)


def _distinct(episode: str, k: str, states: list[str], inputs: list[str]) -> None:
    """No column plays two parts (the episode, the step, a state, an input)."""
    seen: dict[str, str] = {}
    for role, cols in (("episode", [episode]), ("k", [k]), ("state", states), ("input", inputs)):
        for c in cols:
            if c in seen:
                parts = "twice as a " + role if seen[c] == role else f"as the {seen[c]} and as the {role}"
                raise ConfigError(
                    f"plant.columns.{role}",
                    f"column {excerpt(c, 40)!r} is used {parts}; each column is one thing",
                )
            seen[c] = role


def _finite_and_consecutive(
    episode: np.ndarray, k: np.ndarray, x: np.ndarray, u: np.ndarray, source: str
) -> None:
    bad = ~np.isfinite(x).all(1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ConfigError(
            KEY,
            f"{source}: NaN or inf in the states ({bad.sum()} rows; first: episode {episode[i]}, k={k[i]})",
        )
    last = np.r_[episode[1:] != episode[:-1], True]
    bad_u = ~np.isfinite(u).all(1) & ~last
    if bad_u.any() or np.isinf(u).any():
        i = int(np.flatnonzero(bad_u | np.isinf(u).any(1))[0])
        raise ConfigError(
            KEY,
            f"{source}: NaN or inf in the inputs (first: episode {episode[i]}, k={k[i]}); only an "
            "episode's last row may have no input",
        )
    gap = (episode[1:] == episode[:-1]) & (np.diff(k) != 1)
    if gap.any():
        i = int(np.flatnonzero(gap)[0])
        raise ConfigError(
            KEY,
            f"{source}: ragged episode {episode[i]}: k goes {k[i]} → {k[i + 1]} (k must be consecutive "
            "within an episode, each once)",
        )


def _varying(values: np.ndarray, names: list[str], what: str, source: str) -> None:
    """A state or input with one value on every row tells the model nothing (and has no scale)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN input column: refused as constant
        high, low = np.nanmax(values, 0), np.nanmin(values, 0)
    for name, s, v in zip(names, high - low, high, strict=True):
        if not s > 0:
            raise ConfigError(
                KEY,
                f"{source}: the {what} column {excerpt(name, 40)!r} is constant ({v:g} on every row): "
                f"the data cannot show how it moves or acts; drop it (plant.columns.{what}) or record "
                "where it changes",
            )


def load_recording(path: str | Path, columns: Mapping[str, Any] | None = None) -> Recording:
    """:func:`read_table` then :func:`recording`: a checked recording of a file."""
    return recording(read_table(path), str(path), columns)
