"""Figures in the style of the paper's: state trajectories x_i(k) over k, and the delay τ(k)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np


def state_figure(x: np.ndarray, title: str = "", labels: list[str] | None = None):
    """x_1(k) … x_n(k) over k for one trajectory x ``(N+1, n)`` (Figures 2, 4, 5, 6, 8, 9)."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    k = np.arange(x.shape[0])
    for i in range(x.shape[1]):
        ax.plot(k, x[:, i], label=(labels[i] if labels else f"$x_{i + 1}$"), linewidth=1.4)
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    ax.set_xlabel("time steps $k$")
    ax.set_ylabel("state $x$")
    ax.set_xlim(0, x.shape[0] - 1)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def delay_figure(tau: np.ndarray, title: str = "time-varying delay"):
    """τ(k) as a step plot (Figure 3)."""
    fig, ax = plt.subplots(figsize=(6, 2.6))
    ax.step(np.arange(len(tau)), tau, where="post", linewidth=1.2)
    ax.set_xlabel("time steps $k$")
    ax.set_ylabel(r"$\tau(k)$")
    ax.set_ylim(-0.5, max(int(np.max(tau)), 1) + 0.5)
    ax.set_xlim(0, len(tau) - 1)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def curves_figure(curves: dict[str, np.ndarray], ylabel: str, title: str = "", logy: bool = False):
    """Several series over the iteration index i (V_i convergence)."""
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for name, y in curves.items():
        ax.plot(np.arange(len(y)), y, label=name, linewidth=1.3)
    ax.set_xlabel("iteration $i$")
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
