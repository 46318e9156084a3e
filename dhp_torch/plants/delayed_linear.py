"""The plant class of eq. (1): linear delayed dynamics, norm-bounded uncertainty, nonlinear f."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence

import torch

from dhp_torch.config import ConfigError, matrix
from dhp_torch.plants.base import Plant, UncertaintyStructure
from dhp_torch.plants.nonlinearities import callable_spec, resolve
from dhp_torch.plants.uncertainty import Uncertainty


class DelayedLinearPlant(Plant):
    """x(k+1) = (A+ΔA)x(k) + (Ad+ΔAd)x(k−τ(k)) + (B+ΔB)u(k) + f(x(k), x(k−τ(k))), eq. (1).

    The uncertainty is ΔA = H F(k) E1, ΔB = H F(k) E2, ΔAd = H F(k) Ed with a scalar F(k)
    (only E2 ↔ B and Ed ↔ Ad fit the examples' sizes).

    Shapes: A, Ad (n, n); B (n, m); H (n, p); E1 (p, n); E2 (p, m); Ed (p, n). ``step`` maps
    ``(batch, n), (batch, n), (batch, m), (batch,)`` to ``(batch, n)``; dt is ``None``.
    """

    def __init__(
        self,
        A: Sequence,
        Ad: Sequence,
        B: Sequence,
        H: Sequence | None = None,
        E1: Sequence | None = None,
        E2: Sequence | None = None,
        Ed: Sequence | None = None,
        uncertainty: dict | None = None,
        f: str | Callable | None = None,
        name: str = "delayed_linear",
        **common,
    ) -> None:
        self.A = matrix(A, "plant.A")
        n = self.A.shape[0]
        if self.A.shape != (n, n):
            raise ConfigError("plant.A", f"must be square n×n, got {self.A.shape[0]}×{self.A.shape[1]}")
        self.Ad = matrix(Ad, "plant.Ad", (n, n))
        self.B = matrix(B, "plant.B", (n, None))
        m = self.B.shape[1]
        # no H: no uncertainty (p = 1, all gains zero) and no declared structure
        self.declared = H is not None
        self.H = torch.zeros(n, 1, dtype=torch.float64) if H is None else matrix(H, "plant.H", (n, None))
        p = self.H.shape[1]
        self.E1 = self._uncertainty_gain(E1, "plant.E1", p, n)
        self.E2 = self._uncertainty_gain(E2, "plant.E2", p, m)
        self.Ed = self._uncertainty_gain(Ed, "plant.Ed", p, n)
        self.F = _uncertainty(uncertainty)
        self.f = resolve(f, n)
        self.f_spec = callable_spec(f) if callable(f) else (f or "zero")
        super().__init__(name=name, n=n, m=m, **common)

    @staticmethod
    def _uncertainty_gain(value, key: str, rows: int, cols: int) -> torch.Tensor:
        # Ed = 0 in Example 2 is written as a scalar: a scalar zero means "all zero".
        if value is None or (isinstance(value, int | float) and not isinstance(value, bool) and value == 0):
            return torch.zeros(rows, cols, dtype=torch.float64)
        return matrix(value, key, (rows, cols))

    def step(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        F = self.F(self._k(k, x.shape[0])).unsqueeze(-1)  # (batch, 1): F(k) I_p
        nominal = x @ self.A.T + x_del @ self.Ad.T + u @ self.B.T
        delta = (F * (x @ self.E1.T + x_del @ self.Ed.T + u @ self.E2.T)) @ self.H.T
        return nominal + delta + self.f(x, x_del)

    def info(self) -> dict:
        return {**super().info(), "uncertainty": self.F.kind, "f": self.f_spec}

    def uncertainty_structure(self) -> UncertaintyStructure | None:
        """H and g = E1 x(k) + Ed x(k−τ) + E2 u(k) of eq. (1); ``None`` for a plant without ``H``."""
        if not self.declared:
            return None
        E1, Ed, E2 = self.E1, self.Ed, self.E2
        return UncertaintyStructure(self.H, lambda x, x_del, u: x @ E1.T + x_del @ Ed.T + u @ E2.T)

    def nominal_linear(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.A, self.Ad, self.B


def _uncertainty(cfg: Mapping | None) -> Uncertainty:
    """F(k) from ``plant.uncertainty``; an unknown field is named as ``plant.uncertainty.<field>``."""
    if not isinstance(cfg, Mapping | None):
        raise ConfigError("plant.uncertainty", f"expected a mapping such as {{kind: cos}}, got {cfg!r}")
    cfg = dict(cfg or {})
    allowed = list(inspect.signature(Uncertainty).parameters)
    for name in cfg:
        if name not in allowed:
            raise ConfigError(f"plant.uncertainty.{name}", f"is not a setting; allowed: {', '.join(allowed)}")
    return Uncertainty(**cfg)
