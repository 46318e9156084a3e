"""No figure's text leaves its canvas: every drawn text and every legend lies inside the figure.

Each figure kind the report and the apps write is drawn with long labels (method names with their
critic view, uncertainty mode and training schedule; long panel titles; many controllers); after
``fig.canvas.draw()`` the window extent of every text artist that was drawn and of every legend must
lie inside the figure's bbox (matplotlib's own renderer decides, not a guess at font metrics).
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text

from dhp_torch.analysis.figures import (
    band_figure,
    delay_figure,
    interval_figure,
    overlay_figure,
    state_figure,
)
from dhp_torch.core import labels

TOLERANCE = 1.0
"""Pixels a text may reach past the edge (rounding of the renderer's extents)."""
LONG = [
    labels.method_label("dhp", "window", "worst_case", labels.AT_EACH) + ", plant.gamma2=0.05",
    labels.method_label("hdp_window", None, "expected", "trained Rand[1,5]"),
    "stochastic_lqr arcsine",
    "clairvoyant J*",
    labels.method_label("dhp", None, "ensemble", "trained tau=2"),
    "guaranteed_cost, plant.F=[[0.5, 0.0], [0.0, 0.5]]",
]


@contextmanager
def drawn_texts():
    """Record every Text artist that is drawn (a tick label out of view is never drawn)."""
    seen: list[Text] = []
    real = Text.draw

    def draw(self, renderer):
        if self.get_visible() and self.get_text():
            seen.append(self)
        return real(self, renderer)

    Text.draw = draw
    try:
        yield seen
    finally:
        Text.draw = real


def outside(fig: Figure) -> list[str]:
    """What of ``fig`` lies outside its canvas after drawing: texts and legends, with their extents."""
    if type(fig.canvas).__name__ == "FigureCanvasBase":  # a Figure built without pyplot
        FigureCanvasAgg(fig)
    with drawn_texts() as texts:
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]
    bad = []
    for artist in [*texts, *legends]:
        e = artist.get_window_extent(renderer)
        if e.x0 < box.x0 - TOLERANCE or e.y0 < box.y0 - TOLERANCE:
            bad.append(f"{type(artist).__name__} {getattr(artist, 'get_text', lambda: '')()!r} at {e}")
        elif e.x1 > box.x1 + TOLERANCE or e.y1 > box.y1 + TOLERANCE:
            bad.append(f"{type(artist).__name__} {getattr(artist, 'get_text', lambda: '')()!r} at {e}")
    return bad


def _decay(n: int, rate: float, steps: int = 60) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(steps + 1)[:, None]
    x = np.hstack([(-rate) ** k * (i + 1) for i in range(n)])
    return x, -0.3 * x[:-1, :1]


def test_the_checker_sees_a_legend_placed_outside():
    """The mutant the issue names: a legend at bbox_to_anchor=(1.5, 1) leaves the canvas."""
    fig = Figure(figsize=(4, 3))
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], label=LONG[0])
    assert outside(fig) == []
    ax.legend(loc="upper left", bbox_to_anchor=(1.5, 1.0))
    assert any(b.startswith("Legend") for b in outside(fig))


def test_state_figure_of_the_apps():
    x, u = _decay(3, 0.7)
    title = "example1, " + LONG[0] + ", Rand[1,5] (seed 0)"
    assert outside(state_figure(x, title, u=u)) == []
    assert outside(state_figure(x, title)) == []


@pytest.mark.parametrize("names", [LONG, ["c0", "c1", "c2", "c3", "c4", "c5"]])
def test_overlay_of_many_controllers(names):
    """Long legend entries, and short ones (a narrow legend once left the u(k) label off the canvas)."""
    k = np.arange(101)[:, None]
    runs = {}
    for i, label in enumerate(names):
        r = 0.5 + 0.05 * i
        x = np.hstack([(-r) ** k, -2.0 * (-r) ** k]) * (1.0 + i)  # as Table 1's runs under Rand[1,5]
        runs[label] = (x, 1.4 * (-r) ** k[:-1] - 0.5 * (i == 5))
    runs[names[2]] = (runs[names[2]][0], None)  # a run without u
    assert (
        outside(overlay_figure(runs, "example1, Rand[1,5]: one run per controller (table1_uncertainty)"))
        == []
    )


def test_overlay_of_three_states():
    """Example 2's shape (n = 3, seven controllers): an "auto" tick locator once re-ticked a panel
    after constrained layout had measured it, and the x_2(k) label ended past the canvas edge."""
    k = np.arange(101)[:, None]
    runs = {}
    for i, (dip1, dip3, u0) in enumerate([(-1.35, -0.9, -0.3), (-1.39, -0.91, -0.24), (-1.35, -1.51, -0.4),
                                          (-1.35, -1.51, -0.4), (-1.13, -1.06, -0.6), (-1.36, -1.51, -0.4),
                                          (-1.39, -0.84, -0.26)]):  # fmt: skip
        r = (0.6 + 0.03 * i) ** k
        x = np.hstack([r + dip1 * np.sin(k / 3.0) * r, -r, r + dip3 * np.sin(k / 3.0) * r])
        runs[LONG[i % len(LONG)][:20] + f" {i}"] = (x, u0 * r[:-1])
    assert outside(overlay_figure(runs, "example2, tau=2: one run per controller (table2)")) == []


def test_cost_against_the_swept_value():
    columns = ["tau=1", "tau=2", "tau=3", "tau=4", "Rand[1,5]"]
    rng = np.random.default_rng(0)
    panels = {}
    for p in ("table1", "table1_uncertainty", "a sweep with a long name: plant.gamma2 swept"):
        series = {}
        for label in LONG:
            c = 4 + rng.random(5) * 3
            series[label] = (c, c - 1, c + 1)
        series[LONG[0]] = ([np.inf, 5.0, np.nan, 6.0, 7.0], [8.0, 4.0, np.nan, 5.0, 6.0], [np.inf] * 5)
        panels[p] = series
    fig = interval_figure(panels, columns, "evaluation delay", "J (eq. 2)", "J per controller: IQM, 95 % CI",
                          reference=[3.4] * 5, reference_label="clairvoyant bound J*",
                          joined=[True, True, True, False])  # fmt: skip
    assert outside(fig) == []


def test_convergence_small_multiples():
    i = np.arange(30)
    panels = {
        f"{label} ({k})": {"$V_i$ on the model": (10.0 / (i + 1), 5.0 / (i + 1), 1e4 / (i + 1))}
        for k, label in enumerate(LONG[:5])
    }
    fig = band_figure(
        panels, "$V_i(x_0)$", "$V_i(x_0)$: median and range over 5 members per panel", logy=True
    )
    assert outside(fig) == []


def test_delay_draw():
    tau = np.random.default_rng(0).integers(1, 6, 100)
    assert outside(delay_figure(tau, "one draw of τ(k): Rand[1,5]", dt=0.05)) == []


def test_analysis_figure():
    from dhp_torch.analysis.stage import analysis_figure

    cases = [
        {"case": f"seed={s} tau={t}", "learned": {"J_median": 5.0 + s}, "lqr": {"J_median": 6.0},
         "guaranteed_cost": {"J_median": 7.0 + t}}
        for s in range(3) for t in range(1, 5)
    ]  # fmt: skip
    record = {
        "plant": "example2",
        "algo": LONG[0],
        "robustness": {name: {"cases": cases} for name in ("delay", "uncertainty F(k)", "initial state")},
    }
    assert outside(analysis_figure(record)) == []


def test_every_figure_the_report_writes(tmp_path, monkeypatch):
    """The report's own figures, from a sweep whose rows carry long method names."""
    from dhp_torch.report import build_report
    from dhp_torch.report import figures as report_figures

    root = tmp_path / "sweep"
    for algo, uncertainty in (("dhp_window", "worst_case"), ("hdp", "expected")):
        _job(root / f"{algo},{uncertainty}", algo, uncertainty, "Rand[1,5]", 3, 0)
    checked = {}

    def check(fig, path):  # drawn and checked, not saved
        checked[Path(path).name] = outside(fig)

    monkeypatch.setattr(report_figures, "save_figure", check)
    build_report(root, tmp_path / "out")
    assert {"cost.png", "convergence.png", "delay_draw.png", "states_Rand1-5.png"} <= set(checked)
    assert all(bad == [] for bad in checked.values()), checked


def _job(job: Path, algo: str, uncertainty: str, delay: str, tau: int, seed: int) -> None:
    (job / ".hydra").mkdir(parents=True)
    eval_delay = (
        {"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": tau, "unit": "steps"}
        if delay.startswith("tau")
        else {"_target_": "dhp_torch.dynamics.delays.RandomDelay", "a": 1, "b": 5, "seed": 0, "unit": "steps"}
    )
    state = "window" if algo.endswith("window") else "current"
    target = f"dhp_torch.algorithms.{algo[:3]}.{algo[:3].upper()}"
    cfg = {
        "plant": {"name": "example1", "dt": None},
        "delay": {"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": 2, "unit": "steps"},
        "eval": {"delay": eval_delay},
        "algo": {"_target_": target, "critic": {}, "state": state, "uncertainty": uncertainty},
        "seed": seed,
    }
    (job / ".hydra" / "config.yaml").write_text(json.dumps(cfg))
    listed = [f"algo={algo}", f"algo.uncertainty={uncertainty}", f"seed={seed}", "plant.gamma2=0.05"]
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in listed))
    history = [{"i": i, "V_model": 10.0 ** (3 - i), "V_true": 2.0**-i} for i in range(5)]
    (job / "training.json").write_text(
        json.dumps({"algo": algo[:3], "state": {"kind": state}, "history": history})
    )
    x, u = _decay(2, 0.5 + 0.1 * seed, 20)
    lines = ["k,tau,x_1,x_2,u_1"] + [f"{k},{tau},{x[k, 0]},{x[k, 1]},{u[k, 0]}" for k in range(20)]
    (job / "trajectory.csv").write_text("\n".join([*lines, f"20,,{x[20, 0]},{x[20, 1]},"]) + "\n")
    metrics = {
        "settling_time": 10 + seed, "steady_state_error_pct": 0.0, "cost": 5.0 + seed, "diverged": False,
        "settled": True, "horizon": 20, "plant": "example1", "controller": algo[:3], "delay": delay,
        "plant_info": {"name": "example1", "n": 2, "m": 1}, "seed": seed, "train_delay": "tau=2",
        "training": {"algo": algo[:3], "state": {"kind": state}, "status": "converged"},
    }  # fmt: skip
    (job / "metrics.json").write_text(json.dumps(metrics))


@pytest.mark.parametrize(
    ("algo", "state", "uncertainty", "expected"),
    [
        ("dhp_window", None, None, "dhp/window"),
        ("dhp", "window", "none", "dhp/window"),
        ("dhp", "current", "expected", "dhp, expected"),
        ("hdp_window", None, "worst_case", "hdp/window, worst_case"),
        ("lqr", None, None, "lqr"),
    ],
)
def test_labels_name_the_method(algo, state, uncertainty, expected):
    assert labels.method_label(algo, state, uncertainty) == expected


def test_schedule_says_trained_at_each_or_the_one_delay():
    assert labels.schedule_text(["tau=1", "tau=3"], ["tau=1", "tau=3"]) == labels.AT_EACH
    assert labels.schedule_text(["tau=2", "tau=2"], ["tau=1", "tau=3"]) == "trained tau=2"
    assert labels.schedule_text(["tau=2", "tau=3"], ["tau=1", "tau=3"]) == "trained tau=2/tau=3"
    assert labels.schedule_text([None, None], ["tau=1", "tau=3"]) == ""


def test_summary_line_of_a_window_critic_is_not_plain_dhp():
    from dhp_torch.evaluate import summary_line

    m = {
        "plant": "example2", "controller": "dhp", "delay": "tau=3", "train_delay": "tau=2",
        "settling_time": 15, "steady_state_error_pct": 0.0, "cost": 9.0, "diverged": False,
        "training": {"state": {"kind": "window", "n": 2, "b": 5}, "status": "converged", "iterations": 8},
    }  # fmt: skip
    line = summary_line(m, uncertainty="expected")
    assert line.startswith("example2 | dhp/window, expected | train tau=2 → eval tau=3 |"), line
    assert summary_line({**m, "training": {**m["training"], "state": {"kind": "current"}}}).startswith(
        "example2 | dhp | "
    )
