"""The clock outside the training loop: what a phase-aware run refuses, how its model plant, analysis
and exported action read the clock (:mod:`dhp_torch.variants.phase`).

:class:`ClockDeployment` holds the parts of the member ``clock`` of
:data:`~dhp_torch.dynamics.state.COLUMNS` that the core asks for around the training: the networks'
harmonics, the checkpoint's model, the model plant's clock of step k, the refusals (a costate of x(k),
the LQR start, samples without a period), the growth rate of the time-varying loop, and the exported
file's clock input c(k) = [cos ωk, sin ωk] with its metadata and check.
"""

from __future__ import annotations

import numpy as np
import torch

from dhp_torch.analysis.closed_loop import phase_growth
from dhp_torch.core.constants import PHASE_GROWTH_STEPS
from dhp_torch.core.errors import ConfigError
from dhp_torch.core.labels import COLUMN_LABELS
from dhp_torch.dynamics.clock import CLOCK, at_steps, per_row
from dhp_torch.dynamics.state import StateView
from dhp_torch.models.identification import check_period
from dhp_torch.models.networks import ModelNet

CHECK_STEPS = 8
"""A phase-aware file is checked at the steps k = 0, 37, 74, …: the check states split among them."""
CHECK_STRIDE = 37
"""The steps between two of :data:`CHECK_STEPS`."""


class ClockDeployment:
    """The clock member's parts around the training (module docstring); all static."""

    @staticmethod
    def network_args(view: StateView) -> dict:
        """Phase-aware networks: the view's harmonics."""
        return {"phase": view.phase}

    @staticmethod
    def check_model(view: StateView, model, checkpoint: str) -> None:
        """A checkpoint's model must read the clock of the view's harmonics."""
        have = getattr(model, "phase", 0)
        if model.columns is not view.columns or have != view.phase:
            raise ConfigError(
                "model.checkpoint",
                f"{checkpoint} holds a model with algo.phase={have}; this run has "
                f"algo.phase={view.phase} (the model must read the clock exactly when the run does)",
            )

    @staticmethod
    def model_states(model: ModelNet, x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """x with the clock of step k at the model's ω (its own successor clock is dropped)."""
        if model.omega is None:
            return x
        return torch.cat((x, at_steps(per_row(model.omega, x.shape[0]), k)), dim=-1)

    @staticmethod
    def check_linear(model: ModelNet) -> None:
        """A phase-aware model has one linearisation per step (``ModelPlant.linear_at``)."""
        if model.omega is not None:
            raise ValueError("a phase-aware model has no time-invariant linearisation: see linear_at(k)")

    @staticmethod
    def check_costate(view: StateView, costate: str, own: str) -> None:
        """Only the view's own costate carries the clock."""
        if costate != own:
            raise ConfigError(
                "algo.costate", f"needs algo.phase=0 (no clock in a costate of x(k)), got {view.phase}"
            )

    @staticmethod
    def lqr_start(view: StateView) -> str:
        """The LQR start is the time-invariant window loop's."""
        return "is for the window view's plain action (not algo.phase, not algo.action_delayed)"

    @staticmethod
    def precheck(plant, generators, settings, omega) -> None:
        """A learnt ω needs samples that show a period (:func:`check_period`), judged before any file."""
        if omega is None:
            check_period(plant, generators, settings)

    @staticmethod
    def growth(agent, taus: list[int]) -> dict:
        """The growth rate along k of the time-varying loop (:func:`phase_growth`)."""
        radius = {**phase_growth(agent, taus, PHASE_GROWTH_STEPS), "kind": "growth_rate"}
        radius["steps"] = PHASE_GROWTH_STEPS
        return radius

    @staticmethod
    def split_obs(view: StateView, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The observation without and with only the clock of step k that ends it."""
        return obs[:, :-CLOCK], obs[:, -CLOCK:]

    @staticmethod
    def spread(window: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """Every entry with the clock of x(k), the only one the view reads."""
        return torch.cat((window, c.unsqueeze(1).expand(-1, window.shape[1], CLOCK)), dim=-1)

    @staticmethod
    def export_all(view: StateView, members: int) -> None:
        """An ensemble's members each have their own ω."""
        if members > 1:
            raise ConfigError(
                "member", "a phase-aware ensemble's members each have their own ω: export one (member=j)"
            )

    @staticmethod
    def obs_words(view: StateView) -> str:
        return ", then the clock [cos(omega k), sin(omega k)]"

    @staticmethod
    def metadata(view: StateView, member: int) -> dict[str, str]:
        """The harmonics and the exported member's ω (``repr``: exact)."""
        return {"phase": str(view.phase), "omega": repr(view.omega[member])}

    @staticmethod
    def check_steps(count: int) -> np.ndarray:
        """Each share of the check states at its own step k."""
        return np.repeat(CHECK_STRIDE * np.arange(CHECK_STEPS), -(-count // CHECK_STEPS))[:count]

    @staticmethod
    def check_obs(view: StateView, obs: np.ndarray, steps: np.ndarray, member: int | None) -> np.ndarray:
        """The check states with the clock of their steps at the member's ω."""
        omega = view.omega[0 if member is None else member]
        return np.concatenate((obs, np.cos(omega * steps)[:, None], np.sin(omega * steps)[:, None]), axis=1)


@COLUMN_LABELS.register("clock")
class ClockLabels:
    """What the labels say of a phase-aware run: the member ``clock`` of
    :data:`~dhp_torch.core.labels.COLUMN_LABELS`."""

    steps = True

    @staticmethod
    def text(phase) -> str:
        """``phase h=3 (F(k) periodic in k, one clock)``."""
        return f"phase h={int(phase)} (F(k) periodic in k, one clock)"

    @staticmethod
    def note(value) -> str:
        """The row's harmonics, chosen on the plant the report is of."""
        return f", algo.phase={value} (h chosen on the reported plant)"

    @staticmethod
    def sized_note(value) -> str:
        """The harmonics a run chose itself (``algo.phase: null``, its samples showed a period)."""
        return f", phase h={value} (sized: the samples show a period of F(k))"
