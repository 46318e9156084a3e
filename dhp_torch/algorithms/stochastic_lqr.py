r"""The LQR of the delay-augmented nominal plant with multiplicative noise: ``controller=stochastic_lqr``.

The like-for-like comparator of DHP with ``algo.uncertainty=expected``: it knows what ``expected``
knows, the nominal linear plant (A, Ad, B), the structure H, E1, E2, Ed of eq. (1) and the law of
F(k) = f(k) I_p, with f(k) independent over the steps, E f = 0, E f² = σ²:

- ``uniform`` (the package's ``scalar``): f uniform in [−1, 1], σ² = 1/3;
- ``arcsine``: f = cos θ with θ uniform, the law of cos k or sin k over the steps, σ² = 1/2.

With z(k) = [x(k), …, x(k−τ)] and (Φ, Γ) of :func:`~dhp_torch.algorithms.classical.augment`,

    z(k+1) = (Φ + f(k) Φ₁) z(k) + (Γ + f(k) Γ₁) u(k),

where Φ₁ has the first block row [H E1, 0, …, 0, H Ed] (H(E1 + Ed) for τ = 0) and zeros below, and
Γ₁ = [H E2; 0]. The E's are the Jacobians at the origin of the plant's declared uncertainty term g
(:meth:`~dhp_torch.plants.Plant.uncertainty_structure`): exactly E1, Ed, E2 for eq. (1), zero for the
reactor's quadratic g. Stage weight blkdiag(Q − γ²I, 0, …) and R as for the nominal LQR. Since f(k) is
independent of z(k) and has mean 0, E[zᵀ(k+1) P z(k+1)] has no cross term between Φ and Φ₁, and
dynamic programming gives the generalised Riccati equation

    S = R + ΓᵀPΓ + σ²Γ₁ᵀPΓ₁,   L = ΓᵀPΦ + σ²Γ₁ᵀPΦ₁,   K = S⁻¹L,                           (GR-K)
    P = Qz + ΦᵀPΦ + σ²Φ₁ᵀPΦ₁ − LᵀS⁻¹L,                                                   (GR)

with u = −K z. The closed loop is mean-square stable when the second moment X(k) = E z zᵀ, which
obeys X(k+1) = A_c X Aᶜᵀ + σ² A_n X A_nᵀ with A_c = Φ − ΓK, A_n = Φ₁ − Γ₁K, decays, i.e. when the
mean-square spectral radius ρ(A_c ⊗ A_c + σ² A_n ⊗ A_n) < 1. Then the mean cost from z0 is
z0ᵀPz0 − γ² Σ_{s=−τ}^{−1} φ(s)ᵀφ(s), as for the nominal LQR.

Solver: the Riccati map (GR) iterated from P = Qz (value iteration, non-decreasing in P) until its
gain is mean-square stabilising, then policy iteration (Newton's method on (GR): the generalised
Lyapunov equation P = Qz + KᵀRK + A_cᵀPA_c + σ²A_nᵀPA_n of the current gain, solved exactly, then
(GR-K)) to machine precision. Where no mean-square stabilising gain exists the value iteration
grows without bound; that is reported, never a gain that does not stabilise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dhp_torch.algorithms.classical import AugmentedGain, augment
from dhp_torch.config import ConfigError, affordable, integer, one_of
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.plants import Plant

LAWS = ("uniform", "arcsine", "scalar")
"""``controller.distribution``; ``scalar`` is the package's name (``algo.distribution``) of ``uniform``."""
VARIANCE = {"uniform": 1.0 / 3.0, "scalar": 1.0 / 3.0, "arcsine": 0.5}
"""σ² = E f²: 1/3 for f uniform in [−1, 1], 1/2 for f = cos θ with θ uniform."""
VALUE_ITERATIONS = 20_000
"""Riccati-map steps allowed before a mean-square stabilising gain must have appeared (about 3 s; a
plant just inside the boundary, ρ_ms = 1 − 1e-5 at the solution, has one after 512 steps)."""
DIVERGED = 1e12
"""tr P / tr Qz above this: the value iteration is taken to diverge (no finite mean cost)."""
NEWTON_ITERATIONS = 100
RTOL = 1e-12
"""Relative change of P at which policy iteration stops; (GR) must then hold to :data:`RESIDUAL_TOL`."""
RESIDUAL_TOL = 1e-9


class NoSolutionError(Exception):
    """No mean-square stabilising solution of (GR) was found; the message says why."""


@dataclass(frozen=True)
class NoisySystem:
    """z(k+1) = (Φ + f Φ₁) z + (Γ + f Γ₁) u with E f = 0, E f² = σ², stage cost zᵀQz z + uᵀRu.

    Shapes: Φ, Φ₁, Qz ``(N, N)``; Γ, Γ₁ ``(N, m)``; R ``(m, m)``; numpy float64.
    """

    Phi: np.ndarray
    Gamma: np.ndarray
    Phi1: np.ndarray
    Gamma1: np.ndarray
    Qz: np.ndarray
    R: np.ndarray
    sigma2: float

    def gain(self, P: np.ndarray) -> np.ndarray:
        """K of (GR-K) for the value matrix P, ``(m, N)``."""
        S, L = self._SL(P)
        return np.linalg.solve(S, L)

    def riccati(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step of the Riccati map (GR): (P⁺, K) with K the gain of P."""
        s2, Phi, Phi1 = self.sigma2, self.Phi, self.Phi1
        S, L = self._SL(P)
        K = np.linalg.solve(S, L)
        P_next = self.Qz + Phi.T @ P @ Phi + s2 * Phi1.T @ P @ Phi1 - L.T @ K  # eq. (GR)
        return _sym(P_next), K

    def _SL(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s2, G, G1 = self.sigma2, self.Gamma, self.Gamma1
        S = self.R + G.T @ P @ G + s2 * G1.T @ P @ G1  # eq. (GR-K)
        L = G.T @ P @ self.Phi + s2 * G1.T @ P @ self.Phi1
        return S, L

    def closed_loop(self, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A_c, A_n) = (Φ − ΓK, Φ₁ − Γ₁K) of u = −K z."""
        return self.Phi - self.Gamma @ K, self.Phi1 - self.Gamma1 @ K

    def ms_radius(self, K: np.ndarray) -> float:
        """ρ(A_c ⊗ A_c + σ² A_n ⊗ A_n): the closed loop is mean-square stable iff < 1."""
        Ac, An = self.closed_loop(K)
        T = np.kron(Ac, Ac) + self.sigma2 * np.kron(An, An)
        return float(np.max(np.abs(np.linalg.eigvals(T))))

    def cost(self, K: np.ndarray) -> np.ndarray:
        """P with E Σ_k (zᵀQz z + uᵀRu) = z0ᵀPz0 under u = −K z (K mean-square stabilising).

        The generalised Lyapunov equation P = Qz + KᵀRK + A_cᵀPA_c + σ²A_nᵀPA_n, solved as one
        linear system in vec P (row-major vec(AᵀPA) = (Aᵀ ⊗ Aᵀ) vec P).
        """
        Ac, An = self.closed_loop(K)
        N = Ac.shape[0]
        W = self.Qz + K.T @ self.R @ K
        M = np.eye(N * N) - np.kron(Ac.T, Ac.T) - self.sigma2 * np.kron(An.T, An.T)
        return _sym(np.linalg.solve(M, W.reshape(-1)).reshape(N, N))

    def residual(self, P: np.ndarray) -> float:
        """‖(GR)(P) − P‖ / ‖P‖ (Frobenius)."""
        return float(np.linalg.norm(self.riccati(P)[0] - P) / max(np.linalg.norm(P), 1e-300))


@dataclass(frozen=True)
class Solution:
    """The stabilising solution of (GR): P ``(N, N)``, K ``(m, N)``, ρ_ms < 1, and how it was found."""

    P: np.ndarray
    K: np.ndarray
    ms_radius: float
    value_iterations: int
    newton_iterations: int
    residual: float


def solve(system: NoisySystem, max_iter: int = VALUE_ITERATIONS) -> Solution:
    """The mean-square stabilising solution of (GR) (module docstring), or :class:`NoSolutionError`."""
    P = system.Qz.copy()
    scale = max(float(np.trace(system.Qz)), 1e-300)
    check = 1  # the ρ_ms test costs an eigendecomposition of N² × N²: at steps 1, 2, 4, … then every 1024
    K = None
    for j in range(1, max_iter + 1):
        P, K = system.riccati(P)
        if not np.all(np.isfinite(P)) or np.trace(P) > DIVERGED * scale:
            raise NoSolutionError(
                f"the Riccati iteration from P = Qz diverges (tr P > {DIVERGED:g}·tr Qz after {j} steps)"
            )
        if j == check:
            check = j * 2 if j < 1024 else j + 1024
            if system.ms_radius(K) < 1:
                break
    else:
        raise NoSolutionError(
            f"no mean-square stabilising gain after {max_iter} Riccati steps from P = Qz "
            f"(tr P / tr Qz = {np.trace(P) / scale:.3g}, non-decreasing)"
        )
    value_iterations = j
    newton = 0
    while newton < NEWTON_ITERATIONS:  # policy iteration: the cost of K, then the gain of that cost
        newton += 1
        P_next = system.cost(K)
        K = system.gain(P_next)
        change = np.linalg.norm(P_next - P) / np.linalg.norm(P_next)
        P = P_next
        if change <= RTOL:
            break
    rho = system.ms_radius(K)
    res = system.residual(P)
    if not rho < 1 or not res <= RESIDUAL_TOL or not np.all(np.isfinite(P)):
        raise NoSolutionError(f"policy iteration ended with ρ_ms = {rho:.6g}, residual of (GR) = {res:.3g}")
    return Solution(P, K, rho, value_iterations, newton, res)


def noisy_system(
    plant: Plant, tau: int, distribution: str, key: str = "controller.distribution"
) -> NoisySystem:
    """(Φ, Γ, Φ₁, Γ₁, Qz, R, σ²) of ``plant`` at constant delay τ under the law ``distribution``.

    Raises :class:`ConfigError` naming ``controller`` for a plant without an uncertainty structure.
    """
    law = one_of(distribution, key, LAWS)
    structure = plant.uncertainty_structure()
    if structure is None:
        raise ConfigError(
            "controller",
            f"stochastic_lqr needs the plant's uncertainty structure (eq. (1): H, E1, E2, Ed), but plant "
            f"{plant.name!r} declares none; use controller=lqr",
        )
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    n, m = B.shape
    H = structure.H.numpy()
    zeros = (torch.zeros(n, dtype=DTYPE), torch.zeros(n, dtype=DTYPE), torch.zeros(m, dtype=DTYPE))
    # the E's as the Jacobians of g at the origin: the linear part of the declared uncertainty
    E1, Ed, E2 = (J.numpy() for J in torch.autograd.functional.jacobian(structure.term, zeros))
    Phi, Gamma = augment(A, Ad, B, tau)
    Phi1, Gamma1 = np.zeros_like(Phi), np.zeros_like(Gamma)
    if tau == 0:
        Phi1[:] = H @ (E1 + Ed)
    else:
        Phi1[:n, :n] = H @ E1
        Phi1[:n, -n:] = H @ Ed
    Gamma1[:n] = H @ E2
    N = Phi.shape[0]
    Qz = np.zeros((N, N))
    Qz[:n, :n] = plant.Q.numpy() - plant.gamma2 * np.eye(n)
    return NoisySystem(Phi, Gamma, Phi1, Gamma1, Qz, plant.R.numpy(), VARIANCE[law])


def _affordable(n: int, tau: int, key: str) -> None:
    N = n * (tau + 1)
    # the N² × N² Kronecker matrices of ρ_ms and of the generalised Lyapunov solve, a few at a time
    affordable(4 * N**4, key, f"the stochastic LQR of the delay-augmented state (n(τ+1) = {N} states)")


def stochastic_lqr_exists(plant: Plant, tau: int, distribution: str) -> tuple[bool, str]:
    """(True, "") if the mean-square stabilising stochastic LQR exists at constant delay τ, else
    (False, reason): for a report's table cell ("does not exist")."""
    tau = integer(tau, "controller.tau", minimum=0)
    _affordable(plant.n, tau, "controller.tau")
    try:
        solve(noisy_system(plant, tau, distribution))
    except NoSolutionError as exc:
        return False, str(exc)
    return True, ""


class StochasticLQR(AugmentedGain):
    """u = −K z, the LQR of the delay-augmented nominal plant with multiplicative noise (module docstring).

    Parameters
    ----------
    plant
        A plant that declares its uncertainty structure H, g (eq. (1)); f is ignored.
    delay
        The evaluation delay; τ defaults to it when constant, else to its bound b.
    tau
        The design delay τ of z = [x(k), …, x(k−τ)].
    distribution
        The law of f: ``uniform`` (alias ``scalar``, σ² = 1/3) or ``arcsine`` (σ² = 1/2).

    Attributes
    ----------
    P : (N, N) torch tensor
        The stabilising solution of (GR), N = n(τ+1).
    K : (m, N) torch tensor
        The gain of u = −K z.
    ms_radius : float
        ρ(A_c ⊗ A_c + σ² A_n ⊗ A_n) < 1 of the closed loop.

    Raises
    ------
    ConfigError
        ``controller`` for a plant without an uncertainty structure; ``controller.distribution`` (with
        the delay) where no mean-square stabilising gain exists under that law at that delay.
    """

    name = "stochastic_lqr"

    def __init__(
        self,
        plant: Plant,
        delay: DelaySchedule | None = None,
        tau: int | None = None,
        distribution: str = "uniform",
    ) -> None:
        self.tau, key = self.design_delay(delay, tau)
        self.history_len = self.tau
        self.distribution = one_of(distribution, "controller.distribution", LAWS)
        _affordable(plant.n, self.tau, key)
        self.system = noisy_system(plant, self.tau, self.distribution)
        try:
            sol = solve(self.system)
        except NoSolutionError as exc:
            raise ConfigError(
                "controller.distribution",
                f"no mean-square stabilising stochastic LQR for plant {plant.name!r} under the "
                f"{self.distribution} law (σ² = {self.system.sigma2:.4g}) at delay τ = {self.tau} ({key}): "
                f"{exc}; try another law, delay or controller=lqr",
            ) from None
        self.solution = sol
        self.P = torch.as_tensor(sol.P, dtype=DTYPE)
        self.K = torch.as_tensor(sol.K, dtype=DTYPE)
        self.ms_radius = sol.ms_radius
        self.gamma2 = plant.gamma2

    def info(self) -> dict:
        law = "uniform" if self.distribution == "scalar" else self.distribution
        return {
            "tau": self.tau,
            "K": self.K.tolist(),
            "distribution": law,
            "sigma2": self.system.sigma2,
            "ms_radius": self.ms_radius,
        }


def _sym(M: np.ndarray) -> np.ndarray:
    return (M + M.T) / 2
