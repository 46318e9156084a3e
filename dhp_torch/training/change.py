"""The iteration's change criterion: ‖critic_{i+1} − critic_i‖ on a fixed set of states.

The set is drawn once in the operating box (``trainer.eval_states`` states, every member from its own
stream), so that the change measures the iteration, not the sampling. A phase-aware run's set is
clocked (:mod:`dhp_torch.variants.phase`) once the identification has given its ω (:meth:`CriticChange.bind`).
:meth:`CriticChange.where` says where on the set the last change was, for a member that stops at
i_max: a critic that still moves only near the box's edge, where the closed loop from φ need not go,
is not one that moves everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.sampling import BoxStates
from dhp_torch.models.fits import weighted_mse
from dhp_torch.models.networks import CriticNet, at_delay

WHERE_SHARE = 0.1
"""The share of the change's states :meth:`CriticChange.where` names: those with the largest terms."""


class CriticChange:
    """Per member (‖critic_{i+1} − critic_i‖, the same relative to ‖critic_{i+1}‖), RMS over the set."""

    def __init__(
        self,
        box_x: torch.Tensor,
        L: int,
        delay: DelaySchedule,
        count: int,
        generators: Sequence[torch.Generator],
        phased: bool = False,
    ) -> None:
        self.states = BoxStates(box_x, L, delay, count, generators, phased=phased)
        self.states.prepare()  # drawn now, in the members' streams; clocked once ω is known
        self.box_x = box_x
        self.inputs: torch.Tensor | None = None
        self.tau: torch.Tensor | None = None
        self.x: torch.Tensor | None = None  # (members, count, n): x(k) of each state
        self.terms: torch.Tensor | None = None  # (members, count): ‖Δλ‖² of each state at the last call

    def bind(self, view) -> None:
        """The fixed states as the critic's inputs under ``view`` (one whose entries carry columns beside
        the state holds what they need: a phase-aware view its ω)."""
        if view.clock:
            self.states.bind_clock(view.omega)
        states = self.states.sample()
        self.inputs, self.tau = view.critic_input(states.window), states.tau
        self.x = states.window[..., 0, : self.box_x.numel()]  # x(k): the window is newest first

    def __call__(self, critic: CriticNet, critic_i: CriticNet | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(change, relative change) of ``critic`` from ``critic_i`` (``None``: V_0 = 0), ``(members,)``."""
        if self.inputs is None:
            raise ValueError("the change criterion's states are not bound to the view yet (bind)")
        with torch.no_grad():
            new = at_delay(critic, self.inputs, self.tau)
            old = torch.zeros_like(new) if critic_i is None else at_delay(critic_i, self.inputs, self.tau)
        ones = torch.ones(new.shape[:-1], dtype=new.dtype)
        self.terms = ((new - old) ** 2).sum(-1)
        change = weighted_mse(new, old, ones).sqrt()
        scale = weighted_mse(new, torch.zeros_like(new), ones).sqrt()
        return change, torch.where(scale > 0, change / scale, torch.full_like(change, math.inf))

    def where(self, member: int, share: float = WHERE_SHARE) -> str:
        """Where ``member``'s last change was on the set: the part of Σ‖Δλ‖² that the ``share`` of the
        states with the largest terms carry, the x(k) of the largest, and how far out in the box those
        states lie (max_i |x_i| / box_i, their mean beside the whole set's); ``""`` before any change."""
        if self.terms is None or self.x is None:
            return ""
        terms, x = self.terms[member], self.x[member]
        reach = (x.abs() / self.box_x).amax(-1)
        top = torch.topk(terms, max(1, round(share * terms.numel()))).indices
        total = float(terms.sum())
        part = float(terms[top].sum()) / total if total > 0 else 0.0
        at = ", ".join(f"{v:.2f}" for v in x[top[0]].tolist())
        return (
            f"{part:.0%} of the last change is on the {len(top)} of its {terms.numel()} states where it "
            f"is largest (the largest at x(k) = [{at}]), which lie at {float(reach[top].mean()):.2f} of "
            f"the box on average (all: {float(reach.mean()):.2f})"
        )
