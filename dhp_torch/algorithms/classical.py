"""Classical comparators: zero input, output feedback of [11], the exact delay-augmented LQR."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.config import ConfigError, affordable, integer, matrix
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.delays import ConstantDelay, DelaySchedule
from dhp_torch.plants import Plant


class ZeroController(Controller):
    """u(k) = 0: the open-loop plant."""

    name = "zero"

    def __init__(self, plant: Plant, delay: DelaySchedule | None = None) -> None:
        self.m = plant.m

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        return window.new_zeros(window.shape[0], self.m)


class OutputFeedback(Controller):
    """u(k) = −F · y(k) with y = x[outputs] (the reactor baseline of [11]: F = 4, y = x1, v = 0).

    ``F`` is m×p for p measured states; a scalar is used for every input.
    """

    name = "output_feedback"

    def __init__(
        self,
        plant: Plant,
        delay: DelaySchedule | None = None,
        F: float | Sequence = 4.0,
        outputs: Sequence[int] = (0,),
    ) -> None:
        if isinstance(outputs, int | float):  # one index written as a scalar
            outputs = [outputs]
        if not isinstance(outputs, Sequence) or isinstance(outputs, str):
            raise ConfigError("controller.outputs", f"expected a list of state indices, got {outputs!r}")
        self.outputs = [integer(i, "controller.outputs", minimum=0) for i in outputs]
        if not self.outputs or max(self.outputs) >= plant.n:
            raise ConfigError("controller.outputs", f"state indices must be in 0…{plant.n - 1}")
        p = len(self.outputs)
        F = matrix(F, "controller.F")
        self.F = F.expand(plant.m, p).clone() if F.numel() == 1 else matrix(F, "controller.F", (plant.m, p))

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        return -window[:, 0, self.outputs] @ self.F.T

    def info(self) -> dict:
        return {"F": self.F.tolist(), "outputs": self.outputs}


class AugmentedGain(Controller):
    """u = −K z(k) on the delay-augmented state z = [x(k), …, x(k−τ)], with the quadratic value
    z0ᵀPz0 − γ² Σ φᵀφ of its design (the LQRs below); subclasses set ``tau``, ``K``, ``P``, ``gamma2``."""

    tau: int
    K: torch.Tensor
    P: torch.Tensor
    gamma2: float

    @staticmethod
    def design_delay(delay: DelaySchedule | None, tau: int | None) -> tuple[int, str]:
        """(τ the gain is designed for, the key that set it): ``controller.tau`` if given, else the
        evaluation delay when it is constant, else its bound b."""
        if tau is not None:
            return integer(tau, "controller.tau", minimum=0), "controller.tau"
        if delay is None:
            raise ConfigError("controller.tau", "set controller.tau or pass an evaluation delay")
        tau = delay.tau if isinstance(delay, ConstantDelay) else delay.bound
        return integer(tau, delay.bound_key, minimum=0), delay.bound_key

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        return -self.z(window) @ self.K.T

    def z(self, window: torch.Tensor) -> torch.Tensor:
        """z(k) = [x(k), …, x(k−τ)] ``(batch, n(τ+1))`` from a newest-first window."""
        return window[:, : self.tau + 1].flatten(1)

    def value(self, window: torch.Tensor) -> torch.Tensor:
        """J predicted from the window at k = 0: z0ᵀPz0 − γ² Σ_{s=−τ}^{−1} φ(s)ᵀφ(s), ``(batch,)``
        (the mean J for a design under multiplicative noise)."""
        z = self.z(window)
        hist = window[:, 1 : self.tau + 1]
        return ((z @ self.P) * z).sum(-1) - self.gamma2 * (hist * hist).sum((-1, -2))


class AugmentedLQR(AugmentedGain):
    """Exact LQR of the nominal linear plant with constant delay τ, on z = [x(k), …, x(k−τ)].

    z(k+1) = Φ z(k) + Γ u(k) with Φ's first block row [A, 0, …, 0, Ad] and shifts below, Γ = [B; 0].
    The γ² term of eq. (2) sums, under constant τ, to −γ² Σ_{k≥0} x(k)ᵀx(k) plus a constant of the
    history, so the stage weight is blkdiag(Q − γ²I, 0, …) and, for the closed loop u = −K z,

        J = z0ᵀ P z0 − γ² Σ_{s=−τ}^{−1} φ(s)ᵀφ(s).

    ``P`` and ``K`` come from python-control's ``dlqr``; λ = ∂V/∂z = 2 P z is the known answer that
    DHP tests use. τ defaults to the evaluation delay when it is constant, else to its bound b.
    The plant guarantees Q − γ²I ≻ 0 (see :class:`~dhp_torch.plants.base.Plant`).
    """

    name = "lqr"

    def __init__(self, plant: Plant, delay: DelaySchedule | None = None, tau: int | None = None) -> None:
        self.tau, key = self.design_delay(delay, tau)
        self.history_len = self.tau
        A, Ad, B = (M.numpy() for M in plant.nominal_linear())
        n = B.shape[0]
        N = n * (self.tau + 1)
        # python-control's dlqr (scipy's Riccati solver) peaks at about 56 N×N float64 arrays
        affordable(56 * N * N, key, f"the LQR of the delay-augmented state (n(τ+1) = {N} states)")
        Q_eff = plant.Q.numpy() - plant.gamma2 * np.eye(n)
        self.Phi, self.Gamma = augment(A, Ad, B, self.tau)
        Qz = np.zeros((N, N))
        Qz[:n, :n] = Q_eff
        self.Qz = Qz
        import control  # python-control (and SciPy) only where an LQR is designed: off the training path

        K, P, _ = control.dlqr(self.Phi, self.Gamma, Qz, plant.R.numpy())
        self.K = torch.as_tensor(np.asarray(K), dtype=DTYPE)
        self.P = torch.as_tensor(np.asarray(P), dtype=DTYPE)
        self.gamma2 = plant.gamma2

    def info(self) -> dict:
        return {"tau": self.tau, "K": self.K.tolist()}


def augment(A: np.ndarray, Ad: np.ndarray, B: np.ndarray, tau: int) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) of the delay-augmented system for constant τ (τ = 0 gives A + Ad, B)."""
    n, m = B.shape
    if tau == 0:
        return A + Ad, B
    N = n * (tau + 1)
    Phi = np.zeros((N, N))
    Phi[:n, :n] = A
    Phi[:n, -n:] = Ad
    Phi[n:, :-n] = np.eye(n * tau)
    Gamma = np.zeros((N, m))
    Gamma[:n] = B
    return Phi, Gamma
