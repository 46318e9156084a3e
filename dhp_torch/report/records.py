"""Records and cells: one row per run, grouped by pandas into one cell per controller and setting.

:func:`records` turns jobs into a DataFrame (one row per run: a job, or each member of a seed
ensemble); :func:`table_cells` groups it by controller and by every setting (every override except
those in :data:`NOT_SETTINGS`), so two different settings never share a cell and a new swept key
needs no new code.
"""

from __future__ import annotations

import re
from fnmatch import fnmatch

import pandas as pd

from dhp_torch.paper import PAPER, PAPER_OF_PLANT
from dhp_torch.report.jobs import INVALID, UNKNOWN, Job, _num

DEFAULT = "(default)"
"""The value of an override a job did not set, beside jobs that did."""
CONTROLLER_ORDER = ("dhp", "hdp", "guaranteed_cost", "output_feedback", "lqr")
NOT_SETTINGS = (
    "seed", "threads", "device", "resume", "train_cache", "trainer.progress", "logger", "logger.*", "hydra",
    "hydra.*",
    "hydra/*",
)  # fmt: skip
"""Override keys (fnmatch patterns) that never split a cell: ``seed``, which a cell aggregates over,
and keys that cannot change a result: torch threads, the progress bar, where trainings are cached,
TensorBoard logging, and Hydra's own settings (launcher, output folders)."""
PAPER_KEYS = ("algo", "controller", "plant", "delay@eval.delay", "eval.delay.*", "delay", "delay.*")
"""Overrides that keep a job within the paper's protocol: the algorithm, the paper's plant, the
evaluation delay, and the training delay (checked to be τ = 2); besides, ``plant.rho`` for the
reactor and ``experiment=table1|table2|table3`` (the paper's tables as this repository runs them)."""
CHOOSERS = ("algo", "controller (override)")
"""The records' columns of the overrides that choose the controller: a table's columns, not its rows."""
SETTING = ("plant", "delay", "rho")
"""The setting every job reports itself (metrics.json or .hydra/config.yaml), beside its overrides."""
STATS = ("runs", "settled", "success_rate", "t_s_median", "t_s_min", "t_s_max", "e_ss_median", "J_median")


def is_setting(key: str) -> bool:
    """Whether an override key can change a result (is not in :data:`NOT_SETTINGS`)."""
    return not any(fnmatch(key, pattern) for pattern in NOT_SETTINGS)


def _column(key: str) -> str:
    """The records' column of an override key (``plant`` the group choice, beside ``plant`` the name)."""
    return f"{key} (override)" if key in (*SETTING, "controller", "seed") else key


def in_protocol(job: Job, table: str) -> bool:
    """Whether a job ran the paper's protocol for ``table``: its plant, training delay τ = 2, and no
    result-changing override beyond :data:`PAPER_KEYS` (the evaluation delay is checked per row)."""
    if job.overrides is None or PAPER_OF_PLANT.get(job.plant or "") != table:
        return False
    if job.train_delay not in (None, "tau=2"):
        return False
    for key, value in job.overrides.items():
        allowed = (
            not is_setting(key)
            or any(fnmatch(key, p) for p in PAPER_KEYS)
            or (key == "plant.rho" and table == "table3")
            or (key == "experiment" and value in PAPER)
        )
        if not allowed:
            return False
    return True


def records(jobs: list[Job], table: str | None = None) -> pd.DataFrame:
    """One row per run: ``job`` (index into ``jobs``), ``status``, ``controller``, the setting
    columns (``df.attrs["settings"]``: :data:`SETTING`, then one per override key, as strings with
    "" or :data:`DEFAULT` where unset), ``seed``, ``settled``, ``t_s``, ``e_ss``, ``J``, ``protocol``."""
    keys = sorted({k for j in jobs for k in (j.overrides or {}) if is_setting(k)})
    rows = []
    for i, j in enumerate(jobs):
        setting = {
            "plant": j.plant or "",
            "delay": j.delay,
            "rho": "" if j.rho is None else f"{j.rho:g}",
        }
        setting |= {_column(k): (j.overrides or {}).get(k, DEFAULT) for k in keys}
        protocol = table is not None and in_protocol(j, table)
        head = {"job": i, "status": j.status, "controller": j.controller, **setting, "protocol": protocol}
        rows += [{**head, **run} for run in j.runs()]
    df = pd.DataFrame(rows)
    df.attrs["settings"] = [*SETTING, *map(_column, keys)]
    return df


# ------------------------------------------------------------------------------------------ the table
def rho_label(rho: float | str) -> str:
    return f"ρ={float(rho):g}"


def row_key(row: str) -> tuple:
    """Sort key of a row's first part: ρ ascending; "tau=N" by N; "Rand[a,b]"; other delays; "unknown"."""
    if match := re.fullmatch(r"ρ=(.+)", row):
        return (0, float(match[1]), row)
    if match := re.fullmatch(r"tau=(\d+)", row):
        return (1, int(match[1]), row)
    return (2 if row.startswith("Rand[") else 3 if row != UNKNOWN else 4, 0, row)


def controller_key(controller: str) -> tuple:
    order = CONTROLLER_ORDER.index(controller) if controller in CONTROLLER_ORDER else len(CONTROLLER_ORDER)
    return (order + (controller == UNKNOWN), controller)


def _natural(value: str) -> tuple:
    number = _num(value)
    return (0, number, "") if number is not None else (1, 0.0, value)


def _text(column: str, value: str) -> str:
    """How a setting reads in a row's name: ``tau=1``, ``ρ=0.1``, ``key=value``."""
    if column == "delay":
        return value
    if column == "rho":
        return rho_label(value) if value else ""
    return f"{column.removesuffix(' (override)')}={value}"


def varying(df: pd.DataFrame, columns: list[str], within: list[str]) -> list[str]:
    """The columns that take more than one value inside some group of ``within``."""
    if df.empty:
        return []
    counts = df.groupby(within, sort=False)[columns].nunique()
    return [c for c in columns if (counts[c] > 1).any()]


def paper_value(table: str | None, controller: str, delay: str, rho: str) -> tuple:
    """(t_s, e_ss) of the paper's row for this evaluation delay (tables 1-2) or ρ at τ = 2 (table 3)."""
    values = PAPER.get(table or "", {}).get(controller, {})
    if table == "table3":
        found = values.get(rho_label(rho)) if rho and delay == "tau=2" else None
    else:
        found = None if rho else values.get(delay)
    return found or (None, None)


def _paper_table(jobs: list[Job], paper: str) -> str | None:
    if paper == "auto":
        plants = {j.plant for j in jobs if j.plant}
        return PAPER_OF_PLANT.get(plants.pop()) if len(plants) == 1 else None
    return None if paper == "none" else paper


def table_cells(df: pd.DataFrame, by_rho: bool, table: str | None) -> pd.DataFrame:
    """One row per (controller, setting): the statistics, its row name and order, the paper's value.

    Invalid-config runs are left out. A row is one setting, its cells the controllers run in it:
    the row name lists the plant (if several), the evaluation delay or ρ, then every other setting
    that differs between runs of that plant and delay/ρ (the override choosing the controller,
    ``algo`` or ``controller``, only where it differs for one controller name), so that two cells
    of one column never share a name.
    """
    valid = df[df.status != INVALID]
    settings = df.attrs["settings"]
    base = "rho" if by_rho else "delay"
    others = [c for c in settings if c not in ("plant", base)]
    chooser = [c for c in others if c in CHOOSERS]
    extras = varying(valid, [c for c in others if c not in CHOOSERS], ["plant", base])
    extras = [c for c in others if c in extras or c in varying(valid, chooser, ["plant", base, "controller"])]
    several_plants = valid.plant[valid.plant != ""].nunique() > 1
    cells = (
        valid.groupby(["controller", *settings], sort=False)
        .agg(
            runs=("settled", "size"),
            settled=("settled", "sum"),
            t_s_median=("t_s", "median"),
            t_s_min=("t_s", "min"),
            t_s_max=("t_s", "max"),
            e_ss_median=("e_ss", "median"),
            J_median=("J", "median"),
            seeds=("seed", lambda s: s.nunique(dropna=False)),
            protocol=("protocol", "all"),
            jobs=("job", lambda s: sorted(set(s))),
        )
        .reset_index()
    )
    cells["success_rate"] = cells.settled / cells.runs
    first = cells[base].map(lambda v: v if base == "delay" else rho_label(v) if v else UNKNOWN)
    parts = cells.apply(lambda r: [_text(c, r[c]) for c in extras], axis=1)
    cells["first"] = first
    cells["row"] = [
        " ".join(p for p in [plant if several_plants else "", f, *ps] if p)
        for plant, f, ps in zip(cells.plant, first, parts, strict=True)
    ]
    cells["order"] = [
        (plant if several_plants else "", row_key(f), tuple(_natural(r[c]) for c in extras))
        for plant, f, (_, r) in zip(cells.plant, first, cells.iterrows(), strict=True)
    ]
    paper = [
        paper_value(table, r.controller, r.delay, r.rho) if r.protocol else (None, None)
        for r in cells.itertuples()
    ]
    cells["paper_t_s"], cells["paper_e_ss"] = [p[0] for p in paper], [p[1] for p in paper]
    cells.attrs["extras"] = extras
    return cells.astype(object).where(cells.notna(), None)


def _settings(df: pd.DataFrame) -> dict[str, list[str]]:
    """{setting column: its values} over the jobs that ran, for the settings that vary."""
    ran = df[df.status != INVALID]
    return {c: sorted(set(ran[c]), key=_natural) for c in df.attrs["settings"] if ran[c].nunique() > 1}
