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
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from dhp_torch.config import ConfigError, boolean, integer, one_of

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

    kind = "state"
    delayed = False
    """Whether the window action also reads x(k−τ(k)) (the paper's action always does)."""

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
        return {"kind": self.kind, "n": self.n}


@dataclass(frozen=True)
class CurrentState(StateView):
    """The paper's view: critic λ̂(x(k)) (eq. (25)), action û(x(k), x(k−τ(k))) (eq. (27))."""

    kind = "current"

    @property
    def history_len(self) -> int:
        return 0

    @property
    def critic_in(self) -> int:
        return self.n

    @property
    def action_in(self) -> int:
        return 2 * self.n

    def critic_input(self, window: torch.Tensor) -> torch.Tensor:
        return window[..., 0, :]

    def action_input(self, window: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        return torch.cat((window[..., 0, :], x_del), dim=-1)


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
        return self.n * (self.b + 1)

    @property
    def action_in(self) -> int:
        return self.critic_in + (self.n if self.delayed else 0)

    def critic_input(self, window: torch.Tensor) -> torch.Tensor:
        if window.shape[-2] < self.b + 1:
            raise ValueError(f"the window view needs b+1={self.b + 1} states, got {window.shape[-2]}")
        return window[..., : self.b + 1, :].flatten(-2)

    def action_input(self, window: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        z = self.critic_input(window)
        return torch.cat((z, x_del), dim=-1) if self.delayed else z

    def info(self) -> dict:
        return {**super().info(), "b": self.b, **({"delayed": True} if self.delayed else {})}


def build_state(
    kind: str, n: int, delay_bound: int, window: int | None = None, delayed: bool = False
) -> StateView:
    """The view ``algo.state`` names; ``algo.window`` (default: the training delay's bound b) sets b,
    ``algo.action_delayed`` whether the window view's action also reads x(k−τ(k)).

    The window must hold x(k−τ(k)) for every τ(k) of the training schedule, so b ≥ its bound.
    """
    kind = one_of(kind, "algo.state", KINDS)
    delayed = boolean(delayed, "algo.action_delayed")
    if kind == "current":
        if delayed:
            raise ConfigError(
                "algo.action_delayed",
                "is for algo.state=window (the paper's action already reads x(k−τ(k)))",
            )
        return CurrentState(n)
    b = delay_bound if window is None else integer(window, "algo.window", minimum=0)
    if b < delay_bound:
        raise ConfigError(
            "algo.window",
            f"b={b} is shorter than the training delay's bound {delay_bound}: the window must hold "
            f"x(k−τ(k)) for every τ(k); set algo.window ≥ {delay_bound} or null",
        )
    return WindowState(n, b, delayed)


def from_info(info: dict | None, n: int) -> StateView:
    """The view a checkpoint recorded (``None``: a checkpoint from before views existed, the paper's)."""
    if not info or info.get("kind", "current") == "current":
        return CurrentState(n)
    delayed = info.get("delayed", False)
    if not isinstance(delayed, bool):
        raise ValueError(f"the view's 'delayed' must be a boolean, got {delayed!r}")
    return WindowState(n, int(info["b"]), delayed)


def check_window(view: StateView, delay, key: str) -> None:
    """A window view must hold x(k−τ(k)) for every τ(k) of the evaluation delay ``key``."""
    if isinstance(view, WindowState) and delay.bound > view.b:
        raise ConfigError(
            key,
            f"reaches τ = {delay.bound}, but the window controller sees only x(k) … x(k−{view.b}); "
            f"train it with algo.window ≥ {delay.bound}",
        )
