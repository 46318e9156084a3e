"""Atomic writes of run artifacts: a file is either absent, or complete (tmp file + os.replace).

Files and folders are created with the user's umask (0644 and 0755 under umask 022), as ``open``
and ``mkdir`` would: the temporary file is opened with mode 0666 and the kernel applies the umask,
unlike :func:`tempfile.mkstemp`, which always creates 0600.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
import secrets
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dhp_torch.core.errors import ConfigError


def _unique(parent: Path, prefix: str, suffix: str, create: Callable[[Path], None]) -> Path:
    """Create a new entry ``parent/prefix<random>suffix`` with ``create``, retrying on a name clash."""
    for _ in range(100):
        path = parent / f"{prefix}{secrets.token_hex(6)}{suffix}"
        try:
            create(path)
        except FileExistsError:
            continue
        return path
    raise FileExistsError(f"no free temporary name {prefix}*{suffix} in {parent}")


def temp_dir(parent: str | Path, prefix: str) -> Path:
    """A new empty folder in ``parent``, mode 0777 less the umask (``tempfile.mkdtemp`` gives 0700)."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    return _unique(parent, prefix, "", lambda p: p.mkdir(mode=0o777))


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then move it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
    tmp = _unique(path.parent, f".{path.name}.", path.suffix, lambda p: os.close(os.open(p, flags, 0o666)))
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: str | Path, data: dict) -> Path:
    """JSON with NaN/inf written as null (strict JSON)."""
    return write_text(path, json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


def read_json(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())


def write_csv(path: str | Path, header: Sequence[str], rows: np.ndarray | Sequence[Sequence]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([_fmt(v) for v in row])
    return write_text(path, buf.getvalue())


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure atomically; a pyplot-managed figure is also closed.

    A :class:`matplotlib.figure.Figure` made without pyplot (as in :mod:`dhp_torch.analysis.figures`)
    renders through Agg here without touching the selected backend.
    """
    try:
        return atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, format=Path(path).suffix[1:]))
    finally:
        if getattr(fig.canvas, "manager", None) is not None:  # made by pyplot: release it there
            import matplotlib.pyplot as plt

            plt.close(fig)


RESULT_FILES = (
    "metrics.json",
    "trajectory.csv",
    "states.png",
    "delay.png",
    "analysis.json",
    "analysis.png",
    "analysis.md",
)
"""What an evaluation writes; ``metrics.json`` last, so that its presence means the run is complete."""
TRAINING_FILES = ("networks.pt", "model.pt", "training.json", "run_config.json", "source.json", "resume.pt")
"""What a training writes; an earlier training's are stale once a new one starts in the same folder."""
VIEWS_DIR = "views"
"""Where a run that trains both views keeps each view's own run folder (:mod:`dhp_torch.pipeline.views`):
part of that run, never a job of its own."""
LOCK_FILE = ".lock"
_HELD: dict[Path, list] = {}  # run folder → [its open lock file, depth]: the locks this process holds


class RunLock:
    """An exclusive, non-blocking lock on a run folder (``fcntl.flock`` on ``<folder>/.lock``).

    Two trainings writing into one folder would interleave their checkpoints; the second is refused
    in one line instead. The lock goes with the process (a killed run leaves no stale lock). Within
    one process it is reentrant: the app holds the folder from a run's first write to its last (the
    provenance stamp of metrics.json), and the stages inside take it again without a conflict with
    themselves (``flock`` alone would refuse a second open file of the same process). Use it as a
    context manager or call :meth:`release`.
    """

    def __init__(self, folder: str | Path, key: str = "hydra.run.dir") -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder.resolve()
        self._released = False
        if self.folder in _HELD:
            _HELD[self.folder][1] += 1
            return
        holder = folder / LOCK_FILE
        fh = open(holder, "a")  # held until the last release()
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            problem = f"another run is writing into {folder} (it holds {holder}); wait, or use another folder"
            raise ConfigError(key, problem) from None
        _HELD[self.folder] = [fh, 1]

    def release(self) -> None:
        if self._released:
            return
        self._released = True
        entry = _HELD[self.folder]
        entry[1] -= 1
        if entry[1] == 0:
            del _HELD[self.folder]
            entry[0].close()  # closing drops the flock

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def begin_run(folder: str | Path, fresh: bool, trains: bool = True) -> None:
    """Mark a run folder incomplete before a run writes anything else into it.

    Every result of an earlier evaluation is removed (``metrics.json`` first), so that a run killed
    before it ends never leaves an earlier run's numbers standing beside its own files. A ``fresh``
    run (not a resume) also removes the earlier training's files and, when it ``trains`` (not a
    classical design, which trains nothing), writes ``training.json`` with ``status: running`` at
    once, so that the folder says "incomplete" from the first moment.
    """
    folder = Path(folder)
    for name in RESULT_FILES:
        (folder / name).unlink(missing_ok=True)
    if fresh:
        for name in TRAINING_FILES:
            (folder / name).unlink(missing_ok=True)
        if trains:
            write_json(folder / "training.json", {"status": "running", "iterations": 0})
