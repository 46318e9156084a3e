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
  the delayed block (u = K z + M x(k−τ)): the critic still sees z alone. The view asks the member of
  :data:`~dhp_torch.dynamics.reads.ACTION_READS` its ``delayed`` names (:mod:`dhp_torch.variants.delayed`).

The next state inside the targets (26), (28) is the shifted window z(k+1) = [x̂(k+1), x(k), …, x(k−b+1)]
with x̂(k+1) = model(x(k), x(k−τ(k)), u(k)); a view reads its own input off it. Shapes carry any leading
dimensions (ensemble members, batch): ``(..., L, n)`` windows, ``(...,)`` delays.

A window entry may carry columns beside the state, which both networks then read last, those of x(k)
after what the view gives them of the state: the member of :data:`COLUMNS` the view's ``phase`` names
says which. The paper's, ``none``, carries nothing; a research variant registers its own (a phase-aware
view, ``algo.phase`` ≥ 1, carries the clock of each entry's step, ``(..., L, n + 2)``,
:mod:`dhp_torch.variants.phase`). :meth:`StateView.clocked` gives a plain window at step k its columns.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
import torch

from dhp_torch.config import ConfigError, boolean, integer, number, one_of
from dhp_torch.core.constants import HARMONICS_MAX
from dhp_torch.core.registry import Family, columns_name
from dhp_torch.dynamics.reads import reads_of

KINDS = ("current", "window")
BOTH_TAU = 3
"""The smallest constant delay at which a run that sizes its settings and does not read the clock
trains both views and keeps one (:func:`sized_view`); the paper's view leaves out the τ − 1 states
between x(k) and x(k−τ). Chosen on the development half of the plant suite with both views at every
constant delay: at τ ≤ 2 the kept view did worse on the plant than the paper's on three plants (at most
+1.6 % of J*, ``uncertain_gain_random``) and better on one (+0.2 %), at τ ≥ 3 better on three
(``bilinear_delayed_tau3`` +13.3 % → +9.2 %) and worse on none (docs/research/plant_suite_views.md)."""

COLUMNS: Family = Family("algo.phase")
"""What a window entry carries beside the state, by name: a view (and a source of training states,
:mod:`dhp_torch.dynamics.sampling`) of ``phase`` = 0 takes ``none``, one of ``phase`` ≥ 1 ``clock``
(:func:`columns_of`). A member has

- ``width``: its columns in an entry and at the end of each network's input;
- ``at_steps(view, window, k)``: a plain window ``(..., L, n)`` at step(s) k with the columns;
- ``bind(view, omega)``: the view with what the identification learnt (the members' ω);
- ``append(view, X, window)``: a network input X with x(k)'s columns of ``window`` appended;
- ``info(view)`` and ``read(info)``: the view's fields for a checkpoint, and back (a damaged one is
  a ``ValueError``);
- ``step(model, x, x_del, u)``: a model network's successor of such states, ``model.network`` its
  F̂(X), and ``model_spec(model)``: what a model's checkpoint spec stores of the columns;
- ``stage_cost(cost, view, planning)``: U(k) of eq. (2) on such entries from the plant's
  ``cost(x, u, x_del)``, refusing a planning mode (``algo.uncertainty``) the columns cannot serve;
- ``identify(k, X, x_next, omega)``: a model's sampled inputs X = [x, x_del, u] at steps k (``None``:
  recorded data) with the columns, and what was learnt for them (``None``: nothing); ``judge(learnt)``
  refuses samples that fail, before the fit, ``keep(model, learnt)`` gives the fitted model what it
  needs;
- ``draw(generators, shape)``: what fixes the columns of drawn training windows, drawn per member
  generator with them (``None``: nothing), and ``attach(window, drawn, omega)``: those windows
  ``(E, B, L, n)`` with their columns;
- ``network_args(view)``: what the networks are built with for the columns, and
  ``check_model(view, model, checkpoint)``: a checkpoint's model refused unless it reads the columns
  exactly as the view does; ``model_states(model, x, k)``: the plant's states at steps k as the model
  reads them, and ``check_linear(model)``: refuses a model without one time-invariant linearisation;
- ``check_costate(view, costate, own)``, ``lqr_start(view)`` (the reason the LQR start cannot serve
  the view, ``None``: it can) and ``precheck(plant, generators, settings, omega)``: what the columns
  refuse, the last before a training writes a file;
- ``growth(agent, taus)``: the analysis of a loop the columns make time-varying (``None``: it is
  time-invariant, the core's spectral radii serve);
- for an exported action (:mod:`dhp_torch.exporting.policy`): ``split_obs(view, obs)`` the flat
  observation and the columns it ends with, ``spread(window, extra)`` a window with them,
  ``export_all(view, members)`` refuses exporting every member at once, ``obs_words(view)`` and
  ``metadata(view, member)`` what the file says of them, ``check_steps(count)`` the steps k of the
  check states and ``check_obs(view, obs, steps, member)`` those states with their columns."""


def columns_of(phase: int):
    """The member of :data:`COLUMNS` for a view or a source of ``phase`` harmonics (0: the paper's)."""
    return COLUMNS.get(columns_name(phase))


@COLUMNS.register("none")
class NoColumns:
    """The paper's window entry: the state x alone."""

    width = 0

    @staticmethod
    def at_steps(view: StateView, window: torch.Tensor, k: torch.Tensor | int) -> torch.Tensor:
        return window

    @staticmethod
    def bind(view: StateView, omega) -> StateView:
        return view

    @staticmethod
    def append(view: StateView, X: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        return X

    @staticmethod
    def info(view: StateView) -> dict:
        return {}

    @staticmethod
    def read(info: dict | None) -> dict:
        return {}

    @staticmethod
    def step(model, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return model.network(torch.cat((x, x_del, u), dim=-1))

    @staticmethod
    def model_spec(model) -> dict:
        return {}

    @staticmethod
    def stage_cost(cost, view: StateView, planning):
        return cost

    @staticmethod
    def identify(k, X: torch.Tensor, x_next: torch.Tensor, omega) -> tuple[torch.Tensor, None]:
        return X, None

    @staticmethod
    def judge(learnt: list) -> None:
        pass

    @staticmethod
    def keep(model, learnt: list) -> None:
        pass

    @staticmethod
    def draw(generators, shape: tuple[int, ...]) -> None:
        return None

    @staticmethod
    def attach(window: torch.Tensor, drawn, omega) -> torch.Tensor:
        return window

    @staticmethod
    def network_args(view: StateView) -> dict:
        return {}

    @staticmethod
    def check_model(view: StateView, model, checkpoint: str) -> None:
        if model.columns is not NoColumns:
            raise ConfigError(
                "model.checkpoint",
                f"{checkpoint} holds a model whose states carry {model.columns.width} columns beside x "
                f"({model.spec()}); this run's carry none (the model must read them exactly as the run)",
            )

    @staticmethod
    def model_states(model, x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        return x

    @staticmethod
    def check_linear(model) -> None:
        pass

    @staticmethod
    def check_costate(view: StateView, costate: str, own: str) -> None:
        pass

    @staticmethod
    def lqr_start(view: StateView) -> None:
        return None

    @staticmethod
    def precheck(plant, generators, settings, omega) -> None:
        pass

    @staticmethod
    def growth(agent, taus: list[int]) -> None:
        return None

    @staticmethod
    def split_obs(view: StateView, obs: torch.Tensor) -> tuple[torch.Tensor, None]:
        return obs, None

    @staticmethod
    def spread(window: torch.Tensor, extra) -> torch.Tensor:
        return window

    @staticmethod
    def export_all(view: StateView, members: int) -> None:
        pass

    @staticmethod
    def obs_words(view: StateView) -> str:
        return ""

    @staticmethod
    def metadata(view: StateView, member: int) -> dict[str, str]:
        return {}

    @staticmethod
    def check_steps(count: int) -> np.ndarray:
        return np.zeros(count, dtype=int)

    @staticmethod
    def check_obs(view: StateView, obs: np.ndarray, steps: np.ndarray, member: int | None) -> np.ndarray:
        return obs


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
    def columns(self):
        """The member of :data:`COLUMNS` that says what an entry carries beside the state."""
        return columns_of(self.phase)

    @property
    def reads(self):
        """The member of :data:`~dhp_torch.dynamics.reads.ACTION_READS`: what the action reads beside z(k)."""
        return reads_of(self.delayed)

    @property
    def clock(self) -> int:
        """Columns beside the state in a window entry and at the end of each network's input (0 for
        the paper's view, the clock's 2 for a phase-aware one)."""
        return self.columns.width

    @property
    def width(self) -> int:
        """Columns of a window entry: n, and those beside the state."""
        return self.n + self.clock

    def clocked(self, window: torch.Tensor, k: torch.Tensor | int) -> torch.Tensor:
        """A plain window ``(..., L, n)`` at step(s) ``k`` as this view's windows are: with the columns
        of its member (a phase-aware view's: each entry's clock), else itself."""
        return self.columns.at_steps(self, window, k)

    def with_clock(self, omega) -> StateView:
        """This view with its members' ω, as its member takes them (the paper's view: itself)."""
        return self.columns.bind(self, omega)

    def physical(self, x: torch.Tensor) -> torch.Tensor:
        """The state of an entry ``(..., width)`` without the columns beside it, ``(..., n)``."""
        return x[..., : self.n]

    def _with_clock(self, X: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        """A network input ``X`` with x(k)'s columns beside the state appended."""
        return self.columns.append(self, X, window)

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
        return {"kind": self.kind, "n": self.n, **self.columns.info(self)}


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
        return self.critic_in + self.reads.width(self)

    def window_input(self, window: torch.Tensor) -> torch.Tensor:
        """z(k) = [x(k), …, x(k−b)] flattened, without the clocks, ``(..., n(b+1))``."""
        if window.shape[-2] < self.b + 1:
            raise ValueError(f"the window view needs b+1={self.b + 1} states, got {window.shape[-2]}")
        return self.physical(window[..., : self.b + 1, :]).flatten(-2)

    def critic_input(self, window: torch.Tensor) -> torch.Tensor:
        return self._with_clock(self.window_input(window), window)

    def action_input(self, window: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        return self._with_clock(self.reads.action_input(self, self.window_input(window), x_del), window)

    def info(self) -> dict:
        return {**super().info(), "b": self.b, **self.reads.info()}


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


def sized_view(sizes: bool, delay, eval_delay, clocked: bool, sized_budget: bool = True) -> str:
    """``algo.state: null`` (the DHP default): the view sized from the run (issue 35), chosen on the
    development half of the plant suite (:mod:`dhp_torch.benchmarks`).

    - ``window`` where the run sizes its settings (``sizes``: not ``sizing=paper``), reads the clock of
      k (``clocked``: the planning mode sized to a periodic F(k), :mod:`dhp_torch.dynamics.spread`)
      under one constant training delay, and is evaluated at that delay: the development plants that
      read it came within 0.3 % of J* (:data:`~dhp_torch.dynamics.operating_box.WINDOW_I_MAX_FLOOR`).
    - ``both`` where it sizes its settings under a delay that changes (Rand[a, b], a time-varying
      τ(k), several constant ones), evaluated within its bound: it trains the paper's view and the
      window and keeps the one the identified model rates better (:mod:`dhp_torch.pipeline.views`):
      the window gained 3.6 % on ``random_delay_cos``, but on Example 2 under Rand[1, 5] it did not
      converge (J 14.6-17.8 against 10.9-11.0).
    - ``both`` too where it sizes its settings under one constant delay τ ≥ :data:`BOTH_TAU`, does not
      read the clock, and is evaluated at that delay: the window gained most where the paper's view
      leaves out the most states (drawn plants at τ = 4: ``fresh_154`` +56.6 % → +0.1 % of J*).
    - ``fallback`` where it sizes its settings and its budget (``sized_budget``: no ``trainer.i_max``
      given) under one constant τ < :data:`BOTH_TAU`, without the clock, evaluated at it: the paper's
      view, and the window where a member of it does not converge. Chosen on 94 drawn plants at τ ≤ 2
      (read before): of 23 seeds not converged the window was kept on 19, better on the plant on 17.
    - ``current``, the paper's view, otherwise; not at another constant evaluation delay (Example 1's
      window trained at τ = 2 does not settle at τ = 0)."""
    if not sizes:
        return "current"
    taus = set(delay.values())  # (a schedule's values are drawn over many steps: only when needed)
    if len(taus) > 1:
        return "both" if eval_delay.bound <= delay.bound else "current"
    if set(eval_delay.values()) != taus:
        return "current"
    if clocked:
        return "window"
    if min(taus) >= BOTH_TAU:
        return "both"
    return "fallback" if sized_budget else "current"


def why_both(delay) -> str:
    """Why :func:`sized_view` trains both views under ``delay`` (a line of the run says so)."""
    taus = sorted(set(delay.values()))
    if len(taus) > 1:
        return "the delay changes from step to step"
    if taus[0] < BOTH_TAU:
        return f"the delay is one constant τ = {taus[0]}"
    return f"the paper's view leaves out the {taus[0] - 1} states between x(k) and x(k−{taus[0]})"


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
    clock = columns_of(info.get("phase") if info else 0).read(info)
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
            f"train it with algo.window ≥ {delay.bound}, or in the paper's view (algo.state=current)",
        )
