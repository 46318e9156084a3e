"""``trainer.*``: the settings of the critic/action iteration of Algorithm 1, checked when built."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from dhp_torch.config.settings.keys import key, known_keys
from dhp_torch.config.values import boolean, integer, number, one_of
from dhp_torch.core.errors import ConfigError

SAMPLING = ("box", "trajectory", "mixed")
"""Where an iteration's training states come from (:mod:`dhp_torch.dynamics.sampling`)."""
CRITERIA = ("relative", "absolute")
"""How the critic's change is measured."""


@dataclass
class TrainerSettings:
    """``trainer``: the critic/action iteration of Algorithm 1.

    Attributes
    ----------
    i_max, i_max_floor, eps, criterion
        Stop at i_max iterations (``None``: sized from the plant when the training starts,
        :func:`~dhp_torch.dynamics.operating_box.iteration_budget`, never below ``i_max_floor``) or
        when ‖critic_{i+1} − critic_i‖ < ε: the RMS over ``eval_states`` fixed states of the
        per-state Euclidean norm, divided by the RMS norm of critic_{i+1} when
        ``criterion="relative"`` (default), as is when ``"absolute"``.
    sampling, states, box_fraction, rollout_steps, state_scale, resample
        Where the ``states`` training states of an iteration come from (:mod:`dhp_torch.dynamics.sampling`):
        ``box``, ``trajectory`` (rollouts of ``rollout_steps`` steps) or ``mixed`` (a share
        ``box_fraction`` from the box); initial states and box samples within ``state_scale`` × the
        plant's box; ``resample`` draws new box states every iteration.
    successor_scale
        A state counts in the fits only while x̂(k+1) stays within this many times the training region.
    newton_steps
        Newton steps per state towards the solution of eq. (28).
    fit_iterations
        Levenberg–Marquardt iterations at most, per fit of the action and of the critic.
    relaxation
        β of the relaxed iteration: critic_{i+1} is fitted to β·T(λ̂_i) + (1 − β)·λ̂_i, T the target
        of eq. (26) (HDP: of V), on the same states; 1 is Algorithm 1 as printed. The fixed points do
        not move; β < 1 damps an iteration that cycles. ``None``: sized when the run starts
        (:func:`~dhp_torch.dynamics.spread.sized_relaxation`: 0.5 where the planning mode was sized to
        the spread of a model ensemble, else 1).
    patience
        How many iterations in a row V_i(x0) on the model may explode (beyond
        :data:`~dhp_torch.training.members.EXPLOSION` × its first value, or its rollout's state
        beyond the divergence limit) before the member is
        ``diverged``. Such an iterate's controller fails the verification and is never kept, but the
        iteration goes on from its critic, whose fit did not explode. ``None``: sized when the run
        starts (3, or 1 under ``sizing=paper``: the first such iterate stops the member, as before).
    gn_states
        States the fits' Gauss–Newton matrices are built from (every (states / gn_states)-th); the
        gradient and the loss always use all of them (:func:`dhp_torch.models.lm.gauss_newton`).
    eval_states
        Size of the fixed state set for the change criterion.
    progress
        A progress bar: ``None`` on a terminal only, ``True`` always, ``False`` never.
    true_rollout
        A diagnostic: ``True`` also rolls V_i(x0) out on the true plant every iteration (``V_true`` in
        training.json, ``diagnostic/V_true`` in TensorBoard); off by default, as the loop must not
        consult the plant it is designed for. It is only logged, never used.
    """

    i_max: int | None = key(
        None, "iterations at most; null = max(40 | i_max_floor, 2 × the sizing model LQR's settling time)"
    )
    i_max_floor: int | None = key(
        None,
        "the sized i_max's least value; null = 40 (120 in a window view the default chose)",
        research=True,
    )
    eps: float = key(0.005, "stop when the critic's change is below eps")
    criterion: str = key(
        "relative", "the change: relative (divided by RMS‖λ_{i+1}‖) | absolute", research=True
    )
    sampling: str = key("mixed", "training states: box | trajectory (rollouts on the model) | mixed")
    states: int = key(2048, "training states per iteration")
    box_fraction: float = key(0.5, "mixed: the share of box states", research=True)
    rollout_steps: int = key(32, "trajectory/mixed: steps per rollout", research=True)
    state_scale: float = key(1.0, "training states within state_scale × the plant's box", research=True)
    resample: bool = key(False, "box states: new ones every iteration (false: one fixed set)", research=True)
    successor_scale: float = key(
        2.0, "a state counts while x̂(k+1) stays within this × the region", research=True
    )
    newton_steps: int = key(3, "Newton steps per state towards u_i of eq. (28)", research=True)
    fit_iterations: int = key(15, "Levenberg–Marquardt iterations at most per fit", research=True)
    relaxation: float | None = key(
        None,
        "β: critic_{i+1} fitted to β·target + (1−β)·critic_i; null = 0.5 under a sized spread, else 1",
        research=True,
    )
    patience: int | None = key(
        None,
        "iterations in a row V_i(x0) on the model may explode before a member is diverged; null = 3, "
        "1 under sizing=paper",
        research=True,
    )
    gn_states: int = key(512, "states the fits' Gauss–Newton matrices are built from", research=True)
    eval_states: int = key(256, "fixed states of the change criterion", research=True)
    progress: bool | None = key(None, "progress bar: null = on a terminal only, true = always, false = never")
    true_rollout: bool = key(
        False,
        "diagnostic: also roll V_i(x0) out on the true plant each iteration (V_true; an oracle, logged only)",
        research=True,
    )

    def __post_init__(self) -> None:
        k = "trainer."
        if self.i_max is not None:
            self.i_max = integer(self.i_max, k + "i_max", minimum=1)
        if self.i_max_floor is not None:
            self.i_max_floor = integer(self.i_max_floor, k + "i_max_floor", minimum=1)
        self.eps = number(self.eps, k + "eps", minimum=0.0)
        self.criterion = one_of(self.criterion, k + "criterion", CRITERIA)
        self.sampling = one_of(self.sampling, k + "sampling", SAMPLING)
        self.states = integer(self.states, k + "states", minimum=2)
        self.box_fraction = number(self.box_fraction, k + "box_fraction", 0.0, strict=True)
        if self.box_fraction >= 1:
            raise ConfigError(k + "box_fraction", f"must be in (0, 1), got {self.box_fraction}")
        self.rollout_steps = integer(self.rollout_steps, k + "rollout_steps", minimum=1)
        self.state_scale = number(self.state_scale, k + "state_scale", 0.0, strict=True)
        self.resample = boolean(self.resample, k + "resample")
        self.successor_scale = number(self.successor_scale, k + "successor_scale", 1.0)
        self.newton_steps = integer(self.newton_steps, k + "newton_steps", minimum=0)
        self.fit_iterations = integer(self.fit_iterations, k + "fit_iterations", minimum=1)
        if self.relaxation is not None:
            self.relaxation = number(self.relaxation, k + "relaxation")
            if not 0 < self.relaxation <= 1:
                raise ConfigError(k + "relaxation", f"must be in (0, 1], got {self.relaxation}")
        if self.patience is not None:
            self.patience = integer(self.patience, k + "patience", minimum=1)
        self.gn_states = integer(self.gn_states, k + "gn_states", minimum=1)
        self.eval_states = integer(self.eval_states, k + "eval_states", minimum=1)
        if self.progress is not None:
            self.progress = boolean(self.progress, k + "progress")
        self.true_rollout = boolean(self.true_rollout, k + "true_rollout")

    @classmethod
    def from_config(cls, section: Mapping) -> TrainerSettings:
        """From a ``trainer:`` config; an unknown key is a :class:`ConfigError` naming it."""
        return cls(**known_keys(cls, section, "trainer", "the trainer"))
