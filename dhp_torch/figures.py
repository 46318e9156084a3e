"""Figures in the style of the paper's: state trajectories x_i(k) over k, and the delay τ(k).

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot, so importing
the package never selects or changes a backend (a notebook's inline backend survives); saving
(:func:`dhp_torch.artifacts.save_figure`) renders through Agg on its own.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from dhp_torch.metrics import SETTLING_BAND, settling_band, settling_time

BAND_LABEL = f"±{SETTLING_BAND:.0%} band"
"""Legend label of the settling band: ‖x(j)‖∞ ≤ 2 % of ‖x(0)‖∞ (:func:`metrics.settling_time`)."""


def state_figure(
    x: np.ndarray,
    title: str = "",
    labels: list[str] | None = None,
    u: np.ndarray | None = None,
) -> Figure:
    """x_1(k) … x_n(k) over k (Figures 2, 4, 5, 6, 8, 9), with the settling band and t_s.

    Parameters
    ----------
    x
        One trajectory ``(N+1, n)``, x(0) … x(N).
    title
        Figure title.
    labels
        Legend names of the states (default x_1 … x_n).
    u
        The control ``(N, m)``, u(0) … u(N−1); when given, a second panel below shares k.

    The shaded band is ±2 % of ‖x(0)‖∞, the band of the settling time; a dashed line marks t_s
    when the run settles.
    """
    k = np.arange(x.shape[0])
    fig = Figure(figsize=(6, 3.6 if u is None else 5.0), layout="constrained")
    if u is None:
        ax = fig.subplots()
        axes = [ax]
    else:
        ax, ax_u = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1.4))
        axes = [ax, ax_u]
    for i in range(x.shape[1]):
        ax.plot(k, x[:, i], label=(labels[i] if labels else f"$x_{i + 1}$"), linewidth=1.4)
    half = settling_band(x)
    ax.axhspan(-half, half, color="tab:green", alpha=0.3, linewidth=0, label=BAND_LABEL)
    t_s = settling_time(x)
    if t_s is not None:
        ax.axvline(t_s, color="tab:green", linestyle="--", linewidth=1.0, label=f"$t_s$ = {t_s}")
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    ax.set_ylabel("state $x$")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=9)
    if u is not None:
        for j in range(u.shape[1]):
            ax_u.step(k[: len(u)], u[:, j], where="post", linewidth=1.2, label=f"$u_{j + 1}$")
        ax_u.axhline(0.0, color="0.6", linewidth=0.6)
        ax_u.set_ylabel("control $u$")
        ax_u.legend(loc="upper right", fontsize=9)
    for a in axes:
        a.grid(alpha=0.3)
    axes[-1].set_xlabel("time steps $k$")
    axes[-1].set_xlim(0, x.shape[0] - 1)
    return fig


def delay_figure(tau: np.ndarray, title: str = "time-varying delay", dt: float | None = None) -> Figure:
    """τ(k) in steps as a step plot (Figure 3); with the plant's sampling time ``dt`` also in time.

    The right axis, when ``dt`` is given, reads τ(k)·dt in the plant's time unit (t = k·dt).
    """
    fig = Figure(figsize=(6, 2.6), layout="constrained")
    ax = fig.subplots()
    ax.step(np.arange(len(tau)), tau, where="post", linewidth=1.2)
    ax.set_xlabel("time steps $k$")
    ax.set_ylabel(r"$\tau(k)$ [steps]")
    ax.set_ylim(-0.5, max(int(np.max(tau)), 1) + 0.5)
    ax.set_xlim(0, len(tau) - 1)
    if dt is not None:
        right = ax.secondary_yaxis("right", functions=(lambda s: s * dt, lambda t: t / dt))
        right.set_ylabel(rf"$\tau(k)\cdot dt$ (plant time, dt = {dt:g})")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return fig


def curves_figure(curves: dict[str, np.ndarray], ylabel: str, title: str = "", logy: bool = False) -> Figure:
    """Several series over the iteration index i (V_i convergence)."""
    fig = Figure(figsize=(6, 3.4), layout="constrained")
    ax = fig.subplots()
    for name, y in curves.items():
        ax.plot(np.arange(len(y)), y, label=name, linewidth=1.3)
    ax.set_xlabel("iteration $i$")
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=9)
    ax.grid(alpha=0.3)
    return fig
