"""The report's figures, each with its one-line caption for report.md.

Per sweep (a compact table of :mod:`~dhp_torch.report.page`) and shown column (τ = 2, else the
first, and the first random delay): every controller's representative run overlaid, x(k) over u(k);
J with its interval against the swept value, one line per controller and one panel per sweep;
V_i(x0) over the iterations as small multiples, the median and the range over every member of every
ensemble; one draw of τ(k). Titles are short; the captions say what was aggregated over what.
"""

from __future__ import annotations

import json
from fnmatch import fnmatch
from itertools import pairwise
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from dhp_torch.analysis.figures import band_figure, delay_figure, interval_figure, overlay_figure
from dhp_torch.core.artifacts import save_figure
from dhp_torch.core.labels import critic_view, method_label
from dhp_torch.core.paths import child, slug
from dhp_torch.report.jobs import Job, _int, _num, _read_dict
from dhp_torch.report.page import BOUND_ROW, Sweep, _absorbed, _column_text, settings_text, sweeps
from dhp_torch.report.records import _text, controller_key, records, row_key, varying


def read_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """x ``(N+1, n)`` and τ(0) … τ(N−1) from a trajectory.csv (header k, tau, x_1…x_n, u_1…u_m)."""
    x, _, tau = read_run(path)
    return x, tau


def read_run(path: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """x ``(N+1, n)``, u ``(N, m)`` (None without u columns) and τ(0) … τ(N−1) from a trajectory.csv."""
    data = np.atleast_1d(np.genfromtxt(path, delimiter=",", names=True))
    x = np.stack([data[name] for name in data.dtype.names if name.startswith("x_")], axis=1)
    u_names = [name for name in data.dtype.names if name.startswith("u_")]
    u = np.stack([data[name] for name in u_names], axis=1)[: len(x) - 1] if u_names else None
    tau = data["tau"]
    return x, u, tau[np.isfinite(tau)].astype(np.int64)


def _representative(jobs: list[Job]) -> tuple[Job, np.ndarray, np.ndarray | None, np.ndarray] | None:
    """The finished job with the smallest seed whose trajectory.csv reads, with its x, u and τ.

    A seed ensemble's trajectory.csv is its first member's; its seed is that member's.
    """
    for j in sorted(jobs, key=lambda j: (-1 if _shown_seed(j) is None else _shown_seed(j), str(j.path))):
        try:
            if j.metrics and j.status == "ok":  # an incomplete job's trajectory is of an older training
                return (j, *read_run(j.path / "trajectory.csv"))
        except (OSError, ValueError, KeyError):  # missing or malformed: try the next seed
            continue
    return None


def _shown_seed(j: Job) -> int | None:
    return _int(j.members[0].get("seed"), j.seed) if j.members else j.seed


def _integer_ticks(fig):
    """Integer ticks on the x axis (steps k, iterations i) of every axes of ``fig``."""
    for ax in fig.axes:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    return fig


def _seeds_text(counts: list[int]) -> str:
    low, high = min(counts, default=0), max(counts, default=0)
    n = f"{low}" if low == high else f"{low}–{high}"
    return f"{n} seed{'s' if high != 1 else ''}"


def _unique_name(name: str, label: str, taken: set[str]) -> str:
    """``name``, or ``name`` with a hash of ``label`` if two different rows slug to the same file."""
    if name in taken:
        stem, _, ext = name.rpartition(".")
        name = f"{stem}-{slug(label + '#', limit=200)[-8:]}.{ext}"
    taken.add(name)
    return name


def convergence_curves(jobs: list[Job]) -> dict[str, np.ndarray]:
    """Median over seeds of V_model and V_true per iteration i, from training.json histories (every
    member of an ensemble job).

    One curve per controller and training setting (every setting but the evaluation delay); jobs
    sharing one training (same seed and history, e.g. restored from ``train_cache``) count once; at
    iteration i the median is over the runs that reached i.
    """
    return _convergence(jobs, records(jobs))[0]


EVALUATION = ("delay", "delay@eval.delay", "eval.delay.*")
"""Settings of the evaluation only: trainings that differ in them alone are one training."""


def _trainings(jobs: list[Job], df: pd.DataFrame) -> list[dict]:
    """One entry per training setting: ``words`` (the curve's name), ``title`` (a short panel title:
    the method label and what else varies), ``histories`` (one per member that ran it).

    A group is the controller (training.json's ``algo``, with its critic view) and every setting but
    the evaluation delay; jobs sharing one training (same seed and history, e.g. restored from
    ``train_cache``) count once; every member of an ensemble is one history.
    """
    training = [c for c in df.attrs["settings"] if not any(fnmatch(c, e) for e in EVALUATION)]
    per_job = df.drop_duplicates("job").set_index("job")
    histories: dict[tuple, list] = {}
    about: dict[tuple, dict] = {}
    for i, j in sorted(enumerate(jobs), key=lambda ij: str(ij[1].path)):
        training_json = _read_dict(j.path / "training.json")
        if training_json is None or j.status != "ok":
            continue
        group = (training_json.get("algo") or j.controller, *per_job.loc[i, training])
        state = (training_json.get("state") or {}) if isinstance(training_json.get("state"), dict) else {}
        about.setdefault(group, {"state": state.get("kind") or j.state, "job": j})
        # every member of an ensemble draws its own curve into the median, not member 0 alone
        for r, member in enumerate(training_json.get("members") or [training_json]):
            history = member.get("history") or []
            seed = member.get("seed", j.seed)
            who = seed if seed is not None else f"{j.path}#{r}"
            histories.setdefault((group, who, json.dumps(history, sort_keys=True)), history)
    groups = pd.DataFrame([g for g, _, _ in histories], columns=["controller", *training]).drop_duplicates()
    shown = [c for c in training if c == "plant" or c in varying(groups, training, ["controller"])]
    several_plants = groups.plant[groups.plant != ""].nunique() > 1 if len(groups) else False
    out = []
    for g in sorted(map(tuple, groups.itertuples(index=False)), key=lambda g: (g[1:], controller_key(g[0]))):
        setting = dict(zip(training, g[1:], strict=True))
        words = [setting["plant"] if several_plants else "", g[0]]
        words += [_text(c, setting[c]) for c in shown if c != "plant"]
        job = about[g]["job"]
        schedule = f"trained {job.train_delay}" if job.train_delay else ""
        label = method_label(
            critic_view(g[0], about[g]["state"]), None, job.uncertainty, schedule, phase=job.phase
        )
        rest = [_text(c, setting[c]) for c in shown if c != "plant" and not _absorbed(c)]
        title = " ".join(w for w in [setting["plant"] if several_plants else "", label, *rest] if w)
        runs = [h for (group, _, _), h in histories.items() if group == g]
        sweep = setting.get("experiment", "")
        out.append({"words": [w for w in words if w], "title": title, "histories": runs, "sweep": sweep})
    return out


def _series(runs: list[list], v: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median, min and max of ``v`` at each iteration i over the runs that reached i (NaN where none)."""
    y = np.full((3, max(map(len, runs), default=0)), np.nan)
    for i in range(y.shape[1]):
        reached = [_num(h[i].get(v)) for h in runs if len(h) > i and isinstance(h[i], dict)]
        if finite := [r for r in reached if r is not None]:
            y[:, i] = np.median(finite), min(finite), max(finite)
    return y[0], y[1], y[2]


def _convergence(jobs: list[Job], df: pd.DataFrame) -> tuple[dict[str, np.ndarray], list[int]]:
    """:func:`convergence_curves` and the number of distinct trainings behind each curve."""
    curves, seed_counts = {}, []
    for t in _trainings(jobs, df):
        seed_counts.append(len(t["histories"]))
        for v in ("V_model", "V_true"):
            median = _series(t["histories"], v)[0]
            if np.isfinite(median).any():
                curves[" ".join([*t["words"], v])] = median
    return curves, seed_counts


def _spans_decades(values: np.ndarray) -> bool:
    values = values[np.isfinite(values)]
    return bool(values.size and values.min() > 0 and values.max() > 100 * values.min())


def convergence_figure(jobs: list[Job], df: pd.DataFrame):
    """V_i(x0) small multiples: one panel per training setting, the median over its members and the
    band from the least to the largest member, for V_model and V_true; None without histories.

    Returns the figure and the caption."""
    panels, counts, seen = {}, [], set()
    for t in _trainings(jobs, df):
        series = {}
        names = (("V_model", "$V_i$ on the model"), ("V_true", "$V_i$ on the true plant (diagnostic)"))
        for v, name in names:
            median, low, high = _series(t["histories"], v)
            if np.isfinite(median).any():
                series[name] = (median, low, high)
        same = json.dumps(t["histories"], sort_keys=True)
        if not series or same in seen:  # one training evaluated in two sweeps: one panel
            continue
        seen.add(same)
        title = t["title"] if t["title"] not in panels else f"{t['title']} ({t['sweep']})"
        panels[_unique_title(title, panels)] = series
        counts.append(len(t["histories"]))
    if not panels:
        return None
    members = _seeds_text(counts).replace("seed", "member")
    title = f"$V_i(x_0)$: median and range over {members} per panel"

    # one y scale for every panel, so that small multiples compare: log if any panel spans decades
    logy = any(
        _spans_decades(np.concatenate([np.concatenate(s) for s in p.values()])) for p in panels.values()
    )
    fig = band_figure(panels, "$V_i(x_0)$", title, logy=logy)
    caption = (
        f"V_i(x0) over the iterations i, one panel per training setting; line: the median over its "
        f"{members} (every member of every ensemble, a training shared by several evaluations once), "
        f"band: the least to the largest member, at i over the members that reached i; "
        f"{'a log' if logy else 'a linear'} y axis on every panel."
    )
    return _integer_ticks(fig), caption


def _unique_title(title: str, taken: dict) -> str:
    n, name = 2, title
    while name in taken:
        name, n = f"{title} ({n})", n + 1
    return name


def _shown_columns(sweep: Sweep) -> list[str]:
    """The columns whose states are drawn: τ = 2 (else the first), and the first random delay."""
    columns = sweep.columns
    first = "tau=2" if "tau=2" in columns else columns[0]
    rand = [c for c in columns if c.startswith("Rand[") and c != first]
    return [first, *rand[:1]]


def _states(jobs: list[Job], sweep: Sweep, value: str) -> tuple[dict, list[str]]:
    """{row name: (x, u)} of each row's representative run at one column, and the runs' descriptions."""
    runs, described = {}, []
    part = sweep.cells[[_column_text(sweep.column, v) == value for v in sweep.cells[sweep.column]]]
    rank = {row: k for k, row in enumerate(sweep.rows)}
    for i, cell in sorted(part.iterrows(), key=lambda ic: rank[sweep.row_of[ic[0]]]):
        if found := _representative([jobs[k] for k in cell["jobs"]]):
            rep, x, u, _ = found
            row = sweep.row_of[i]
            runs[row] = (x, u)
            described.append(f"{row} seed {_shown_seed(rep)} of {cell['seeds']}")
    return runs, described


def write_figures(jobs: list[Job], df: pd.DataFrame, cells: pd.DataFrame, out: Path) -> list[tuple[str, str]]:
    """states_<sweep>_<column>.png, cost.png, delay_draw.png, convergence.png into ``out``.

    Returns (file name, caption) per figure, in the order report.md shows them.
    """
    figures: list[tuple[str, str]] = []
    taken: set[str] = set()
    tables = sweeps(cells)
    cost = _cost_figure(tables)
    if cost is not None:
        figures.append(_save(cost, "cost.png", out, taken))
    for sweep in tables:
        for value in _shown_columns(sweep):
            runs, described = _states(jobs, sweep, value)
            if not runs:
                continue
            plant = next(iter(sweep.cells.plant))
            title = f"{plant}, {value}: one run per controller" + (
                f" ({sweep.name})" if len(tables) > 1 else ""
            )
            caption = (
                f"x(k) above u(k) at {value}, sweep {sweep.name}: one run per controller, its smallest seed "
                f"({', '.join(described)}); band ±2 % of the largest ‖x(0)‖∞. {settings_text(sweep)}"
            )
            name = (
                f"states_{slug(sweep.name)}_{slug(value)}.png"
                if len(tables) > 1
                else f"states_{slug(value)}.png"
            )
            fig = _integer_ticks(overlay_figure(runs, title))
            figures.append(_save((fig, caption), name, out, taken, sweep.name + value))
    ok = [j for j in jobs if j.status == "ok"]
    rand = sorted({j.delay for j in ok if j.delay.startswith("Rand[")}, key=row_key)
    if rand and (found := _representative([j for j in ok if j.delay == rand[0]])):
        fig = _integer_ticks(delay_figure(found[3], f"one draw of τ(k): {rand[0]}"))
        caption = (
            f"One draw of τ(k) under {rand[0]}: the run {found[0].path.name}, seed {_shown_seed(found[0])}."
        )
        figures.append(_save((fig, caption), "delay_draw.png", out, taken))
    if (convergence := convergence_figure(jobs, df)) is not None:
        figures.append(_save(convergence, "convergence.png", out, taken))
    return figures


def _save(figure: tuple, name: str, out: Path, taken: set[str], label: str = "") -> tuple[str, str]:
    fig, caption = figure
    name = _unique_name(name, label or name, taken)
    save_figure(fig, child(out, name, key="out"))
    return name, caption


def _cost_figure(tables: list[Sweep]):
    """J IQM with its 95 % interval against the swept value: one panel per sweep, one line per row."""
    shown = [t for t in tables if t.cells.J_iqm.notna().any()]
    if not shown:
        return None
    columns = list(dict.fromkeys(c for t in shown for c in t.columns))
    if any(t.column == "first" for t in shown):
        columns.sort(key=row_key)
    panels, counts = {}, set()
    bound = {c: np.nan for c in columns}
    for t in shown:
        series = {}
        for row in t.rows:
            centre, low, high = ([np.nan] * len(columns) for _ in range(3))
            for i, cell in t.cells.iterrows():
                if t.row_of[i] != row:
                    continue
                k = columns.index(_column_text(t.column, cell[t.column]))
                centre[k] = _float(cell["J_iqm"])
                low[k], high[k] = _float(cell["J_iqm_lo"]), _float(cell["J_iqm_hi"])
                counts.add(int(cell["n"]))
                if cell["J_star"] is not None:
                    bound[columns[k]] = np.nanmin([bound[columns[k]], float(cell["J_star"])])
            series[row] = (centre, low, high)
        panels[t.name + (f" ({', '.join(t.common)})" if t.common else "")] = series
    reference = [bound[c] for c in columns]
    has_bound = bool(np.isfinite(reference).any())
    if has_bound:  # the bound is the dashed line of every panel, not a controller of one
        panels = {name: {r: v for r, v in p.items() if r != BOUND_ROW} for name, p in panels.items()}
    joined = [a.startswith("tau=") == b.startswith("tau=") for a, b in pairwise(columns)]
    runs = _seeds_text(sorted(counts)).replace("seed", "run")
    title = f"J per controller: IQM over {runs} per point (a failure as ∞), 95 % CI"
    fig = interval_figure(
        panels,
        columns,
        "evaluation delay" if any(t.column == "first" for t in shown) else shown[0].column,
        "J (eq. 2)",
        title,
        reference if has_bound else None,
        "clairvoyant bound J*",
        joined,
    )
    caption = (
        f"J against the swept value, one panel per sweep, one line per controller: the interquartile "
        f"mean over its {runs} (a run that failed counts as J = ∞; an open triangle: IQM = ∞), bars the "
        f"95 % bootstrap interval (an arrow: its upper end is ∞)"
        + ("; dashed: the clairvoyant bound J* of that column." if has_bound else ".")
    )
    return fig, caption


def _float(v: object) -> float:
    return float("nan") if v is None else float(v)
