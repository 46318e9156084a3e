"""Where the training states come from: ``trainer.sampling=box|trajectory|mixed``.

A training state is a window of L states, newest first, with the delay τ(k) that acts on it (see
:mod:`dhp_torch.dynamics.state`) and a weight (1: counts in the fits, 0: padding).

- :class:`BoxStates`: every entry of the window uniform in the (scaled) operating box, τ(k) drawn from
  the training schedule. x(k−τ(k)) is then independent of x(k) (except at τ(k) = 0, where it *is* x(k)):
  a state distribution in which the delay carries no information about x(k).
- :class:`TrajectoryStates`: Algorithm 1's states, eqs. (10), (13): the states visited by rollouts of the
  current policy u_i on the model network under the *training* delay schedule, from constant initial
  histories φ(s) = x0, −L < s ≤ 0, with x0 uniform in the box. τ(k) along a rollout is the schedule's
  τ(k0 + t) from a random start step k0, so x(k−τ(k)) is the real delayed state of x(k). The initial
  histories and start steps are drawn once and kept (common random numbers): the states change from
  one iteration to the next only because the policy does, so the change criterion measures the
  iteration. A rollout that leaves the box stops counting from there on (the model was identified in
  the box only).
- :class:`MixedStates`: a share ``box_fraction`` of box states, the rest from trajectories.

Every tensor has a leading member dimension: an ensemble member draws from its own generator, as a
separate run with its seed would.

With ``phased`` (a phase-aware run) the windows carry the columns of the member ``clock`` of
:data:`~dhp_torch.dynamics.state.COLUMNS` (:mod:`dhp_torch.variants.phase`): the state part is drawn as
above, and what fixes the columns (the clock's phase θ, uniform on the circle, entry j at θ − jω) is
drawn with everything else, when the source is built; a rollout's columns step on with the model. What
the identification learns after that (ω) is given by :meth:`StateSource.bind_clock` before the first
sample.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from dhp_torch.core.constants import DTYPE, TAU_STEPS
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.state import columns_of, delayed, shift
from dhp_torch.models.networks import ModelNet

Policy = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""u(k) from a window ``(members, batch, L, n)``, x(k−τ(k)) ``(members, batch, n)`` and τ(k)
``(members, batch)``."""


@dataclass
class StateBatch:
    """Training states: ``window`` ``(members, batch, L, n)``, ``tau`` and ``weight`` ``(members, batch)``."""

    window: torch.Tensor
    tau: torch.Tensor
    weight: torch.Tensor

    @property
    def x(self) -> torch.Tensor:
        """x(k), ``(members, batch, n)``."""
        return self.window[..., 0, :]

    @property
    def x_del(self) -> torch.Tensor:
        """x(k−τ(k)), ``(members, batch, n)``."""
        return delayed(self.window, self.tau)

    @property
    def count(self) -> int:
        return self.window.shape[1]

    def __getitem__(self, index: torch.Tensor) -> StateBatch:
        """The states ``index`` ``(batch',)`` of every member."""
        return StateBatch(self.window[:, index], self.tau[:, index], self.weight[:, index])

    def members(self, index: torch.Tensor) -> StateBatch:
        """The states of members ``index`` only."""
        return StateBatch(self.window[index], self.tau[index], self.weight[index])

    @staticmethod
    def cat(parts: Sequence[StateBatch]) -> StateBatch:
        return StateBatch(
            *(torch.cat([getattr(p, f) for p in parts], dim=1) for f in ("window", "tau", "weight"))
        )


def _uniform(generator: torch.Generator, shape: tuple[int, ...], half: torch.Tensor) -> torch.Tensor:
    return (2 * torch.rand(*shape, generator=generator, dtype=DTYPE) - 1) * half


class StateSource(ABC):
    """Gives the training states of an iteration; ``policy`` is the current u_i (``None``: u = 0)."""

    @abstractmethod
    def sample(self, policy: Policy | None) -> StateBatch: ...

    def state_dict(self) -> dict:
        """What a resumed training needs besides the generators' states (default: nothing)."""
        return {}

    def load_state_dict(self, state: dict) -> None:  # noqa: B027  (most sources keep nothing)
        """Restore :meth:`state_dict`."""

    def bind_clock(self, omega: Sequence[float]) -> None:  # noqa: B027  (a source without a clock)
        """A phased source's members' ω, once identified."""


class DelayDraws:
    """τ(k) of a schedule at random steps k, per member generator."""

    def __init__(self, delay: DelaySchedule) -> None:
        self.table = torch.as_tensor(delay.sequence(TAU_STEPS), dtype=torch.long)

    def at(self, k: torch.Tensor) -> torch.Tensor:
        return self.table[k % TAU_STEPS]

    def draw(self, generator: torch.Generator, shape: tuple[int, ...]) -> torch.Tensor:
        return self.at(torch.randint(0, TAU_STEPS, shape, generator=generator))


class BoxStates(StateSource):
    """Windows with independent entries uniform in ``scale`` × the box; one fixed set unless ``resample``."""

    def __init__(
        self,
        box_x: torch.Tensor,
        L: int,
        delay: DelaySchedule,
        count: int,
        generators: Sequence[torch.Generator],
        scale: float = 1.0,
        resample: bool = False,
        phased: bool = False,
    ) -> None:
        self.half, self.L, self.count = scale * box_x, L, count
        self.gens, self.resample = list(generators), resample
        self.taus = DelayDraws(delay)
        self.columns, self.omega = columns_of(phased), None
        self._fixed: StateBatch | None = None
        self._theta: torch.Tensor | None = None  # what fixes the columns beside the states

    def draw(self) -> StateBatch:
        """A new set of windows (plain; what fixes their columns is drawn with them)."""
        n = self.half.numel()
        window = torch.stack([_uniform(g, (self.count, self.L, n), self.half) for g in self.gens])
        tau = torch.stack([self.taus.draw(g, (self.count,)) for g in self.gens])
        self._theta = self.columns.draw(self.gens, (self.count,))
        return StateBatch(window, tau, torch.ones(tau.shape, dtype=DTYPE))

    def bind_clock(self, omega: Sequence[float]) -> None:
        self.omega = list(omega)

    def prepare(self) -> None:
        """Draw the fixed set now, at this point of the members' streams (its columns are attached when
        sampled)."""
        if self._fixed is None:
            self._fixed = self.draw()

    def sample(self, policy: Policy | None = None) -> StateBatch:
        if self.resample or self._fixed is None:
            self._fixed = self.draw()
        if not self.columns.width:
            return self._fixed
        b = self._fixed
        return StateBatch(self.columns.attach(b.window, self._theta, self.omega), b.tau, b.weight)

    def state_dict(self) -> dict:
        b = self._fixed
        if b is None or self.resample:
            return {}
        phases = {"theta": self._theta} if self.columns.width else {}
        return {"window": b.window, "tau": b.tau, "weight": b.weight, **phases}

    def load_state_dict(self, state: dict) -> None:
        self._fixed = StateBatch(state["window"], state["tau"], state["weight"]) if state else None
        self._theta = state.get("theta") if state else None


class TrajectoryStates(StateSource):
    """Rollouts of the current policy on the model network under the training delay (Algorithm 1).

    Parameters
    ----------
    model
        The frozen model network (members as the ensemble).
    count
        States per iteration: ⌈count / steps⌉ rollouts of ``steps`` steps (the surplus is cut).
    steps
        Length of each rollout.
    box_x, scale
        x0 of the initial histories uniform in ``scale`` × box; a rollout stops counting once a state
        leaves that region.
    phased
        A phase-aware run: the histories carry the columns of the member ``clock`` of
        :data:`~dhp_torch.dynamics.state.COLUMNS`, from a drawn phase (:meth:`bind_clock`).
    """

    def __init__(
        self,
        model: ModelNet,
        box_x: torch.Tensor,
        L: int,
        delay: DelaySchedule,
        count: int,
        steps: int,
        generators: Sequence[torch.Generator],
        scale: float = 1.0,
        phased: bool = False,
    ) -> None:
        self.model, self.L, self.count, self.steps = model, L, count, steps
        self.half = scale * box_x
        self.taus = DelayDraws(delay)
        rollouts = math.ceil(count / steps)
        n = box_x.numel()
        self.x0 = torch.stack([_uniform(g, (rollouts, n), self.half) for g in generators])  # (E, R, n)
        self.k0 = torch.stack([torch.randint(0, TAU_STEPS, (rollouts,), generator=g) for g in generators])
        self.columns = columns_of(phased)
        self.theta0 = self.columns.draw(generators, (rollouts,))
        self.omega = None

    def bind_clock(self, omega: Sequence[float]) -> None:
        self.omega = list(omega)

    def sample(self, policy: Policy | None) -> StateBatch:
        E, R, n = self.x0.shape
        window = self.x0.unsqueeze(-2).expand(E, R, self.L, n).clone()  # φ(s) = x0
        window = self.columns.attach(window, self.theta0, self.omega)
        alive = torch.ones(E, R, dtype=torch.bool)
        windows, taus, weights = [], [], []
        with torch.no_grad():
            for t in range(self.steps):
                tau = self.taus.at(self.k0 + t)
                windows.append(window)
                taus.append(tau)
                weights.append(alive.to(DTYPE))
                x, x_del = window[..., 0, :], delayed(window, tau)
                zero = policy is None
                u = torch.zeros(E, R, self.model.m, dtype=DTYPE) if zero else policy(window, x_del, tau)
                x_next = self.model(x, x_del, u)
                state = x_next[..., :n]  # the columns beside the state are not boxed
                inside = torch.isfinite(state).all(-1) & (state.abs() <= self.half).all(-1)
                alive = alive & inside
                window = shift(window, torch.where(alive.unsqueeze(-1), x_next, x))  # frozen once out
        # (steps, E, R, …) → (E, steps·R, …), newest rollout step last; cut to count
        batch = StateBatch(
            torch.stack(windows, 1).flatten(1, 2),
            torch.stack(taus, 1).flatten(1, 2),
            torch.stack(weights, 1).flatten(1, 2),
        )
        return batch[torch.arange(self.count)]


class MixedStates(StateSource):
    """``box`` states (a share box_fraction of the total) beside ``trajectory`` states."""

    def __init__(self, box: BoxStates, trajectory: TrajectoryStates) -> None:
        self.box, self.trajectory = box, trajectory

    def sample(self, policy: Policy | None) -> StateBatch:
        return StateBatch.cat([self.box.sample(policy), self.trajectory.sample(policy)])

    def state_dict(self) -> dict:
        return {"box": self.box.state_dict()}

    def bind_clock(self, omega: Sequence[float]) -> None:
        self.box.bind_clock(omega)
        self.trajectory.bind_clock(omega)

    def load_state_dict(self, state: dict) -> None:
        self.box.load_state_dict(state["box"])
