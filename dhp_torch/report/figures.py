"""The report's figures: a representative run's states per shown cell, one draw of τ(k), V_i(x0)."""

from __future__ import annotations

import json
from fnmatch import fnmatch
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from dhp_torch.artifacts import save_figure
from dhp_torch.figures import curves_figure, delay_figure, state_figure
from dhp_torch.paths import child, slug
from dhp_torch.report.jobs import Job, _int, _num, _read_dict
from dhp_torch.report.records import _text, controller_key, records, row_key, varying


def read_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """x ``(N+1, n)`` and τ(0) … τ(N−1) from a trajectory.csv (header k, tau, x_1…x_n, u_1…u_m)."""
    data = np.atleast_1d(np.genfromtxt(path, delimiter=",", names=True))
    x = np.stack([data[name] for name in data.dtype.names if name.startswith("x_")], axis=1)
    tau = data["tau"]
    return x, tau[np.isfinite(tau)].astype(np.int64)


def _representative(jobs: list[Job]) -> tuple[Job, np.ndarray, np.ndarray] | None:
    """The finished job with the smallest seed whose trajectory.csv reads, with its x and τ.

    A seed ensemble's trajectory.csv is its first member's; its seed is that member's.
    """
    for j in sorted(jobs, key=lambda j: (-1 if _shown_seed(j) is None else _shown_seed(j), str(j.path))):
        try:
            if j.metrics and j.status == "ok":  # an incomplete job's trajectory is of an older training
                return (j, *read_trajectory(j.path / "trajectory.csv"))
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


def _convergence(jobs: list[Job], df: pd.DataFrame) -> tuple[dict[str, np.ndarray], list[int]]:
    """:func:`convergence_curves` and the number of distinct trainings behind each curve."""
    evaluation = ("delay", "delay@eval.delay", "eval.delay.*")
    training = [c for c in df.attrs["settings"] if not any(fnmatch(c, e) for e in evaluation)]
    per_job = df.drop_duplicates("job").set_index("job")
    histories: dict[tuple, list] = {}
    for i, j in sorted(enumerate(jobs), key=lambda ij: str(ij[1].path)):
        training_json = _read_dict(j.path / "training.json")
        if training_json is None or j.status != "ok":
            continue
        group = (training_json.get("algo") or j.controller, *per_job.loc[i, training])
        # every member of an ensemble draws its own curve into the median, not member 0 alone
        for r, member in enumerate(training_json.get("members") or [training_json]):
            history = member.get("history") or []
            seed = member.get("seed", j.seed)
            who = seed if seed is not None else f"{j.path}#{r}"
            histories.setdefault((group, who, json.dumps(history, sort_keys=True)), history)
    groups = pd.DataFrame([g for g, _, _ in histories], columns=["controller", *training]).drop_duplicates()
    shown = [c for c in training if c == "plant" or c in varying(groups, training, ["controller"])]
    several_plants = groups.plant[groups.plant != ""].nunique() > 1 if len(groups) else False
    curves, seed_counts = {}, []
    for g in sorted(map(tuple, groups.itertuples(index=False)), key=lambda g: (g[1:], controller_key(g[0]))):
        runs = [h for (group, _, _), h in histories.items() if group == g]
        seed_counts.append(len(runs))
        setting = dict(zip(training, g[1:], strict=True))
        words = [setting["plant"] if several_plants else "", g[0]]
        words += [_text(c, setting[c]) for c in shown if c != "plant"]
        for v in ("V_model", "V_true"):
            y = np.full(max(map(len, runs), default=0), np.nan)
            for i in range(len(y)):
                reached = [_num(h[i].get(v)) for h in runs if len(h) > i and isinstance(h[i], dict)]
                if finite := [r for r in reached if r is not None]:
                    y[i] = np.median(finite)
            if np.isfinite(y).any():
                curves[" ".join(w for w in [*words, v] if w)] = y
    return curves, seed_counts


def write_figures(jobs: list[Job], df: pd.DataFrame, cells: pd.DataFrame, out: Path) -> list[str]:
    """states_<controller>_<row>.png, delay_draw.png, convergence.png; returns the file names."""
    names: list[str] = []
    shown = cells[cells["first"] == "tau=2"]
    if shown.empty and len(cells):
        shown = cells[cells["first"] == min(cells["first"], key=row_key)]
    shown = pd.concat([shown, cells[cells["first"].str.startswith("Rand[")]])
    for cell in shown.sort_values("order").itertuples():
        if found := _representative([jobs[i] for i in cell.jobs]):
            rep, x, _ = found
            seeds = f"seed {_shown_seed(rep)}" + (f", one of {cell.seeds} seeds" if cell.seeds > 1 else "")
            title = f"{rep.plant}, {cell.controller}, {cell.row} ({seeds})"
            name = _unique_name(f"states_{slug(cell.controller)}_{slug(cell.row)}.png", cell.row, set(names))
            save_figure(_integer_ticks(state_figure(x, title)), child(out, name, key="controller"))
            names.append(name)
    ok = [j for j in jobs if j.status == "ok"]
    rand = sorted({j.delay for j in ok if j.delay.startswith("Rand[")}, key=row_key)
    if rand and (found := _representative([j for j in ok if j.delay == rand[0]])):
        title = f"one draw of τ(k): {rand[0]} ({found[0].path.name})"
        save_figure(_integer_ticks(delay_figure(found[2], title)), child(out, "delay_draw.png", key="out"))
        names.append("delay_draw.png")
    curves, seed_counts = _convergence(jobs, df)
    if curves:
        title = f"$V_i(x_0)$: median over {_seeds_text(seed_counts)} per curve, at i over those reaching i"
        values = np.concatenate(list(curves.values()))
        values = values[np.isfinite(values)]
        logy = bool(values.min() > 0 and values.max() > 100 * values.min())  # spans decades
        fig = _integer_ticks(curves_figure(curves, "$V_i(x_0)$", title, logy=logy))
        save_figure(fig, child(out, "convergence.png", key="out"))
        names.append("convergence.png")
    return names
