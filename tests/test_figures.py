"""Figures: no backend forced on import, the settling band and t_s, the u panel, τ with units."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.patches import Rectangle

from dhp_torch.analysis.figures import BAND_LABEL, delay_figure, state_figure
from dhp_torch.core.artifacts import save_figure

# ‖x(0)‖∞ = 4 (from x_2): the band is ±0.08; x(3) = 0.1 is the last state outside, so t_s = 4.
X = np.array([[1.0, -4.0], [1.0, 0.5], [0.3, 0.0], [0.0, 0.1], [0.05, 0.0], [0.0, -0.07], [0.01, 0.0]])
U = np.array([[1.0], [-0.5], [0.2], [0.0], [0.1], [0.0]])


def _by_label(ax, label):
    found = [a for a in (*ax.lines, *ax.patches) if a.get_label() == label]
    assert len(found) == 1, [a.get_label() for a in (*ax.lines, *ax.patches)]
    return found[0]


def test_importing_the_package_keeps_the_users_backend(tmp_path):
    code = f"""
import matplotlib
matplotlib.use("svg")  # as a notebook's inline backend would be
import dhp_torch.analysis.figures, dhp_torch.evaluate, dhp_torch.train, dhp_torch.report
import numpy as np
from dhp_torch.core.artifacts import save_figure
from dhp_torch.analysis.figures import state_figure
save_figure(state_figure(np.array([[1.0], [0.0]]), u=np.zeros((1, 1))), {str(tmp_path / "s.png")!r})
import matplotlib.pyplot as plt
print(matplotlib.get_backend(), len(plt.get_fignums()))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["svg", "0"]  # the backend survives; no pyplot figure left open
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_state_figure_draws_the_settling_band_and_marks_t_s():
    fig = state_figure(X, "title", u=U)
    ax, _ = fig.axes
    band = _by_label(ax, BAND_LABEL)
    assert isinstance(band, Rectangle)
    (_, y0), (_, y1) = band.get_path().transformed(band.get_patch_transform()).get_extents().get_points()
    assert (y0, y1) == pytest.approx((-0.08, 0.08), abs=1e-12)  # ±2 % of ‖x(0)‖∞, not of x_1(0)
    marker = _by_label(ax, "$t_s$ = 4")
    assert list(marker.get_xdata()) == [4, 4]
    assert [line.get_label() for line in ax.lines[:2]] == ["$x_1$", "$x_2$"]
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), X[:, 0])


def test_state_figure_u_panel_shares_k():
    fig = state_figure(X, u=U)
    ax, ax_u = fig.axes
    assert ax.get_shared_x_axes().joined(ax, ax_u)
    u_line = _by_label(ax_u, "$u_1$")
    np.testing.assert_array_equal(u_line.get_xdata(), np.arange(6))  # u(0) … u(N−1)
    np.testing.assert_array_equal(u_line.get_ydata(), U[:, 0])
    assert ax_u.get_xlim() == (0.0, 6.0) and ax_u.get_xlabel() == "time steps $k$"


def test_state_figure_without_u_or_settling():
    x = np.array([[1.0], [0.5], [0.3]])  # never enters the band
    fig = state_figure(x, "report's call")
    (ax,) = fig.axes
    assert not [line for line in ax.lines if line.get_label().startswith("$t_s$")]
    _by_label(ax, BAND_LABEL)


def test_figures_save_without_pyplot(tmp_path):
    fig = state_figure(X, u=U)
    assert fig.canvas.manager is None  # not registered with pyplot: nothing to close, no state
    save_figure(fig, tmp_path / "x.png")
    assert (tmp_path / "x.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_save_figure_closes_a_pyplot_figure(tmp_path):
    import matplotlib.pyplot as plt

    fig, _ = plt.subplots()
    save_figure(fig, tmp_path / "p.png")
    assert plt.fignum_exists(fig.number) is False and (tmp_path / "p.png").exists()


def test_delay_figure_in_steps_and_in_time():
    tau = np.array([1, 3, 5, 2, 2])
    (ax,) = delay_figure(tau).axes
    assert "steps" in ax.get_ylabel() and not ax.child_axes
    fig = delay_figure(tau, dt=0.05)
    (ax,) = fig.axes
    assert "steps" in ax.get_ylabel()
    (right,) = ax.child_axes  # the secondary axis: τ(k)·dt
    assert "dt = 0.05" in right.get_ylabel()
    ax.set_ylim(0, 5)
    FigureCanvasAgg(fig).draw()  # a secondary axis follows its parent when drawn
    assert right.get_ylim() == pytest.approx((0.0, 0.25))
