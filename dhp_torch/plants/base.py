"""The interface every plant implements, and the cost-and-history data it carries."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import torch

from dhp_torch.config import ConfigError, affordable, integer, matrix, number, positive_definite, vector
from dhp_torch.core.divergence import DIVERGENCE_LIMIT
from dhp_torch.core.paths import check_name


@dataclass(frozen=True)
class UncertaintyStructure:
    """The known shape of a plant's uncertainty: x(k+1) = nominal + H F(k) g(x(k), x(k−τ(k)), u(k)).

    Eq. (1): g = E1 x(k) + Ed x(k−τ) + E2 u(k), so that H F g = ΔA x(k) + ΔAd x(k−τ) + ΔB u(k); the
    admissible F(k) are the p × p matrices with F(k)ᵀF(k) ≤ I. ``H`` is ``(n, p)``; ``term`` maps
    ``(..., n), (..., n), (..., m)`` to g ``(..., p)`` and must be differentiable.
    """

    H: torch.Tensor
    term: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]

    @property
    def p(self) -> int:
        return self.H.shape[1]


class Plant(ABC):
    """A discrete-time plant with state delay, x(k+1) = step(x(k), x(k−τ(k)), u(k), k).

    Subclasses implement :meth:`step` and :meth:`nominal_linear`; this base class holds what every
    plant config carries besides its dynamics: the cost (2) weights Q, R, γ², the initial history
    φ(s), the evaluation horizon N and the operating box used to sample identification data.

    Checked when built: γ² < λ_min(Q), since under a constant delay the −γ² terms of (2) sum to
    −γ² Σ x(k)ᵀx(k) plus a constant of φ and J is unbounded below otherwise; x0 ≠ 0 and every state
    of φ within :data:`~dhp_torch.core.divergence.DIVERGENCE_LIMIT`, φ(0) = x0; a trajectory of N steps
    that fits in memory.

    Attributes
    ----------
    n, m : int
        State and input dimensions.
    dt : float or None
        Sampling time of a discretised continuous plant, ``None`` for a native discrete plant.
    """

    n: int
    m: int
    dt: float | None = None
    config: dict | None = None
    """The config the plant was built from (:func:`~dhp_torch.plants.build_plant`), else ``None``."""

    def __init__(
        self,
        name: str,
        n: int,
        m: int,
        x0: Sequence[float],
        Q: Sequence,
        R: Sequence,
        gamma2: float,
        horizon: int,
        history: Sequence[Sequence[float]] | None = None,
        box: dict | None = None,
    ) -> None:
        self.name = check_name(name, "plant.name")  # it names cache entries and report files
        self.n, self.m = n, m
        self.x0 = _within_limit(vector(x0, "plant.x0", n), "plant.x0")
        if not self.x0.any():
            raise ConfigError("plant.x0", "must not be 0: t_s and e_ss are measured relative to ‖x(0)‖∞")
        self.Q = positive_definite(matrix(Q, "plant.Q", (n, n)), "plant.Q")
        self.R = positive_definite(matrix(R, "plant.R", (m, m)), "plant.R")
        self.gamma2 = number(gamma2, "plant.gamma2", minimum=0.0)
        # Under a constant delay the −γ² x(k−τ)ᵀx(k−τ) terms of eq. (2) sum to −γ² Σ x(k)ᵀx(k) plus a
        # constant of the history: J is bounded below only when Q − γ²I ≻ 0.
        lam_min = float(torch.linalg.eigvalsh(self.Q).min())
        if self.gamma2 >= lam_min:
            raise ConfigError(
                "plant.gamma2",
                f"must be < λ_min(Q) = {lam_min:.6g} so that Q − γ²I ≻ 0 and the cost (2) is bounded "
                f"below; got {self.gamma2}",
            )
        self.horizon = integer(horizon, "plant.horizon", minimum=1)
        # x, x(k−τ), u and τ of one simulated trajectory
        trajectory = (self.horizon + 1) * (2 * n + m + 1)
        affordable(trajectory, "plant.horizon", f"a trajectory of {self.horizon} steps")
        self.history = None
        if history is not None:
            self.history = _within_limit(matrix(history, "plant.history", (None, n)), "plant.history")
            if not torch.equal(self.history[-1], self.x0):
                raise ConfigError(
                    "plant.history",
                    f"its last state is φ(0) = x(0) and must equal plant.x0={self.x0.tolist()}, "
                    f"got {self.history[-1].tolist()}",
                )
        if not isinstance(box, Mapping | None):
            raise ConfigError("plant.box", f"expected a mapping {{x: …, u: …}}, got {box!r}")
        self.box_auto = (
            box is None
        )  # sized from the plant's closed loop by a run (dhp_torch.dynamics.operating_box)
        self.box_record: dict | None = None
        self.sizing: dict | None = None  # the sizing model {b, linear, settling} (dynamics.operating_box)
        box = dict(box or {})
        self.box_x = _box(box.get("x", 1.5), "plant.box.x", n)
        self.box_u = _box(box.get("u", 2.0), "plant.box.u", m)
        if (self.box_x > DIVERGENCE_LIMIT).any():
            raise ConfigError(
                "plant.box.x", f"half-widths must be ≤ {DIVERGENCE_LIMIT:g} (the divergence limit)"
            )

    @abstractmethod
    def step(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """x(k+1) from x(k) ``(batch, n)``, x(k−τ(k)) ``(batch, n)``, u(k) ``(batch, m)``, k ``(batch,)``."""

    @abstractmethod
    def nominal_linear(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(A, Ad, B) of the nominal linear part: F = 0, f dropped (its Jacobian at 0)."""

    def uncertainty_structure(self) -> UncertaintyStructure | None:
        """H and g of the plant's uncertainty (:class:`UncertaintyStructure`), ``None`` where the plant
        declares none: then only ``algo.uncertainty=none`` applies."""
        return None

    def initial_history(self, b: int) -> torch.Tensor:
        """φ(s) for s = 0, −1, …, −b as a ``(b+1, n)`` tensor, newest first.

        ``plant.history`` lists states oldest first (s = −L+1 … 0) and must hold at least b+1 of
        them; without it φ(s) = x0 for every s (the paper's examples).
        """
        if self.history is None:
            return self.x0.expand(b + 1, self.n).clone()
        if self.history.shape[0] < b + 1:
            raise ConfigError(
                "plant.history",
                f"has {self.history.shape[0]} states but the delay bound b={b} needs b+1={b + 1}",
            )
        return self.history.flip(0)[: b + 1].clone()

    def info(self) -> dict:
        """JSON-ready facts about the plant for metrics.json (what a table's rows may vary)."""
        return {"name": self.name, "n": self.n, "m": self.m, "dt": self.dt}

    @staticmethod
    def _k(k: torch.Tensor | int, batch: int) -> torch.Tensor:
        k = torch.as_tensor(k)
        return k.expand(batch) if k.ndim == 0 else k

    def cost_terms(self, x: torch.Tensor, u: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        """Stage cost of eq. (2), xᵀQx + uᵀRu − γ² x(k−τ)ᵀx(k−τ), shape ``(batch,)``."""
        return ((x @ self.Q) * x).sum(-1) + ((u @ self.R) * u).sum(-1) - self.gamma2 * (x_del * x_del).sum(-1)


def _within_limit(values: torch.Tensor, key: str) -> torch.Tensor:
    """``values`` if every entry is within ±DIVERGENCE_LIMIT (a larger state counts as diverged)."""
    if (values.abs() > DIVERGENCE_LIMIT).any():
        raise ConfigError(
            key,
            f"entries must be within ±{DIVERGENCE_LIMIT:g}, the divergence limit (a larger state counts "
            f"as diverged); got {values.abs().max().item():g}",
        )
    return values


def _box(value, key: str, size: int) -> torch.Tensor:
    """Half-widths of the operating box: one for every coordinate, or ``size`` of them, all > 0."""
    b = vector(value, key)
    if b.numel() not in (1, size):
        raise ConfigError(key, f"expected one half-width or {size}, got {b.numel()}")
    if (b <= 0).any():
        raise ConfigError(key, "half-widths of the operating box must be > 0")
    return b.expand(size).clone()
