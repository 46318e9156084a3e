"""The window action that also reads x(k−τ(k)): ``algo.action_delayed=true``.

With it the window view's action reads [z(k), x(k−τ(k))]: the window and the state the delay picks from
it, so it knows τ(k) at run time as the paper's action does, and one controller serving several delays
can let its gain on the window depend on the delay through the delayed block (u = K z + M x(k−τ)); the
critic still sees z alone. :class:`DelayedReads` is the member ``delayed`` of
:data:`~dhp_torch.dynamics.reads.ACTION_READS`: the action's input, the analysis's gain per delay, the
refused LQR start, and the flat input of ``predict`` and of an exported file, which end with x(k−τ(k)).
"""

from __future__ import annotations

import numpy as np
import torch

from dhp_torch.analysis.closed_loop import linearize
from dhp_torch.dynamics.reads import ACTION_READS
from dhp_torch.dynamics.state import StateView


@ACTION_READS.register("delayed")
class DelayedReads:
    """The window action reads x(k−τ(k)) beside z(k)."""

    knows_delay = True

    @staticmethod
    def width(view: StateView) -> int:
        """x(k−τ(k))'s n inputs."""
        return view.n

    @staticmethod
    def action_input(view: StateView, z: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        """[z(k), x(k−τ(k))] (the state part of a clocked x(k−τ(k)))."""
        return torch.cat((z, view.physical(x_del)), dim=-1)

    @staticmethod
    def info() -> dict:
        return {"delayed": True}

    @staticmethod
    def gains(action, view: StateView, n: int, taus: list[int]) -> dict:
        """A gain per delay: x(k−τ) is a different entry of z for each τ."""
        return {t: linearize(action, view, n, t) for t in taus}

    @staticmethod
    def lqr_start() -> str:
        """The delay-augmented LQR's gain acts on z(k) alone."""
        return "is for the window view's plain action (not algo.phase, not algo.action_delayed)"

    @staticmethod
    def split(x: torch.Tensor, x_del, L: int, n: int):
        """[z(k), x(k−τ(k))] ``((L+1)·n,)`` split, unless ``x_del`` came beside z(k)."""
        if x_del is not None:
            return x, x_del
        if x.shape[-1] != (L + 1) * n:
            want = f"[z(k), x(k−τ(k))] of {(L + 1) * n} entries, or z(k) and x_del"
            raise ValueError(f"the window view with the delayed state reads {want}, got {tuple(x.shape)}")
        return x[..., : L * n], x[..., L * n :]

    @staticmethod
    def delayed_of(window: torch.Tensor, x_del, n: int) -> torch.Tensor:
        """x(k−τ(k)) of each window, ``(n,)`` per state."""
        x_del = torch.as_tensor(np.asarray(x_del, dtype=np.float64))
        if tuple(x_del.shape) != (*window.shape[:-2], n):
            shapes = f"{tuple(window.shape)}, {tuple(x_del.shape)}"
            raise ValueError(f"x_del must be x(k−τ(k)) of each window, (n={n},) per state, got {shapes}")
        return x_del

    @staticmethod
    def flat_delayed(obs: torch.Tensor, window: torch.Tensor, L: int, n: int) -> torch.Tensor:
        """x(k−τ(k)) after the window in an exported file's observations ``(batch, (L+1)·n)``."""
        return obs[:, L * n :]

    @staticmethod
    def words(window: str) -> str:
        return f"[{window}, x(k-tau(k))] newest first, then the delayed state"
