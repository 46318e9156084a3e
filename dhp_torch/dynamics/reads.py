"""What the window view's action reads beside z(k): ``algo.action_delayed``.

The window view (:class:`~dhp_torch.dynamics.state.WindowState`) asks the member of
:data:`ACTION_READS` its ``delayed`` names for its action's input and record, and the algorithms, the
analysis, ``predict`` and the export ask it too: the core's ``plain`` reads z(k) alone, the research
variant ``delayed`` (:mod:`dhp_torch.variants.delayed`) also x(k−τ(k)).
"""

from __future__ import annotations

import torch

from dhp_torch.core.registry import Family

__all__ = ["ACTION_READS", "PlainReads", "reads_of"]

ACTION_READS: Family = Family("algo.action_delayed")
"""What the window view's action reads beside z(k), by name: the core's ``plain`` nothing, a research
variant's ``delayed`` (``algo.action_delayed``) also x(k−τ(k)) (:mod:`dhp_torch.variants.delayed`);
:func:`reads_of` chooses. A member has

- ``width(view)``: the action's inputs beside z(k), and ``action_input(view, z, x_del)``: its input
  from z(k) flattened and x(k−τ(k)); ``info()``: the view's fields for a checkpoint;
- ``knows_delay``: whether the action knows τ(k) at run time (eq. (28) per state's τ(k));
- ``gains(action, view, n, taus)``: the analysis's linearised gains if they depend on τ (``None``: one
  gain);
- ``lqr_start()``: the reason the LQR start cannot serve the view (``None``: it can);
- ``split(x, x_del, L, n)``: an input of ``predict`` as (its z(k) part, x(k−τ(k)) appended or
  ``x_del``), and ``delayed_of(window, x_del, n)``: x(k−τ(k)) of each window, checked (or what
  stands for it where it is unread); ``flat_delayed(obs, window, L, n)``: the same of an exported
  file's flat observations ``(batch, ·)`` (traced: no check); ``words(window)``: their layout in words."""


def reads_of(delayed: bool):
    """The member of :data:`ACTION_READS` for a window view's ``delayed`` (``algo.action_delayed``)."""
    return ACTION_READS.get("delayed" if delayed else "plain")


@ACTION_READS.register("plain")
class PlainReads:
    """The window view's action reads z(k) alone (the paper's view reads x(k−τ(k)) as its own input)."""

    knows_delay = False

    @staticmethod
    def width(view) -> int:
        return 0

    @staticmethod
    def action_input(view, z: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        return z

    @staticmethod
    def info() -> dict:
        return {}

    @staticmethod
    def gains(action, view, n: int, taus: list[int]) -> None:
        return None

    @staticmethod
    def lqr_start() -> None:
        return None

    @staticmethod
    def split(x: torch.Tensor, x_del, L: int, n: int):
        return x, x_del

    @staticmethod
    def delayed_of(window: torch.Tensor, x_del, n: int) -> torch.Tensor:
        return window[..., 0, :]  # unread by the window view

    @staticmethod
    def flat_delayed(obs: torch.Tensor, window: torch.Tensor, L: int, n: int) -> torch.Tensor:
        return window[:, 0]

    @staticmethod
    def words(window: str) -> str:
        return f"[{window}] newest first"
