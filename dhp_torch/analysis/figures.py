"""Figures in the style of the paper's: state trajectories x_i(k) over k, and the delay τ(k).

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot, and matplotlib is
imported only when a figure is drawn, so importing the package never selects or changes a backend (a
notebook's inline backend survives) nor pays matplotlib's import; saving
(:func:`dhp_torch.core.artifacts.save_figure`) renders through Agg on its own.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from dhp_torch.core.metrics import SETTLING_BAND, settling_band, settling_time

if TYPE_CHECKING:  # matplotlib (0.5 s to import) is imported when a figure is drawn, not at the apps' start
    from matplotlib.figure import Figure

BAND_LABEL = f"±{SETTLING_BAND:.0%} band"
"""Legend label of the settling band: ‖x(j)‖∞ ≤ 2 % of ‖x(0)‖∞ (:func:`metrics.settling_time`)."""
OUTSIDE = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 8, "borderaxespad": 0.0}
"""A legend to the right of its axes, never over the curves (constrained layout makes room for it)."""


def _figure(figsize: tuple[float, float]) -> Figure:
    """An empty figure of ``figsize`` inches with constrained layout, built without pyplot."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def fit(text: str, width: float, fontsize: float) -> str:
    """``text`` wrapped onto lines that fit ``width`` inches at ``fontsize`` points (a title never
    runs off its canvas: a character is taken as 0.6 of the font size wide, a wide glyph's share)."""
    chars = max(int(width * 72 / (0.6 * fontsize)), 12)
    return textwrap.fill(text, chars, break_long_words=True, break_on_hyphens=False)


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
    fig = _figure((6, 3.6 if u is None else 5.0))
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
    ax.set_title(fit(title, 4.4, 10), fontsize=10)
    ax.legend(**OUTSIDE)
    if u is not None:
        for j in range(u.shape[1]):
            ax_u.step(k[: len(u)], u[:, j], where="post", linewidth=1.2, label=f"$u_{j + 1}$")
        ax_u.axhline(0.0, color="0.6", linewidth=0.6)
        ax_u.set_ylabel("control $u$")
        ax_u.legend(**OUTSIDE)
    for a in axes:
        a.grid(alpha=0.3)
    axes[-1].set_xlabel("time steps $k$")
    axes[-1].set_xlim(0, x.shape[0] - 1)
    _steady_ticks(axes)
    return fig


def delay_figure(tau: np.ndarray, title: str = "time-varying delay", dt: float | None = None) -> Figure:
    """τ(k) in steps as a step plot (Figure 3); with the plant's sampling time ``dt`` also in time.

    The right axis, when ``dt`` is given, reads τ(k)·dt in the plant's time unit (t = k·dt).
    """
    fig = _figure((6, 2.6))
    ax = fig.subplots()
    ax.step(np.arange(len(tau)), tau, where="post", linewidth=1.2)
    ax.set_xlabel("time steps $k$")
    ax.set_ylabel(r"$\tau(k)$ [steps]")
    ax.set_ylim(-0.5, max(int(np.max(tau)), 1) + 0.5)
    ax.set_xlim(0, len(tau) - 1)
    if dt is not None:
        right = ax.secondary_yaxis("right", functions=(lambda s: s * dt, lambda t: t / dt))
        right.set_ylabel(rf"$\tau(k)\cdot dt$ (plant time, dt = {dt:g})")
    ax.set_title(fit(title, 5.0, 10), fontsize=10)
    ax.grid(alpha=0.3)
    return fig


def curves_figure(curves: dict[str, np.ndarray], ylabel: str, title: str = "", logy: bool = False) -> Figure:
    """Several series over the iteration index i (V_i convergence)."""
    fig = _figure((6, 3.4))
    ax = fig.subplots()
    for name, y in curves.items():
        ax.plot(np.arange(len(y)), y, label=name, linewidth=1.3)
    ax.set_xlabel("iteration $i$")
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    ax.set_title(fit(title, 4.0, 10), fontsize=10)
    ax.legend(**OUTSIDE)
    ax.grid(alpha=0.3)
    return fig


def overlay_figure(runs: dict[str, tuple[np.ndarray, np.ndarray | None]], title: str = "") -> Figure:
    """Several controllers' runs in one setting: one panel per state x_i(k), u(k) under them.

    Parameters
    ----------
    runs
        {controller label: (x ``(N+1, n)``, u ``(N, m)`` or None)}; one colour per controller, the
        same in every panel, and one legend for the figure, right of the panels.
    title
        A short figure title; the full settings belong in the caption.

    The shaded band is ±2 % of the largest ‖x(0)‖∞ (the settling band, :func:`metrics.settling_band`).
    """
    n = max(x.shape[1] for x, _ in runs.values())
    with_u = any(u is not None for _, u in runs.values())
    fig = _figure((7.5, 1.6 * n + (1.4 if with_u else 0.0) + 0.6))
    axes = fig.subplots(n + with_u, 1, sharex=True, squeeze=False)[:, 0]
    half = max(settling_band(x) for x, _ in runs.values())
    for c, (label, (x, u)) in enumerate(runs.items()):
        color = f"C{c % 10}"
        k = np.arange(x.shape[0])
        for i in range(x.shape[1]):
            axes[i].plot(k, x[:, i], color=color, linewidth=1.2, label=label if i == 0 else None)
        if u is not None:
            for j in range(u.shape[1]):
                style = ("-", "--", ":")[j % 3]
                axes[-1].step(k[: len(u)], u[:, j], where="post", color=color, linestyle=style, linewidth=1.0)
    for i in range(n):
        axes[i].axhspan(
            -half, half, color="tab:green", alpha=0.2, linewidth=0, label=BAND_LABEL if i == 0 else None
        )
        axes[i].set_ylabel(f"$x_{i + 1}(k)$")
    if with_u:
        axes[-1].set_ylabel("$u(k)$")
    for a in axes:
        a.axhline(0.0, color="0.6", linewidth=0.6)
        a.grid(alpha=0.3)
    horizon = max(x.shape[0] for x, _ in runs.values()) - 1
    axes[-1].set_xlim(0, horizon)
    axes[-1].set_xlabel("time steps $k$")
    axes[0].legend(**OUTSIDE)
    _steady_ticks(axes)
    # the title from the top panel's left edge: it never runs over the legend's column
    axes[0].set_title(fit(title, 4.0, 10), fontsize=10, loc="left")
    return fig


def interval_figure(
    panels: dict[str, dict[str, tuple[list[float], list[float], list[float]]]],
    columns: list[str],
    xlabel: str,
    ylabel: str,
    title: str = "",
    reference: list[float] | None = None,
    reference_label: str = "",
    joined: list[bool] | None = None,
) -> Figure:
    """A value with its interval against a swept setting, one line per controller, one panel per sweep.

    Parameters
    ----------
    panels
        {panel title: {controller label: (centre, low, high) per column}}; NaN where a controller
        was not run at a column. A centre of +∞ (too many failed runs for a finite aggregate) is drawn
        as an open triangle at the top of its panel, an upper end of +∞ as an arrow up.
    columns
        The swept values (x tick labels, in order).
    reference
        A dashed line drawn in every panel (the bound J* per column), with ``reference_label``.
    joined
        Whether column k and k + 1 are joined by a line (default: all); a constant delay is not
        joined to a random one.
    """
    rows = len(panels)
    fig = _figure((8.0, 2.4 * rows + 0.6))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    x = np.arange(len(columns), dtype=float)
    finite = [v for p in panels.values() for c, lo, hi in p.values() for v in (*c, *lo, *hi)]
    finite = np.array([v for v in finite if np.isfinite(v)] + (list(reference or []) or [1.0]))
    finite = finite[np.isfinite(finite)]
    logy = bool(finite.size and finite.min() > 0 and finite.max() > 30 * finite.min())
    top = finite.max() * (1.6 if logy else 1.08) if finite.size else 1.0
    for ax, (name, series) in zip(axes, panels.items(), strict=True):
        width = 0.6 / max(len(series), 1)
        for s, (label, (centre, low, high)) in enumerate(series.items()):
            color = f"C{s % 10}"
            dx = x + (s - (len(series) - 1) / 2) * width
            c, lo, hi = (np.asarray(v, dtype=float) for v in (centre, low, high))
            line = np.where(np.isfinite(c), c, np.nan)  # a line breaks at a missing or infinite point
            for start, stop in _runs(len(columns), joined):
                ax.plot(dx[start:stop], line[start:stop], color=color, linewidth=1.0)
            ax.plot(dx, line, marker="o", markersize=4, color=color, linestyle="none", label=label)
            for xi, ci, li, hi_ in zip(dx, c, lo, hi, strict=True):
                if np.isfinite(li):
                    ax.vlines(xi, li, hi_ if np.isfinite(hi_) else top, color=color, linewidth=1.2)
                if np.isposinf(hi_):
                    ax.plot([xi], [top], marker="^", color=color, markersize=5)
                if np.isposinf(ci):
                    ax.plot([xi], [top], marker="^", color=color, markersize=7, markerfacecolor="none")
        if reference is not None:
            ref = np.asarray(reference, dtype=float)
            for start, stop in _runs(len(columns), joined):
                ax.plot(x[start:stop], ref[start:stop], linestyle="--", color="black", linewidth=1.0)
            ax.plot(x, ref, marker="_", markersize=12, color="black", linestyle="none", label=reference_label)
        if logy:
            ax.set_yscale("log")
        ax.set_ylim(top=top * (1.15 if logy else 1.03))
        ax.set_title(fit(name, 5.0, 9), fontsize=9)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(**OUTSIDE)
    _steady_ticks(axes)
    axes[-1].set_xticks(x, columns)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(fit(title, 7.5, 10), fontsize=10)
    return fig


def _steady_ticks(axes) -> None:
    """y ticks that do not depend on the axes' size (5 bins, not matplotlib's "auto").

    Constrained layout measures the tick labels once, then resizes the axes; an "auto" locator then
    picks other ticks with wider labels, and a y label ended past the canvas edge (Table 2's states).
    """
    from matplotlib.ticker import MaxNLocator

    for ax in axes:
        if ax.get_yscale() == "linear":
            ax.yaxis.set_major_locator(MaxNLocator(5))


def _runs(count: int, joined: list[bool] | None) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the columns joined by lines."""
    out, start = [], 0
    for k in range(count - 1):
        if joined is not None and not joined[k]:
            out.append((start, k + 1))
            start = k + 1
    return [*out, (start, count)]


def band_figure(
    panels: dict[str, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]],
    ylabel: str,
    title: str = "",
    logy: bool | Callable[[dict], bool] = False,
    columns: int = 4,
) -> Figure:
    """Small multiples over the iteration index i: per panel, a median curve and a band per series.

    Parameters
    ----------
    panels
        {panel title: {series: (median, low, high) over i}} (V_model, V_true of one training setting).
    logy
        A log y axis on every panel, or a test of a panel's series (values spanning decades) for each.
    columns
        Panels per row.
    """
    count = len(panels)
    cols = min(columns, count)
    rows = -(-count // cols)
    fig = _figure((2.6 * cols + 0.4, 2.1 * rows + 0.9))
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False).ravel()
    labels: dict[str, object] = {}
    for ax, (name, series) in zip(axes, panels.items(), strict=False):
        for s, (label, (median, low, high)) in enumerate(series.items()):
            i = np.arange(len(median))
            (line,) = ax.plot(i, median, color=f"C{s % 10}", linewidth=1.2)
            ax.fill_between(i, low, high, color=f"C{s % 10}", alpha=0.25, linewidth=0)
            labels.setdefault(label, line)
        if logy is True or (callable(logy) and logy(series)):
            ax.set_yscale("log")
        ax.set_title(fit(name, 2.3, 8), fontsize=8)
        ax.grid(alpha=0.3)
    _steady_ticks(axes)
    for ax in axes[count:]:
        ax.set_visible(False)
    for ax in axes[:count][-cols:]:
        ax.set_xlabel("iteration $i$", fontsize=8)
    for r in range(rows):
        axes[r * cols].set_ylabel(ylabel, fontsize=8)
    ncols = len(labels) if cols > 1 else 1  # one narrow panel: the series one under the other
    fig.legend(list(labels.values()), list(labels), loc="outside lower center", ncols=ncols, fontsize=8)
    fig.suptitle(fit(title, 2.6 * cols, 10), fontsize=10)
    return fig
