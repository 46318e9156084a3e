"""What the critic and the action networks see of the delayed state: ``algo.state=current|window``.

A training state is a window of the trajectory, newest first, with the delay that acts at that step:
``window[..., j, :]`` is x(k−j), j = 0 … L−1, and x(k−τ(k)) = ``window[..., τ(k), :]``. The two views:

- :class:`CurrentState` (the paper, Section 4): the critic sees x(k) (eq. (25)), the action
  [x(k), x(k−τ(k))] (eq. (27)).
- :class:`WindowState`: both see z(k) = [x(k), x(k−1), …, x(k−b)]. For a constant delay the plant is
  Markov in z, so the value is a function of z; on a linear plant the exact critic is the delay-augmented
  LQR's λ = ∂V/∂z (see :mod:`dhp_torch.algorithms.classical`).
  With ``delayed`` (``algo.action_delayed``) the action reads [z(k), x(k−τ(k))]: the window and the
  state the delay picks from it, so it knows τ(k) at run time as the paper's action does. For one
  controller serving several delays, that lets its gain on the window depend on the delay through
  the delayed block (u = K z + M x(k−τ)): the critic still sees z alone.

The next state inside the targets (26), (28) is the shifted window z(k+1) = [x̂(k+1), x(k), …, x(k−b+1)]
with x̂(k+1) = model(x(k), x(k−τ(k)), u(k)); a view reads its own input off it. Shapes carry any leading
dimensions (ensemble members, batch): ``(..., L, n)`` windows, ``(...,)`` delays.

With ``phase`` (``algo.phase``, :mod:`dhp_torch.variants.phase`) a view is phase-aware: its windows are
clocked, ``(..., L, n + 2)``, each entry with the clock of its step, and both networks read the
clock c(k) of x(k) last, after what the view gives them of the state (the window's older clocks are
not read). :meth:`StateView.clocked` makes a plain window at step k a clocked one.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import torch

from dhp_torch.config import ConfigError, boolean, integer, number, one_of
from dhp_torch.core.constants import HARMONICS_MAX
from dhp_torch.dynamics.clock import CLOCK, per_member, per_row
from dhp_torch.dynamics.clock import clocked as clock_window

KINDS = ("current", "window")


def delayed(window: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """x(k−τ(k)) = ``window[..., τ, :]`` per state: ``(..., L, n)``, ``(...,)`` → ``(..., n)``."""
    index = tau.to(torch.long)[..., None, None].expand(*tau.shape, 1, window.shape[-1])
    return window.gather(-2, index).squeeze(-2)


def shift(window: torch.Tensor, x_next: torch.Tensor) -> torch.Tensor:
    """z(k+1) = [x(k+1), x(k), …]: shift ``x_next`` ``(..., n)`` into ``window`` ``(..., L, n)``."""
    return torch.cat((x_next.unsqueeze(-2), window[..., :-1, :]), dim=-2)


@dataclass(frozen=True)
class StateView(ABC):
    """How a window becomes the critic's and the action's input.

    Attributes
    ----------
    n
        State dimension.
    history_len
        How many past states beyond x(k) a deployed controller reads (the simulator keeps that many).
    """

    n: int
    phase: int = field(default=0, kw_only=True)
    """Harmonics of the phase-aware networks (0: no clock)."""
    omega: tuple[float, ...] | None = field(default=None, kw_only=True)
    """ω of the clock per member, once the identification has learnt it (or ``algo.omega`` gave it)."""

    kind = "state"
    delayed = False
    """Whether the window action also reads x(k−τ(k)) (the paper's action always does)."""

    @property
    def clock(self) -> int:
        """Columns of the clock in a window entry and at the end of each network's input (2 or 0)."""
        return CLOCK if self.phase else 0

    @property
    def width(self) -> int:
        """Columns of a window entry: n, or n + 2 for a clocked window."""
        return self.n + self.clock

    def clocked(self, window: torch.Tensor, k: torch.Tensor | int) -> torch.Tensor:
        """A plain window ``(..., L, n)`` at step(s) ``k`` as this view's windows are: clocked if the
        view is phase-aware (:func:`dhp_torch.dynamics.clock.clocked`), else itself."""
        if not self.phase:
            return window
        if self.omega is None:
            raise ValueError("this phase-aware view has no frequency ω yet: identify the model first")
        rows = window.shape[:-2]  # (members, batch) or a member-major (members·batch,)
        omega = per_member(self.omega, rows) if len(rows) == 2 else per_row(self.omega, rows[0])
        return clock_window(window, omega, k)

    def with_clock(self, omega) -> StateView:
        """This view with its members' ω (a view without a clock: itself)."""
        if not self.phase:
            return self
        if omega is None:
            raise ValueError("a phase-aware run needs a phase-aware model network (with its ω)")
        return dataclasses.replace(self, omega=tuple(float(w) for w in omega))

    def physical(self, x: torch.Tensor) -> torch.Tensor:
        """The state of a (clocked) entry ``(..., width)`` without its clock, ``(..., n)``."""
        return x[..., : self.n]

    def _with_clock(self, X: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        """A network input ``X`` with the clock of x(k) appended (phase-aware views)."""
        return torch.cat((X, window[..., 0, self.n :]), dim=-1) if self.phase else X

    @property
    @abstractmethod
    def history_len(self) -> int: ...

    @property
    @abstractmethod
    def critic_in(self) -> int:
        """Input size of the critic network."""

    @property
    @abstractmethod
    def action_in(self) -> int:
        """Input size of the action network."""

    @abstractmethod
    def critic_input(self, window: torch.Tensor) -> torch.Tensor:
        """The critic's input from a window ``(..., L, n)``."""

    @abstractmethod
    def action_input(self, window: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        """The action's input from a window ``(..., L, n)`` and x(k−τ(k)) ``(..., n)``."""

    def info(self) -> dict:
        """What checkpoints store to rebuild the view (:func:`from_info`)."""
        out = {"kind": self.kind, "n": self.n}
        return {**out, "phase": self.phase, "omega": list(self.omega or [])} if self.phase else out


@dataclass(frozen=True)
class CurrentState(StateView):
    """The paper's view: critic λ̂(x(k)) (eq. (25)), action û(x(k), x(k−τ(k))) (eq. (27))."""

    kind = "current"

    @property
    def history_len(self) -> int:
        return 0

    @property
    def critic_in(self) -> int:
        return self.n + self.clock

    @property
    def action_in(self) -> int:
        return 2 * self.n + self.clock

    def critic_input(self, window: torch.Tensor) -> torch.Tensor:
        return window[..., 0, :]  # a clocked x(k) ends with its clock already

    def action_input(self, window: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        X = torch.cat((self.physical(window[..., 0, :]), self.physical(x_del)), dim=-1)
        return self._with_clock(X, window)


@dataclass(frozen=True)
class WindowState(StateView):
    """The delay-window view: critic and action both see z(k) = [x(k), …, x(k−b)], ``n(b+1)`` inputs."""

    b: int = 0
    delayed: bool = False
    kind = "window"

    @property
    def history_len(self) -> int:
        return self.b

    @property
    def critic_in(self) -> int:
        return self.n * (self.b + 1) + self.clock

    @property
    def action_in(self) -> int:
        return self.critic_in + (self.n if self.delayed else 0)

    def window_input(self, window: torch.Tensor) -> torch.Tensor:
        """z(k) = [x(k), …, x(k−b)] flattened, without the clocks, ``(..., n(b+1))``."""
        if window.shape[-2] < self.b + 1:
            raise ValueError(f"the window view needs b+1={self.b + 1} states, got {window.shape[-2]}")
        return self.physical(window[..., : self.b + 1, :]).flatten(-2)

    def critic_input(self, window: torch.Tensor) -> torch.Tensor:
        return self._with_clock(self.window_input(window), window)

    def action_input(self, window: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        z = self.window_input(window)
        return self._with_clock(torch.cat((z, self.physical(x_del)), dim=-1) if self.delayed else z, window)

    def info(self) -> dict:
        return {**super().info(), "b": self.b, **({"delayed": True} if self.delayed else {})}


def build_state(
    kind: str,
    n: int,
    delay_bound: int,
    window: int | None = None,
    delayed: bool = False,
    phase: int = 0,
) -> StateView:
    """The view ``algo.state`` names; ``algo.window`` (default: the training delay's bound b) sets b,
    ``algo.action_delayed`` whether the window view's action also reads x(k−τ(k)), ``algo.phase``
    the harmonics of a phase-aware view (its ω comes with the identified model).

    The window must hold x(k−τ(k)) for every τ(k) of the training schedule, so b ≥ its bound.
    """
    kind = one_of(kind, "algo.state", KINDS)
    delayed = boolean(delayed, "algo.action_delayed")
    clock = {"phase": phase_harmonics(phase)} if phase else {}
    if kind == "current":
        if delayed:
            raise ConfigError(
                "algo.action_delayed",
                "is for algo.state=window (the paper's action already reads x(k−τ(k)))",
            )
        return CurrentState(n, **clock)
    b = delay_bound if window is None else integer(window, "algo.window", minimum=0)
    if b < delay_bound:
        raise ConfigError(
            "algo.window",
            f"b={b} is shorter than the training delay's bound {delay_bound}: the window must hold "
            f"x(k−τ(k)) for every τ(k); set algo.window ≥ {delay_bound} or null",
        )
    return WindowState(n, b, delayed, **clock)


def phase_harmonics(phase) -> int:
    """``algo.phase``, checked: 0 (no clock) … :data:`HARMONICS_MAX` harmonics."""
    phase = integer(phase, "algo.phase", minimum=0)
    if phase > HARMONICS_MAX:
        raise ConfigError("algo.phase", f"must be 0 (no clock) … {HARMONICS_MAX} harmonics, got {phase}")
    return phase


def given_omega(omega, phase: int) -> float | None:
    """``algo.omega``, checked: ``null`` (learnt from the identification samples) or in (0, π]."""
    if omega is None:
        return None
    if not phase:
        raise ConfigError("algo.omega", "is the clock's frequency of algo.phase ≥ 1; set algo.phase")
    omega = number(omega, "algo.omega", 0.0, strict=True)
    if omega > math.pi:
        raise ConfigError(
            "algo.omega",
            f"must be in (0, π] (ω and 2π − ω give the same clock at integer steps), got {omega}",
        )
    return omega


def from_info(info: dict | None, n: int) -> StateView:
    """The view a checkpoint recorded (``None``: a checkpoint from before views existed, the paper's)."""
    clock = {}
    if info and info.get("phase"):
        phase, omega = info["phase"], info.get("omega")
        if isinstance(phase, bool) or not isinstance(phase, int) or not 1 <= phase <= HARMONICS_MAX:
            raise ValueError(f"the view's 'phase' must be 1 … {HARMONICS_MAX} harmonics, got {phase!r}")
        good = lambda w: not isinstance(w, bool) and isinstance(w, float | int) and 0 < w <= math.pi  # noqa: E731
        if not isinstance(omega, list) or not omega or not all(good(w) for w in omega):
            raise ValueError(
                f"the view's 'omega' must be a list of ω in (0, π], one per member, got {omega!r}"
            )
        clock = {"phase": phase, "omega": tuple(float(w) for w in omega)}
    if not info or info.get("kind", "current") == "current":
        return CurrentState(n, **clock)
    delayed = info.get("delayed", False)
    if not isinstance(delayed, bool):
        raise ValueError(f"the view's 'delayed' must be a boolean, got {delayed!r}")
    return WindowState(n, int(info["b"]), delayed, **clock)


def check_window(view: StateView, delay, key: str) -> None:
    """A window view must hold x(k−τ(k)) for every τ(k) of the evaluation delay ``key``."""
    if isinstance(view, WindowState) and delay.bound > view.b:
        raise ConfigError(
            key,
            f"reaches τ = {delay.bound}, but the window controller sees only x(k) … x(k−{view.b}); "
            f"train it with algo.window ≥ {delay.bound}",
        )
