"""Recorded trajectories: read and check them, make model transitions at a delay, record them.

A recording is one row per step: ``episode, k, x1 … xn, u1 … um``, x(k) the state at step k of its
episode and u(k) the input applied at k (an episode's last row may have no input). The model network
of Section 4.1 needs transitions (x(k), x(k−τ(k)), u(k), x(k+1)); :func:`transitions` makes them at a
delay schedule from the rows of one episode, and drops a row whose x(k−τ(k)) lies before its
episode's first row (the history φ of a recorded episode is not known).

Files are data: CSV, Parquet (``pip install dhp_torch[data]``) or NPZ read with
``np.load(allow_pickle=False)``; nothing in them is executed or unpickled. Every problem with a file
(missing, unreadable, missing columns, NaN/inf, ragged episodes, too short episodes, too few
transitions) is one :class:`~dhp_torch.config.ConfigError` under ``plant.data`` naming the file.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dhp_torch.config import ConfigError
from dhp_torch.constants import DTYPE
from dhp_torch.paths import existing_file

KEY = "plant.data"
FORMATS = (".csv", ".parquet", ".npz")
MIN_TRANSITIONS = 20
"""The fewest transitions a recording must give (the identification holds a share out for validation)."""
DEFAULT_COLUMNS = {"episode": "episode", "k": "k", "state": None, "input": None}
"""``plant.columns``: ``state``/``input`` null means every column ``x<i>`` / ``u<i>``, ordered by i."""


@dataclass
class Recording:
    """Recorded trajectories, sorted by (episode, k), checked.

    Attributes
    ----------
    source
        The file (or ``"env"``) the rows came from, for messages.
    episode, k
        ``(rows,)`` integer episode label and step.
    x, u
        ``(rows, n)`` states and ``(rows, m)`` inputs (NaN only on an episode's last row).
    state_names, input_names
        The columns x and u were read from.
    reward
        ``(rows,)`` the env's own reward at each row when collected from an env, else ``None``.
    """

    source: str
    episode: np.ndarray
    k: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_names: list[str]
    input_names: list[str]
    reward: np.ndarray | None = None
    starts: np.ndarray = field(init=False)
    """``(rows,)`` position of each row within its episode (0 at its first row)."""

    def __post_init__(self) -> None:
        self.starts = _positions(self.episode)

    @property
    def n(self) -> int:
        return self.x.shape[1]

    @property
    def m(self) -> int:
        return self.u.shape[1]

    @property
    def episodes(self) -> int:
        return int(np.unique(self.episode).size)

    def digest(self) -> str:
        """SHA-256 of the checked rows (episode, k, x, u): it keys a training cache by the data itself."""
        import hashlib

        h = hashlib.sha256()
        for a in (self.episode, self.k, self.x, self.u):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def summary(self) -> dict:
        """JSON-ready facts: file, rows, episodes, n, m, columns."""
        return {
            "file": self.source,
            "sha256": self.digest(),
            "rows": int(self.x.shape[0]),
            "episodes": self.episodes,
            "n": self.n,
            "m": self.m,
            "state_columns": self.state_names,
            "input_columns": self.input_names,
        }


@dataclass
class Transitions:
    """Model-network samples (x(k), x(k−τ(k)), u(k), x(k+1)), each ``(N, ·)`` float64 tensors.

    ``dropped``: the rows with a successor and an input whose x(k−τ(k)) lies before their episode's
    first row; ``rows``: the indices into the recording of the rows used (x(k) of each sample).
    """

    x: torch.Tensor
    x_del: torch.Tensor
    u: torch.Tensor
    x_next: torch.Tensor
    dropped: int
    rows: np.ndarray

    def __len__(self) -> int:
        return self.x.shape[0]

    def as_tuple(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.x, self.x_del, self.u, self.x_next


def _positions(episode: np.ndarray) -> np.ndarray:
    """Position of each row within its run of equal episode labels (rows sorted by episode)."""
    if episode.size == 0:
        return np.zeros(0, dtype=np.int64)
    first = np.r_[True, episode[1:] != episode[:-1]]
    start_index = np.maximum.accumulate(np.where(first, np.arange(episode.size), 0))
    return np.arange(episode.size) - start_index


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a CSV, Parquet or NPZ file as 1-D float arrays (a 2-D NPZ array ``x`` is x1 … xn)."""
    p = existing_file(path, KEY)
    where = f"{p}"
    suffix = p.suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(KEY, f"{where}: unknown format {suffix or '(none)'}; expected {', '.join(FORMATS)}")
    try:
        if suffix == ".npz":
            with np.load(p, allow_pickle=False) as npz:  # files are data: never unpickle
                raw = {name: np.asarray(npz[name]) for name in npz.files}
            table: dict[str, np.ndarray] = {}
            for name, arr in raw.items():
                if arr.ndim == 2:
                    table.update({f"{name}{i + 1}": arr[:, i] for i in range(arr.shape[1])})
                elif arr.ndim == 1:
                    table[name] = arr
                else:
                    raise ConfigError(KEY, f"{where}: array {name!r} has {arr.ndim} dimensions (1 or 2)")
        else:
            import pandas as pd

            if suffix == ".csv":
                frame = pd.read_csv(p)
            else:
                try:
                    frame = pd.read_parquet(p)
                except ImportError:
                    raise ConfigError(
                        KEY, f"{where}: reading Parquet needs pyarrow (pip install 'dhp_torch[data]')"
                    ) from None
            table = {str(c): frame[c].to_numpy() for c in frame.columns}
        out = {}
        for name, arr in table.items():
            try:
                out[name] = np.asarray(arr, dtype=np.float64)
            except (TypeError, ValueError):
                raise ConfigError(KEY, f"{where}: column {name!r} is not numbers") from None
        return out
    except ConfigError:
        raise
    except Exception as exc:  # a damaged file: one line naming it
        raise ConfigError(KEY, f"{where}: cannot read it ({type(exc).__name__}: {exc})") from None


def _numbered(columns: Sequence[str], prefix: str) -> list[str]:
    found = [(int(mt.group(1)), c) for c in columns if (mt := re.fullmatch(rf"{prefix}(\d+)", c))]
    return [c for _, c in sorted(found)]


def recording(
    table: Mapping[str, np.ndarray], source: str, columns: Mapping[str, Any] | None = None
) -> Recording:
    """Check a table of columns and sort it into a :class:`Recording`.

    ``columns`` maps ``episode``, ``k`` to column names and ``state``, ``input`` to lists of them
    (``None``: every ``x<i>`` / ``u<i>`` column). Checks: the columns exist; episode and k are whole
    numbers; no NaN or inf (u may be missing on an episode's last row only); k consecutive within an
    episode (no gap, no repeat).
    """
    spec = {**DEFAULT_COLUMNS, **dict(columns or {})}
    unknown = set(spec) - set(DEFAULT_COLUMNS)
    if unknown:
        raise ConfigError(
            f"plant.columns.{sorted(unknown)[0]}",
            f"is not a column setting; allowed: {', '.join(DEFAULT_COLUMNS)}",
        )
    names = list(table)
    states = list(spec["state"]) if spec["state"] is not None else _numbered(names, "x")
    inputs = list(spec["input"]) if spec["input"] is not None else _numbered(names, "u")
    need = [str(spec["episode"]), str(spec["k"]), *map(str, states), *map(str, inputs)]
    missing = [c for c in need if c not in table]
    if not states:
        missing.append("x1 (no state columns x<i>; or set plant.columns.state)")
    if not inputs:
        missing.append("u1 (no input columns u<i>; or set plant.columns.input)")
    if missing:
        raise ConfigError(KEY, f"{source}: missing columns {', '.join(missing)}; it has {', '.join(names)}")
    episode, k = table[str(spec["episode"])], table[str(spec["k"])]
    x = np.stack([table[str(c)] for c in states], axis=1)
    u = np.stack([table[str(c)] for c in inputs], axis=1)
    if x.shape[0] == 0:
        raise ConfigError(KEY, f"{source}: has no rows")
    for name, col in ((spec["episode"], episode), (spec["k"], k)):
        if not np.all(np.isfinite(col)) or np.any(col != np.round(col)):
            raise ConfigError(KEY, f"{source}: column {name!r} must hold whole numbers (no NaN)")
    episode, k = episode.astype(np.int64), k.astype(np.int64)
    order = np.lexsort((k, episode))
    episode, k, x, u = episode[order], k[order], x[order], u[order]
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
    step = np.diff(k)
    same = episode[1:] == episode[:-1]
    gap = same & (step != 1)
    if gap.any():
        i = int(np.flatnonzero(gap)[0])
        raise ConfigError(
            KEY,
            f"{source}: ragged episode {episode[i]}: k goes {k[i]} → {k[i + 1]} (k must be consecutive "
            "within an episode, each once)",
        )
    return Recording(source, episode, k, x, u, [str(c) for c in states], [str(c) for c in inputs])


def load_recording(path: str | Path, columns: Mapping[str, Any] | None = None) -> Recording:
    """:func:`read_table` then :func:`recording`: a checked recording of a file."""
    return recording(read_table(path), str(path), columns)


def transitions(
    rec: Recording, tau: Callable[[int], int] | int, min_count: int = MIN_TRANSITIONS, first: int = 0
) -> Transitions:
    """Model samples at the delay ``tau`` (an int or a schedule τ(k) of the recorded k).

    Row i gives a sample when its episode has a next row, its input is recorded and its x(k−τ(k))
    is a row of the same episode; a row whose x(k−τ(k)) lies before the episode's first row is
    dropped (counted). ``first``: use only rows at position ≥ ``first`` in their episode (the delay
    estimate compares every τ ≤ B on the same rows, ``first = B``).

    An episode too short to give one sample, or fewer than ``min_count`` samples in all, is a
    :class:`ConfigError` naming the file.
    """
    taus = (
        np.full(rec.k.shape, int(tau), dtype=np.int64)
        if isinstance(tau, int | np.integer)
        else np.array([int(tau(int(k))) for k in rec.k], dtype=np.int64)
    )
    has_next = np.r_[rec.episode[1:] == rec.episode[:-1], False] & np.isfinite(rec.u).all(1)
    inside = rec.starts >= taus
    use = has_next & inside & (rec.starts >= first)
    labels, lengths = np.unique(rec.episode, return_counts=True)
    per_episode = np.bincount(np.searchsorted(labels, rec.episode[use]), minlength=labels.size)
    if (per_episode == 0).any():
        j = int(np.flatnonzero(per_episode == 0)[0])
        need = int(taus[rec.episode == labels[j]].max()) + 2
        raise ConfigError(
            KEY,
            f"{rec.source}: episode {labels[j]} has {lengths[j]} rows; at τ={need - 2} an episode needs "
            f"at least τ+2 = {max(need, first + 2)} rows (x(k−τ) … x(k+1)) to give one transition",
        )
    count = int(use.sum())
    if count < min_count:
        raise ConfigError(
            KEY, f"{rec.source}: too few transitions: {count} at this delay, at least {min_count}"
        )
    idx = np.flatnonzero(use)
    t = lambda a: torch.as_tensor(a, dtype=DTYPE)  # noqa: E731
    return Transitions(
        x=t(rec.x[idx]),
        x_del=t(rec.x[idx - taus[idx]]),
        u=t(rec.u[idx]),
        x_next=t(rec.x[idx + 1]),
        dropped=int((has_next & ~inside).sum()),
        rows=idx,
    )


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


def to_table(rec: Recording) -> dict[str, np.ndarray]:
    """A recording as columns ``episode, k, x1 … xn, u1 … um`` (and ``reward`` if it has one)."""
    table = {"episode": rec.episode, "k": rec.k}
    table.update({f"x{i + 1}": rec.x[:, i] for i in range(rec.n)})
    table.update({f"u{i + 1}": rec.u[:, i] for i in range(rec.m)})
    if rec.reward is not None:
        table["reward"] = rec.reward
    return table


def record_plant(
    plant, delay, episodes: int, steps: int, seed: int = 0, box_x: Any = None, box_u: Any = None
) -> Recording:
    """Record a plant of equations under random inputs: what a user with a real plant would have.

    Each episode starts from a constant history φ(s) = x0 with x0 uniform in ±``box_x`` (default the
    plant's box), applies u(k) uniform in ±``box_u`` for ``steps`` steps and records x(0) … x(steps)
    (``steps + 1`` rows, the last without input). The plant's step k runs 0 … steps−1 in every
    episode (F(k), τ(k) are functions of k). All episodes are one batch (:meth:`Plant.step`).
    """
    from dhp_torch.delays import HistoryBuffer

    g = torch.Generator().manual_seed(int(seed))
    bx = plant.box_x if box_x is None else torch.as_tensor(box_x, dtype=DTYPE).expand(plant.n)
    bu = plant.box_u if box_u is None else torch.as_tensor(box_u, dtype=DTYPE).expand(plant.m)
    x0 = (2 * torch.rand(episodes, plant.n, generator=g, dtype=DTYPE) - 1) * bx
    buffer = HistoryBuffer(x0.unsqueeze(1).expand(episodes, delay.bound + 1, plant.n))
    xs, us = [buffer.current()], []
    with torch.no_grad():
        for k in range(steps):
            u = (2 * torch.rand(episodes, plant.m, generator=g, dtype=DTYPE) - 1) * bu
            x_next = plant.step(buffer.current(), buffer.delayed(delay(k)), u, torch.full((episodes,), k))
            buffer.push(x_next)
            xs.append(x_next)
            us.append(u)
    us.append(torch.full((episodes, plant.m), float("nan"), dtype=DTYPE))
    x = torch.stack(xs, 1).reshape(-1, plant.n).numpy()
    u = torch.stack(us, 1).reshape(-1, plant.m).numpy()
    episode = np.repeat(np.arange(episodes), steps + 1)
    k = np.tile(np.arange(steps + 1), episodes)
    names = [f"x{i + 1}" for i in range(plant.n)], [f"u{i + 1}" for i in range(plant.m)]
    return Recording(f"{plant.name} (recorded)", episode, k, x, u, *names)


def collect_env(env, samples: int, seed: int = 0, box: Any = None, steps: int | None = None) -> Recording:
    """Roll a Gymnasium env out under random inputs into a :class:`Recording` (``from_env``'s data).

    The observation must be x(k) itself (``(n,)``). Inputs are uniform in the action box (or in
    ±``box``, clipped to the action box); episodes start from the env's own resets, the first with
    ``env.reset(seed=seed)``, the next with ``env.reset()`` (the env's generator goes on), and end at
    its termination or truncation or after ``steps`` steps. Collection stops once ``samples`` steps
    are recorded. The env's reward is kept beside each row.
    """
    import gymnasium as gym

    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ConfigError("env", f"needs a Box action space (continuous u), got {type(space).__name__}")
    lo, hi = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
    if box is not None:
        half = np.broadcast_to(np.asarray(box, dtype=np.float64), lo.shape)
        lo, hi = np.maximum(lo, -half), np.minimum(hi, half)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ConfigError(
            "box", "the action space is unbounded: give box= (the half-width of the random inputs)"
        )
    rng = np.random.default_rng(seed)
    space_shape = space.shape
    rows: dict[str, list] = {"episode": [], "k": [], "x": [], "u": [], "reward": []}
    obs, _ = env.reset(seed=int(seed))
    n = np.asarray(obs).size
    episode, k, total = 0, 0, 0
    while True:
        x = np.asarray(obs, dtype=np.float64).reshape(-1)
        if x.size != n:
            raise ConfigError("env", f"the observation must be x(k) of {n} numbers, got {x.size}")
        stop = total >= samples
        if stop:
            u = np.full(lo.size, np.nan)
            r = np.nan
        else:
            action = rng.uniform(lo, hi).reshape(space_shape).astype(space.dtype)
            u = action.astype(np.float64).reshape(-1)  # the u the env applies, in its dtype
            obs, r, terminated, truncated, _ = env.step(action)
            total += 1
        rows["episode"].append(episode)
        rows["k"].append(k)
        rows["x"].append(x)
        rows["u"].append(u)
        rows["reward"].append(r)
        if stop:
            break
        k += 1
        if terminated or truncated or (steps is not None and k >= steps):
            x_last = np.asarray(obs, dtype=np.float64).reshape(-1)
            for key, v in (("episode", episode), ("k", k), ("x", x_last), ("u", np.full(lo.size, np.nan))):
                rows[key].append(v)
            rows["reward"].append(np.nan)
            if not np.all(np.isfinite(x_last)):  # a diverged episode: its last state is no data
                for key in rows:
                    rows[key].pop()
                rows["u"][-1] = np.full(lo.size, np.nan)
            episode, k = episode + 1, 0
            if total >= samples:
                break
            obs, _ = env.reset()
    x, u = np.array(rows["x"]), np.array(rows["u"])
    names = [f"x{i + 1}" for i in range(x.shape[1])], [f"u{i + 1}" for i in range(u.shape[1])]
    table = {
        "episode": np.array(rows["episode"], dtype=np.float64),
        "k": np.array(rows["k"], dtype=np.float64),
    }
    table.update({a: x[:, i] for i, a in enumerate(names[0])})
    table.update({a: u[:, i] for i, a in enumerate(names[1])})
    rec = recording(table, f"env {(getattr(env, 'spec', None) and env.spec.id) or type(env).__name__}")
    rec.reward = np.array(rows["reward"], dtype=np.float64)[np.lexsort((rows["k"], rows["episode"]))]
    return rec


PLANT_SETTINGS = ("x0", "Q", "R", "gamma2", "horizon", "history", "simulator", "name", "plant_box")
"""Settings of :func:`from_env` that belong to the plant (the cost (2), φ, the horizon, a simulator)."""


def from_env(
    cls,
    env,
    delay=2,
    *,
    seed: int = 0,
    box: Any = None,
    samples: int = 10_000,
    steps: int | None = None,
    **settings: Any,
):
    """``DHP.from_env(env, …)``: collect random-input trajectories of ``env``, then train as on recorded data.

    Parameters
    ----------
    cls
        :class:`~dhp_torch.api.DHP` or :class:`~dhp_torch.api.HDP`.
    env
        A Gymnasium env whose observation is x(k) ``(n,)`` and whose action is u(k) in a Box.
    delay
        The training delay: an int τ, ``"estimate"`` (chosen from the collected data), or any
        delay spec of :class:`~dhp_torch.api.ADPAgent`.
    seed
        Seeds the env's first reset, the random inputs, and the training.
    box
        Half-width of the random inputs (default the action box).
    samples
        Steps collected (each gives at most one transition).
    steps
        Steps per episode at most (default: until the env ends the episode).
    **settings
        ``x0``, ``Q``, ``R``, ``gamma2`` (defaults I, I, 0.1: the cost U of eq. (2) the controller is
        trained on), ``horizon``, ``history``, ``simulator``, ``name`` and ``plant_box`` (the operating
        box ``{x, u}`` of training and verification, ``plant.box``; default the data's range) of the
        plant; everything else is a setting of the agent (``i_max=10``, ``algo.uncertainty="ensemble"``).
    """
    from dhp_torch.config import integer
    from dhp_torch.plants.from_data import DataPlant

    samples = integer(samples, "samples", minimum=MIN_TRANSITIONS)
    if steps is not None:
        steps = integer(steps, "steps", minimum=1)
    plant_settings = {k: settings.pop(k) for k in PLANT_SETTINGS if k in settings}
    plant_settings.setdefault("name", "from_env")
    if "plant_box" in plant_settings:
        plant_settings["box"] = plant_settings.pop("plant_box")
    rec = collect_env(env, samples, seed=seed, box=box, steps=steps)
    plant = DataPlant(rec, **plant_settings)
    return cls(plant, delay, seed=seed, **settings)
