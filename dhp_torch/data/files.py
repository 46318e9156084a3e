"""Reading and writing tables of columns: CSV, Parquet or NPZ, as data only.

An NPZ is opened with ``allow_pickle=False``, so nothing in a file is executed or unpickled. Every
problem with a file is one :class:`~dhp_torch.config.ConfigError` under ``plant.data`` naming the
file; whatever of the file's own text such a line quotes (a column name, a parser's message) is cut
to :data:`EXCERPT` characters, on one line.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dhp_torch.config import ConfigError
from dhp_torch.core.paths import existing_file

KEY = "plant.data"
FORMATS = (".csv", ".parquet", ".npz")
EXCERPT = 120
"""The most characters of a file's own text (a column name, a parser's message) an error line quotes."""


def excerpt(text: object, limit: int = EXCERPT) -> str:
    """``text`` on one line (newlines and control characters escaped) and cut to ``limit`` characters."""
    flat = repr(str(text))[1:-1]  # escapes \n, \t, \x00 …: one line whatever the file held
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


def names_excerpt(names: list[str], limit: int = 10) -> str:
    """The first ``limit`` column names, each an :func:`excerpt`, and how many more."""
    shown = ", ".join(excerpt(n, 40) for n in names[:limit])
    return shown + (f" … ({len(names) - limit} more)" if len(names) > limit else "")


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a CSV, Parquet or NPZ file as 1-D arrays (a 2-D NPZ array ``x`` is x1 … xn).

    Integer columns stay ``int64`` (an episode label above 2⁵³ is exact), every other column is
    float64. Refused, one line each: columns of different lengths, a name that two arrays of an NPZ
    both give (``x`` 2-D read as x1, x2 beside a 1-D ``x1``), complex numbers, dates or times, and
    anything that is not numbers.
    """
    p = existing_file(path, KEY)  # a regular file: never a folder, a device or a pipe
    where = str(p)
    suffix = p.suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(KEY, f"{where}: unknown format {suffix or '(none)'}; expected {', '.join(FORMATS)}")
    try:
        table = _npz_columns(p, where) if suffix == ".npz" else _frame_columns(p, suffix, where)
        lengths = {name: arr.shape[0] for name, arr in table.items()}
        if len(set(lengths.values())) > 1:
            first, *_ = table
            odd = next(n for n in table if lengths[n] != lengths[first])
            raise ConfigError(
                KEY,
                f"{where}: columns of different lengths: {excerpt(first, 40)!r} has {lengths[first]} rows, "
                f"{excerpt(odd, 40)!r} has {lengths[odd]} (every column is one entry per row)",
            )
        return {name: _numbers(name, arr, where) for name, arr in table.items()}
    except ConfigError:
        raise
    except Exception as exc:  # a damaged file: one line naming it
        raise ConfigError(KEY, f"{where}: cannot read it ({type(exc).__name__}: {excerpt(exc)})") from None


def _npz_columns(p: Path, where: str) -> dict[str, np.ndarray]:
    """An NPZ's arrays as columns: 1-D as they are, 2-D ``x`` as x1 … xn; a name given twice is refused."""
    with np.load(p, allow_pickle=False) as npz:  # files are data: never unpickle
        raw = {name: np.asarray(npz[name]) for name in npz.files}
    table: dict[str, np.ndarray] = {}
    origin: dict[str, str] = {}
    for name, arr in raw.items():
        label = excerpt(name, 40)
        if arr.ndim == 2:
            columns = {f"{name}{i + 1}": arr[:, i] for i in range(arr.shape[1])}
        elif arr.ndim == 1:
            columns = {name: arr}
        else:
            raise ConfigError(KEY, f"{where}: array {label!r} has {arr.ndim} dimensions (1 or 2)")
        for i, (column, values) in enumerate(columns.items()):
            read_as = (
                f"column {i + 1} of the 2-D array {label!r}" if arr.ndim == 2 else f"the 1-D array {label!r}"
            )
            if column in table:
                raise ConfigError(
                    KEY,
                    f"{where}: column {excerpt(column, 40)!r} can be read two ways: as {origin[column]} "
                    f"and as {read_as}; say which is meant by renaming one of the arrays (keep either "
                    "the 2-D array or the 1-D columns)",
                )
            table[column], origin[column] = values, read_as
    return table


def _frame_columns(p: Path, suffix: str, where: str) -> dict[str, np.ndarray]:
    """A CSV's or Parquet file's columns; a name given twice is refused (pandas would rename it)."""
    import pandas as pd

    if suffix == ".csv":
        with p.open(newline="") as fh:  # the header as written: pandas renames a repeated name x1 → x1.1
            _no_duplicates(next(csv.reader(fh), []), where)
        frame = pd.read_csv(p)
    else:
        try:
            frame = pd.read_parquet(p)
        except ImportError:
            raise ConfigError(
                KEY, f"{where}: reading Parquet needs pyarrow (pip install 'dhp_torch[data]')"
            ) from None
        _no_duplicates([str(c) for c in frame.columns], where)
    return {str(c): frame[c].to_numpy() for c in frame.columns}


def _no_duplicates(names: list[str], where: str) -> None:
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise ConfigError(
                KEY, f"{where}: column {excerpt(name, 40)!r} appears twice; each column needs its own name"
            )
        seen.add(name)


def _numbers(name: str, arr: np.ndarray, where: str) -> np.ndarray:
    """A column as int64 (integers, exactly) or float64; complex numbers, dates and text refused."""
    label = excerpt(name, 40)
    if np.iscomplexobj(arr):
        raise ConfigError(
            KEY, f"{where}: column {label!r} holds complex numbers; states and inputs are real numbers"
        )
    if arr.dtype.kind in "mM":
        raise ConfigError(
            KEY,
            f"{where}: column {label!r} holds dates or times ({arr.dtype}), not numbers; drop it, or "
            "number the steps in a column k",
        )
    if arr.dtype.kind in "iu":
        if arr.dtype.kind == "u" and arr.size and arr.max() > np.iinfo(np.int64).max:
            raise ConfigError(KEY, f"{where}: column {label!r} holds integers beyond 2⁶³ − 1")
        return arr.astype(np.int64)
    try:
        return np.asarray(arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(KEY, f"{where}: column {label!r} is not numbers") from None


def write_table(table: Mapping[str, np.ndarray], path: str | Path) -> Path:
    """Write columns as CSV, Parquet or NPZ (by the suffix), e.g. a recording made by :func:`record_plant`."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(
            "out", f"{path}: unknown format {suffix or '(none)'}; expected {', '.join(FORMATS)}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".npz":
        np.savez(path, **{k: np.asarray(v) for k, v in table.items()})
    else:
        import pandas as pd

        frame = pd.DataFrame({k: np.asarray(v) for k, v in table.items()})
        if suffix == ".csv":
            frame.to_csv(path, index=False)
        else:
            frame.to_parquet(path, index=False)
    return path
