"""Recorded trajectories and the model transitions made from them at a delay.

A recording is one row per step: ``episode, k, x1 … xn, u1 … um``, x(k) the state at step k of its
episode and u(k) the input applied at k (an episode's last row may have no input). The model network
of Section 4.1 needs transitions (x(k), x(k−τ(k)), u(k), x(k+1)); :func:`transitions` makes them at a
delay schedule from the rows of one episode, and drops a row whose x(k−τ(k)) lies before its
episode's first row (the history φ of a recorded episode is not known).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from dhp_torch.config import ConfigError
from dhp_torch.core.constants import DTYPE
from dhp_torch.data.files import KEY

MIN_TRANSITIONS = 20
"""The fewest transitions a recording must give (the identification holds a share out for validation)."""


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

    def radius(self) -> torch.Tensor:
        """max(‖x(k)‖∞, ‖x(k−τ)‖∞) of every sample, ``(N,)``."""
        return torch.maximum(self.x.abs().amax(1), self.x_del.abs().amax(1))

    def within(self, near: float) -> Transitions:
        """The samples whose x(k) and x(k−τ) lie within ±``near`` (``rows`` and ``dropped`` kept apace)."""
        keep = self.radius() <= near
        x, x_del, u, x_next = (t[keep] for t in self.as_tuple())
        return Transitions(x, x_del, u, x_next, self.dropped, self.rows[keep.numpy()])


def _positions(episode: np.ndarray) -> np.ndarray:
    """Position of each row within its run of equal episode labels (rows sorted by episode)."""
    if episode.size == 0:
        return np.zeros(0, dtype=np.int64)
    first = np.r_[True, episode[1:] != episode[:-1]]
    start_index = np.maximum.accumulate(np.where(first, np.arange(episode.size), 0))
    return np.arange(episode.size) - start_index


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


def to_table(rec: Recording) -> dict[str, np.ndarray]:
    """A recording as columns ``episode, k, x1 … xn, u1 … um`` (and ``reward`` if it has one)."""
    table = {"episode": rec.episode, "k": rec.k}
    table.update({f"x{i + 1}": rec.x[:, i] for i in range(rec.n)})
    table.update({f"u{i + 1}": rec.u[:, i] for i in range(rec.m)})
    if rec.reward is not None:
        table["reward"] = rec.reward
    return table
