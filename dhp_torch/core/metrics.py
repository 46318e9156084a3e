"""Settling time, steady-state error and cost of a closed-loop run (README, Metrics).

All functions take one trajectory as arrays: x ``(N+1, n)`` holding x(0) … x(N), u ``(N, m)``,
x_del ``(N, n)``. Adapted from python-control's ``step_info`` to regulation towards x = 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

SETTLING_BAND = 0.02
"""t_s uses the band ‖x(j)‖∞ ≤ 2 % of ‖x(0)‖∞."""
STEADY_STATE_WINDOW = 10
"""e_ss averages the last 10 states."""


def _relative_inf_norm(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return np.abs(x).max(axis=-1) / np.abs(x[0]).max()


def settling_time(x: np.ndarray, band: float = SETTLING_BAND) -> int | None:
    """Smallest k with ‖x(j)‖∞ ≤ band·‖x(0)‖∞ for every j ≥ k up to the horizon (an integer step).

    ``None`` when the last state is outside the band or any state is non-finite (a diverged run).
    """
    r = _relative_inf_norm(x)
    if not np.all(np.isfinite(r)) or r[-1] > band:
        return None
    outside = np.flatnonzero(r > band)
    return int(outside[-1] + 1) if outside.size else 0


def settling_band(x: np.ndarray, band: float = SETTLING_BAND) -> float:
    """The half-width band·‖x(0)‖∞ of the settling band (the ±2 % band drawn in state figures)."""
    return float(band * np.abs(np.asarray(x, dtype=np.float64)[0]).max())


def steady_state_error(x: np.ndarray, window: int = STEADY_STATE_WINDOW) -> float:
    """e_ss in %: 100 · mean over the last ``window`` states of ‖x(j)‖∞ / ‖x(0)‖∞."""
    r = _relative_inf_norm(x)
    if not np.all(np.isfinite(r)):
        return math.nan
    return float(100.0 * r[-window:].mean())


def cost(
    x: np.ndarray, u: np.ndarray, x_del: np.ndarray, Q: np.ndarray, R: np.ndarray, gamma2: float
) -> float:
    """J = Σ_{k=0}^{N−1} x(k)ᵀQx(k) + u(k)ᵀRu(k) − γ² x(k−τ(k))ᵀx(k−τ(k)), eq. (2)."""
    return float(costs(x, u, x_del, Q, R, gamma2))


def costs(
    x: np.ndarray, u: np.ndarray, x_del: np.ndarray, Q: np.ndarray, R: np.ndarray, gamma2: float
) -> np.ndarray:
    """J of eq. (2) of every trajectory of a batch: x ``(..., N+1, n)``, u ``(..., N, m)``, x_del
    ``(..., N, n)`` → ``(...)``; each entry is exactly what :func:`cost` gives for its trajectory."""
    x = np.asarray(x)[..., : u.shape[-2], :]
    stage = (
        np.einsum("...ki,ij,...kj->...k", x, Q, x)
        + np.einsum("...ki,ij,...kj->...k", u, R, u)
        - gamma2 * np.einsum("...ki,...ki->...k", x_del, x_del)
    )
    return stage.sum(-1)


def settled(x: np.ndarray, band: float = SETTLING_BAND) -> np.ndarray:
    """Per trajectory of x ``(..., N+1, n)``: whether :func:`settling_time` is defined (every state
    finite, the last within the band)."""
    x = np.asarray(x, dtype=np.float64)
    r = np.abs(x).max(axis=-1) / np.abs(x[..., :1, :]).max(axis=-1)
    return np.isfinite(r).all(-1) & ~(r[..., -1] > band)


def fixed_cost(x: np.ndarray, x_del: np.ndarray, tau: np.ndarray, Q: np.ndarray, gamma2: float) -> float:
    """c: the part of J of eq. (2) that no input sequence changes, from one run ``x`` (N+1, n),
    ``x_del`` (N, n), ``tau`` (N,).

    x(0) is given, and so is x(k−τ(k)) wherever k − τ(k) ≤ 0 (x(0) or the history φ); every later state
    depends on u(0) on. So c = x(0)ᵀQx(0) − γ² Σ_{k: k−τ(k) ≤ 0} ‖x(k−τ(k))‖²: under a constant τ from
    φ(s) = x0, c = x0ᵀQx0 − γ²(τ + 1)‖x0‖². J − c is the part a controller can change, and the gap on
    it is (J − c)/(J* − c) − 1 (:func:`controllable_gap`)."""
    x, x_del, tau = np.asarray(x), np.asarray(x_del), np.asarray(tau)
    given = np.arange(len(tau)) - tau <= 0
    return float(x[0] @ np.asarray(Q) @ x[0] - gamma2 * (x_del[given] ** 2).sum())


def least_cost(J_star: float, J: Iterable[float | None]) -> float:
    """The bound a gap is read against: the optimiser's J* or, where a controller's J of ``J`` is lower
    (the optimiser of the clairvoyant bound stopped above it), that J, the least cost found. A gap to a
    J* above a controller's own J would say the controller beats the optimum."""
    return min([J_star, *(j for j in J if j is not None and math.isfinite(j))])


def gap(J: float | None, J_star: float) -> float | None:
    """J/J* − 1, the relative gap to the clairvoyant bound (``None`` without a J or for J* ≤ 0)."""
    return None if J is None or not J_star > 0 else J / J_star - 1.0


def controllable_gap(J: float | None, J_star: float, c: float) -> float | None:
    """(J − c)/(J* − c) − 1, the gap on the part of J a controller can change (:func:`fixed_cost`);
    ``None`` without a J or for J* − c ≤ 0."""
    return None if J is None or not J_star - c > 0 else (J - c) / (J_star - c) - 1.0


def summarize(
    x: np.ndarray,
    u: np.ndarray,
    x_del: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    gamma2: float,
    diverged: bool,
) -> dict:
    """The metrics.json core: settling_time (an int, None if undefined), steady_state_error_pct, cost, …"""
    t_s = settling_time(x)
    e_ss = steady_state_error(x)
    J = cost(x, u, x_del, Q, R, gamma2)
    return {
        "settling_time": None if diverged else t_s,
        "steady_state_error_pct": None if diverged or math.isnan(e_ss) else e_ss,
        "cost": None if diverged or not math.isfinite(J) else J,
        "diverged": bool(diverged),
        "settled": bool(not diverged and t_s is not None),
        "horizon": len(u),
    }
