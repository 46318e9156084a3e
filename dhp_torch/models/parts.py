"""How many linear parts a network holds: the family :data:`LINEAR_PARTS`.

A network with a linear part, F̂(X) = Lᵀ Φ(X) + (eq. (23) anchored), holds one L in the paper's form,
the member ``one``. A research variant registers its own: ``per_delay``, one L_τ per delay of the
training schedule, the tanh layer shared (``algo.critic.per_delay``, ``algo.action.per_delay``;
:mod:`dhp_torch.variants.per_delay`). A network, the pipeline, the checkpoint, the fits, the export and
the report ask the member; none asks the setting itself.

A member is a class built with ``(delays, linear)`` (the schedule's distinct delays, ``None`` for
``one``; whether the network has a linear part) and has:

- ``delays``: the delays of its blocks (``None``: one block), ``blocks``: how many L it holds;
- ``reads_delay``: whether the network needs each row's τ(k) (its Φ then differs from X, a fit's head);
- ``features(Phi, tau)``: what L multiplies, from Φ(X) ``(..., width)`` and τ(k) ``(...)``;
- ``spec()``: its entries of the network's stored spec; ``metadata()``: of an exported file's metadata;
- ``check_taus(count)``: the delays an exported file is checked at (one per check state), and
  ``check_obs(obs, taus)``: the check states as the file reads them;
- ``weighing(knows)``: the critic's weighing of eq. (28) beside an action that knows τ(k) or not
  (``None``: each state at its own τ(k), the core's);

and, on the class, ``from_per_delay(delays)``: the ``delays`` of a network's ``per_delay`` setting,
``spec_args(spec)``: the constructor arguments of a stored spec, ``network_args(algorithm, role)``: the
pipeline's arguments for the critic or the action of ``algorithm`` (checked), and ``action_note``: what
the report's table of what a controller knows adds for an action of this member.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from dhp_torch.core.registry import Family

LINEAR_PARTS: Family = Family(".per_delay")
"""The networks' linear parts, by name: ``one`` (the paper's), a research variant's ``per_delay``
(:mod:`dhp_torch.variants.per_delay`); :func:`parts_name` chooses."""


def parts_name(per_delay: object) -> str:
    """The member of :data:`LINEAR_PARTS` that a ``per_delay`` setting (as a run sets or stores it,
    ``True`` or not) names."""
    return "per_delay" if per_delay is True else "one"


def parts_of(delays: Sequence[int] | None, linear: bool):
    """The member of :data:`LINEAR_PARTS` built for a network's ``delays`` (``None``: one linear part)."""
    return LINEAR_PARTS.get(parts_name(delays is not None))(delays, linear)


@LINEAR_PARTS.register("one")
class OneLinearPart:
    """The paper's network: one linear part L, Lᵀ Φ(X), whatever the delay."""

    delays = None
    blocks = 1
    reads_delay = False
    action_note = ""

    def __init__(self, delays: Sequence[int] | None = None, linear: bool = False) -> None:
        pass

    @staticmethod
    def from_per_delay(delays: Sequence[int] | None) -> None:
        return None

    @staticmethod
    def spec_args(spec: dict) -> dict:
        return {}

    @staticmethod
    def network_args(algorithm, role: str) -> dict:
        return {}

    @staticmethod
    def features(Phi: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        return Phi

    @staticmethod
    def spec() -> dict:
        return {}

    @staticmethod
    def metadata() -> dict:
        return {}

    @staticmethod
    def check_taus(count: int) -> np.ndarray:
        return np.resize(np.asarray([0]), count)

    @staticmethod
    def check_obs(obs: np.ndarray, taus: np.ndarray) -> np.ndarray:
        return obs

    @staticmethod
    def weighing(knows: bool) -> None:
        return None


ONE = OneLinearPart()
"""The member a module without :attr:`parts` (a user's network) is taken to have."""
