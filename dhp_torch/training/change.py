"""The iteration's change criterion: ‖critic_{i+1} − critic_i‖ on a fixed set of states.

The set is drawn once in the operating box (``trainer.eval_states`` states, every member from its own
stream), so that the change measures the iteration, not the sampling. A phase-aware run's set is
clocked (:mod:`dhp_torch.variants.phase`) once the identification has given its ω (:meth:`CriticChange.bind`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.sampling import BoxStates
from dhp_torch.models.fits import weighted_mse
from dhp_torch.models.networks import CriticNet, at_delay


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
        self.inputs: torch.Tensor | None = None
        self.tau: torch.Tensor | None = None

    def bind(self, view) -> None:
        """The fixed states as the critic's inputs under ``view`` (one whose entries carry columns beside
        the state holds what they need: a phase-aware view its ω)."""
        if view.clock:
            self.states.bind_clock(view.omega)
        states = self.states.sample()
        self.inputs, self.tau = view.critic_input(states.window), states.tau

    def __call__(self, critic: CriticNet, critic_i: CriticNet | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(change, relative change) of ``critic`` from ``critic_i`` (``None``: V_0 = 0), ``(members,)``."""
        if self.inputs is None:
            raise ValueError("the change criterion's states are not bound to the view yet (bind)")
        with torch.no_grad():
            new = at_delay(critic, self.inputs, self.tau)
            old = torch.zeros_like(new) if critic_i is None else at_delay(critic_i, self.inputs, self.tau)
        ones = torch.ones(new.shape[:-1], dtype=new.dtype)
        change = weighted_mse(new, old, ones).sqrt()
        scale = weighted_mse(new, torch.zeros_like(new), ones).sqrt()
        return change, torch.where(scale > 0, change / scale, torch.full_like(change, math.inf))
