"""report.md: one page per report folder, compact tables that fit a 120-character screen, the figures.

The cells of :func:`~dhp_torch.report.records.table_cells` are regrouped into one table per sweep
(the ``experiment`` override a job ran, else one table) and plant: rows the controllers, named by
their method (:mod:`dhp_torch.core.labels`: critic view, uncertainty mode, training delay schedule),
columns the swept value (the evaluation delay, ρ, or the one other setting that varies in the sweep).
What every trained row of a table shares is said once, in the table's header line, not in each row.
A table wider than :data:`WIDTH` characters is split into column groups, the row names repeated.
The long form (every statistic of every cell) stays in table.csv and table.md.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from dhp_torch.core.labels import NO_UNCERTAINTY, columns_label, critic_view, schedule_text
from dhp_torch.core.paper import FAILED
from dhp_torch.models.parts import LINEAR_PARTS, parts_name
from dhp_torch.report.jobs import INCOMPLETE, INVALID, UNKNOWN, Job
from dhp_torch.report.markdown import COST_RULES, job_lists
from dhp_torch.report.records import BOUND, DEFAULT, _natural, _text, controller_key, row_key
from dhp_torch.report.stats import CONFIDENCE

WIDTH = 120
"""The widest line of a compact table: a terminal 120 characters wide shows it unwrapped."""
ABSORBED = (
    "algo", "controller (override)", "algo.state", "algo.uncertainty", "algo.distribution",
    "controller.distribution", "experiment", "delay (override)", "delay@eval.delay",
)  # fmt: skip
"""Settings a compact table says otherwise: the method label (critic view, uncertainty mode,
training delay schedule, the stochastic LQR's law), the table itself (``experiment``) and its
columns (the evaluation delay)."""
ABSORBED_PREFIXES = ("delay.", "eval.delay.")
INFINITE = "∞"
BOUND_ROW = "clairvoyant J*"
"""The row name of the bound J* (it knows F(k), f and τ(k))."""
T_S_LEGEND = (
    "t_s median (min–max) over the settled runs, success k/n · the paper's t_s where the paper has the"
    " cell (every cell of the sweep is shown, so that ours stand beside each other too)"
)


@dataclass
class Sweep:
    """One compact table: its cells, columns and the row name of every cell."""

    name: str
    cells: pd.DataFrame
    column: str  # the cells' column holding the swept value
    columns: list[str]
    rows: list[str] = field(default_factory=list)
    row_of: dict[int, str] = field(default_factory=dict)  # cells' index → row name
    common: list[str] = field(default_factory=list)  # what every trained row shares


def _absorbed(column: str) -> bool:
    key = column.removesuffix(" (override)")
    return column in ABSORBED or key.startswith(ABSORBED_PREFIXES)


def short_name(cell: dict) -> str:
    """The controller with its critic view and, for the stochastic LQR, its law of F."""
    algo = cell.get("algo") if cell.get("algo") not in (None, "", "(default)") else cell["controller"]
    name = critic_view(str(algo), cell.get("state") or None)
    if cell["controller"] == BOUND:
        return BOUND_ROW
    if cell["controller"] == "stochastic_lqr" and cell.get("distribution"):
        law = "uniform" if cell["distribution"] == "scalar" else cell["distribution"]
        return f"{name} {law}"
    return name


def sweeps(cells: pd.DataFrame) -> list[Sweep]:
    """The compact tables of a report: one per plant and ``experiment`` value, in the report's order."""
    cells = cells.sort_values("order", kind="stable")
    extras = list(cells.attrs.get("extras", []))
    sweep_of = cells["experiment"] if "experiment" in cells else pd.Series("", index=cells.index)
    keys = list(dict.fromkeys(zip(cells.plant_label, sweep_of, strict=True)))
    out = []
    for plant, name in sorted(keys, key=lambda k: (k[0], _natural(str(k[1])))):
        part = cells[(cells.plant_label == plant) & (sweep_of == name)]
        column = "first"
        if part["first"].nunique() == 1:  # the evaluation delay is fixed: sweep what varies instead
            free = [c for c in extras if not _absorbed(c) and part[c].nunique() > 1]
            column = free[0] if free else "first"
        values = list(dict.fromkeys(part[column]))
        values.sort(key=row_key if column == "first" else _natural)
        title = " ".join(str(p) for p in (plant, name) if p) or "all runs"
        sweep = Sweep(title, part, column, [_column_text(column, v) for v in values])
        _name_rows(sweep, [c for c in extras if not _absorbed(c) and c != column])
        out.append(sweep)
    return out


def _column_text(column: str, value: str) -> str:
    return value if column == "first" else _text(column, value)


def _name_rows(sweep: Sweep, others: list[str]) -> None:
    """Row names: the method, its uncertainty mode and training schedule where they vary in the
    table, and the other settings that vary; cells that would share a row and column are split."""
    cells = sweep.cells
    records = cells.to_dict("records")
    base = [
        (short_name(r), "" if r.get("uncertainty") in NO_UNCERTAINTY else r["uncertainty"],
         tuple(_text(c, r[c]) for c in others if cells[c].nunique() > 1))
        for r in records
    ]  # fmt: skip
    column_of = [_column_text(sweep.column, r[sweep.column]) for r in records]
    schedule: dict[int, str] = {}
    for key in dict.fromkeys(base):
        members = [i for i, b in enumerate(base) if b == key]
        seen = [column_of[i] for i in members]
        if len(seen) == len(set(seen)):  # one cell per column: one schedule for the row
            text = schedule_text(
                [records[i]["train_delay"] for i in members], [records[i]["delay"] for i in members]
            )
            schedule |= {i: text for i in members}
        else:  # trained at several delays in one column: a row per training delay
            schedule |= {i: schedule_text([records[i]["train_delay"]]) for i in members}
    trained = [i for i, r in enumerate(records) if r.get("train_delay")]
    names = []
    for part, values in (
        ("uncertainty", [base[i][1] for i in trained]),
        ("schedule", [schedule[i] for i in trained]),
    ):
        if len(set(values)) == 1 and values[0]:
            sweep.common.append(values[0] if part == "schedule" else f"uncertainty={values[0]}")
            names.append(part)
    for c in others:  # a setting every trained row shares (algo.action_delayed=true): said once
        values = {str(records[i][c]) for i in trained}
        if len(values) == 1 and (value := values.pop()) not in (DEFAULT, "", "nan", "None"):
            sweep.common.append(_text(c, value))
    rows = []
    for i, (name, uncertainty, extra) in enumerate(base):
        parts = [name]
        parts += [uncertainty] if "uncertainty" not in names and uncertainty else []
        parts += [schedule[i]] if "schedule" not in names and schedule[i] else []
        rows.append(", ".join([*parts, *extra]))
    if len(set(zip(rows, column_of, strict=True))) < len(rows):  # still shared: the full row names
        rows = [f"{row} ({r['row']})" for row, r in zip(rows, records, strict=True)]
    sweep.row_of = dict(zip(cells.index, rows, strict=True))
    order = sorted(range(len(rows)), key=lambda i: (controller_key(records[i]["controller"]), rows[i]))
    sweep.rows = list(dict.fromkeys(rows[i] for i in order))


def _g(v: float | None, decimals: int | None = None) -> str:
    """3 significant digits, or ``decimals`` after the point (an interval's ends, as its centre's)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if math.isinf(v):
        return INFINITE if v > 0 else f"−{INFINITE}"
    return f"{v:.3g}" if decimals is None else f"{v:.{decimals}f}"


def _decimals(v: float) -> int:
    """Decimals of ``v`` at 3 significant digits (6.43 → 2, 18.1 → 1, 129 → 0)."""
    return max(0, 2 - math.floor(math.log10(abs(v)))) if math.isfinite(v) and v != 0 else 2


def cost_text(cell: dict, name: str = "J", scale: float = 1.0) -> str:
    """``k/n IQM [lo,hi]``: successes over runs, the IQM over all runs (a failure as ∞), its 95 %
    interval; the IQM alone below 3 runs; ``… inc`` counts runs whose training has not finished."""
    value = cell[f"{name}_iqm"]
    if value is None:
        return ""
    lo, hi = cell[f"{name}_iqm_lo"], cell[f"{name}_iqm_hi"]
    text = _g(value * scale)
    if lo is not None:  # the interval's ends to the decimals of its centre (or lower end)
        d = _decimals(value * scale if math.isfinite(value) else lo * scale)
        while d < 4 and math.isfinite(hi) and lo != hi and round(lo * scale, d) == round(hi * scale, d):
            d += 1  # an interval that is not one point never reads as one
        text = f"{_g(value * scale, d)} [{_g(lo * scale, d)},{_g(hi * scale, d)}]"
    if name != "J":
        return text
    head = f"{cell['success']}/{cell['n']}" + (f" {cell['incomplete']} inc" if cell["incomplete"] else "")
    return f"{head} {text}"


def t_s_text(cell: dict) -> str:
    """``t_s median (min–max) k/n · paper``: our settling time over the settled runs beside the paper's."""
    if not cell["settled"]:
        ours = FAILED
    else:
        spread = f" ({cell['t_s_min']:g}–{cell['t_s_max']:g})" if cell["t_s_min"] != cell["t_s_max"] else ""
        ours = f"{cell['t_s_median']:g}{spread}"
    paper, mine = cell["paper_t_s"], f"{ours} {cell['success']}/{cell['n']}"
    if paper is None:  # a cell the paper does not report: ours alone
        return mine
    return f"{mine} · {paper if paper == FAILED else f'{paper:g}'}"


def _grid(sweep: Sweep, text) -> list[list[str]]:
    """The table as text: a header row (controller, the columns), then one row per row name."""
    grid = {row: [""] * len(sweep.columns) for row in sweep.rows}
    for i, cell in sweep.cells.iterrows():
        column = sweep.columns.index(_column_text(sweep.column, cell[sweep.column]))
        grid[sweep.row_of[i]][column] = text(cell.to_dict())
    rows = [[row, *values] for row, values in grid.items() if any(values)]
    return [["controller", *sweep.columns], *rows] if rows else []


def render(grid: list[list[str]], width: int = WIDTH) -> str:
    """Markdown of a grid; split into column groups (the first column repeated) beyond ``width``."""
    if not grid:
        return ""
    esc = [[v.replace("|", "\\|") for v in row] for row in grid]

    def line(values: list[str]) -> str:
        return "| " + " | ".join(values) + " |"

    groups, current = [], []
    for c in range(1, len(esc[0])):
        trial = [0, *current, c]
        if current and max(len(line([r[k] for k in trial])) for r in esc) > width:
            groups.append(current)
            current = []
        current.append(c)
    groups.append(current)
    out = []
    for g in groups:
        cols = [0, *g]
        out += [line([esc[0][k] for k in cols]), "|" + "---|" * len(cols)]
        out += [line([r[k] for k in cols]) for r in esc[1:]] + [""]
    return "\n".join(out)


def compact_tables(cells: pd.DataFrame, with_paper: bool = True) -> str:
    """Every compact table of a report: per sweep J (and the gap to J*), then t_s against the paper."""
    md = []
    for sweep in sweeps(cells):
        varies = "rows: the controllers" + (
            f"; every trained row {', '.join(sweep.common)}" if sweep.common else ""
        )
        md += [f"### {sweep.name}", "", f"Columns: {_axis_name(sweep)}; {varies}.", ""]
        md += [f"J: success k/n, J IQM over all runs (a failure as ∞) [{CONFIDENCE:.0%} CI].", ""]
        md += [render(_grid(sweep, cost_text))]
        if sweep.cells.gap_iqm.notna().any():
            md += ["Gap to the clairvoyant bound, J/J* − 1 in %: IQM [95 % CI].", ""]
            md += [render(_grid(sweep, lambda c: cost_text(c, "gap", 100.0)))]
        if sweep.cells.gap_c_iqm.notna().any():
            md += [
                "Gap on the controllable part, (J − c)/(J* − c) − 1 in % (c: the cost no controller "
                "changes): "
                "IQM [95 % CI].",
                "",
            ]
            md += [render(_grid(sweep, lambda c: cost_text(c, "gap_c", 100.0)))]
        if with_paper and sweep.cells.paper_t_s.notna().any():
            md += [f"t_s beside the paper's (its protocol only): {T_S_LEGEND}.", ""]
            md += [render(_grid(sweep, t_s_text))]
    return "\n".join(md)


def _axis_name(sweep: Sweep) -> str:
    if sweep.column != "first":
        return f"`{sweep.column.removesuffix(' (override)')}`"
    return "ρ" if all(c.startswith("ρ=") for c in sweep.columns) else "the evaluation delay"


def settings_text(sweep: Sweep) -> str:
    """The settings every run of a sweep shares (overrides a job set, "(default)" left out)."""
    cells, shared = sweep.cells, []
    for c in cells.attrs.get("extras", []):
        values = set(cells[c]) - {"", DEFAULT}
        if len(values) == 1 and cells[c].nunique() == 1:
            shared.append(_text(c, values.pop()))
    return f"Settings: {', '.join(shared)}." if shared else ""


def _wrap(text: str) -> str:
    """A paragraph wrapped to :data:`WIDTH` (a terminal shows report.md without a long line)."""
    return textwrap.fill(text, WIDTH, break_long_words=False, break_on_hyphens=False)


def _given(cell: dict, key: str):
    """The value a row set for the override ``key`` as text, ``None`` where it did not set it."""
    value = str(cell.get(key, DEFAULT))
    return None if value in (DEFAULT, "nan") else value


def knows_table(cells: pd.DataFrame) -> str:
    """What each controller knows about the plant, once per short name."""
    rows = {}
    for cell in sorted(cells.to_dict("records"), key=lambda c: controller_key(c["controller"])):
        name = short_name(cell) + ("" if cell.get("uncertainty") in NO_UNCERTAINTY else
                                   f", {cell['uncertainty']}")  # fmt: skip
        phase = _given(cell, "algo.phase")
        name += columns_label(phase).note(phase)  # it also knows the steps k (algo.phase)
        if phase is None and cell.get("phase"):  # algo.phase: null, sized by the run from its samples
            name += columns_label(cell["phase"]).sized_note(cell["phase"])
        per_delay = str(cell.get("algo.action.per_delay", DEFAULT)).lower() == "true"
        name += LINEAR_PARTS.get(parts_name(per_delay)).action_note  # … and τ(k) at run time (a gain per τ)
        if cell.get("controller") == "dual_mode" and not name.startswith("dual_mode"):  # a trained action
            name += ", eval.dual_mode"  # … with its model's local law near the origin
        rows.setdefault(name, cell["knows"])
    return render([["controller", "knows"], *([k, v] for k, v in rows.items())])


def page(root: Path, jobs: list[Job], report: dict, cells: pd.DataFrame) -> str:
    """report.md: what was run, the rules of every aggregate, the compact tables, what each controller
    knows, the figures with their captions, and the jobs that failed or did not finish."""
    failed = sum(j.status == "failed" for j in jobs)
    invalid = sum(j.status == INVALID for j in jobs)
    incomplete = sum(j.status == INCOMPLETE for j in jobs)
    plants = ", ".join(sorted({j.plant for j in jobs if j.plant})) or UNKNOWN
    counts = f"{len(jobs)} jobs ({failed} failed, {invalid} invalid config" + (
        f", {incomplete} incomplete)" if incomplete else ")"
    )
    md = [f"# {plants}: report of `{root}`", "", f"{counts}; one table per sweep (`experiment`).", ""]
    md += [_wrap(COST_RULES), ""]
    if report["paper"]:
        md += [f"The paper's t_s (its Table {report['paper'][-1]}) only in rows run by its protocol.", ""]
    md += ["## Tables", "", compact_tables(cells, with_paper=report["paper"] is not None)]
    md += ["## What each controller knows", "", knows_table(cells)]
    if report["figures"]:
        md += ["## Figures", ""]
        for name, caption in report["figures"]:
            md += [f"![{name.removesuffix('.png')}]({name})", "", _wrap(f"*{caption}*"), ""]
    md += job_lists(root, jobs)
    md += ["Every statistic of every cell: [table.md](table.md), [table.csv](table.csv).", ""]
    return "\n".join(md)
