"""Records and cells: one row per run, grouped by pandas into one cell per controller and setting.

:func:`records` turns jobs into a DataFrame (one row per run: a job, or each member of a seed
ensemble); :func:`table_cells` groups it by controller and by every setting (every override except
those in :data:`NOT_SETTINGS`), so two different settings never share a cell and a new swept key
needs no new code.

Every aggregate counts every run. A run is a *success* when its evaluation on the true plant settled
(so did not diverge) and its training finished; any other run (diverged, not settled, crashed,
incomplete) enters the cost statistics as J = +∞ (:mod:`dhp_torch.report.stats`): the interquartile
mean with its bootstrap interval, and the median over all runs. Where the folder holds the
clairvoyant bound J* for the same plant and evaluation delay, every run also has a gap J/J* − 1,
aggregated the same way. Each controller is labelled with what it knows about the plant (:func:`knows`).
"""

from __future__ import annotations

import re
from fnmatch import fnmatch

import numpy as np
import pandas as pd

from dhp_torch.core.labels import DUAL_MODE_CHOICE, PHASE_ASSUMPTION, columns_label
from dhp_torch.core.paper import PAPER, PAPER_OF_PLANT
from dhp_torch.report.jobs import INVALID, UNKNOWN, Job, _num
from dhp_torch.report.stats import iqm, iqm_interval, median_all

DEFAULT = "(default)"
"""The value of an override a job did not set, beside jobs that did."""
CONTROLLER_ORDER = (
    "dhp",
    "hdp",
    "dual_mode",
    "stochastic_lqr",
    "guaranteed_cost",
    "output_feedback",
    "lqr",
    "clairvoyant",
)
BOUND = "clairvoyant"
"""The controller whose cost is the bound J*: the open-loop optimum on the true plant."""
BOUND_LABEL = "clairvoyant bound J* (knows F(k), f, τ(k))"
SAMPLES_ONLY = "samples of the plant only"
SAMPLES_AND_STRUCTURE = "samples + H, E (+ law of F)"
SAMPLES_AND_CLOCK = f"samples with their step k + k at run time ({PHASE_ASSUMPTION})"
"""A phase-aware controller (``algo.phase``): it learns ω from the samples' steps and reads k's clock."""
SAMPLES_AND_DELAY = "samples + τ(k) at run time"
SAMPLES_CLOCK_AND_DELAY = f"samples with their step k + k and τ(k) at run time ({PHASE_ASSUMPTION})"
"""A controller scheduled on the delay (``algo.action.per_delay``): it reads the measured τ(k) itself."""
KNOWS = {
    "dhp": SAMPLES_ONLY,
    "hdp": SAMPLES_ONLY,
    "dual_mode": f"{SAMPLES_ONLY} ({DUAL_MODE_CHOICE})",  # a trained action and its identified model
    "lqr": "nominal A, Ad, B",
    "stochastic_lqr": "nominal A, Ad, B + H, E + law of F",
    "guaranteed_cost": "nominal A, Ad, B + H, E (norm bound)",
    "output_feedback": "a fixed output gain (no model)",
    "zero": "nothing (u = 0)",
    BOUND: "everything, incl. F(k), f, τ(k)",
}
"""What each comparator knows about the true plant; a trained one by ``algo.uncertainty`` (:func:`knows`)."""
KNOWLEDGE_ORDER = (SAMPLES_ONLY, SAMPLES_AND_DELAY, SAMPLES_AND_CLOCK, SAMPLES_CLOCK_AND_DELAY,
                   SAMPLES_AND_STRUCTURE, *(KNOWS[c] for c in (
    "stochastic_lqr", "guaranteed_cost", "lqr", "output_feedback", "zero", BOUND)))  # fmt: skip
"""Order of the comparison table: learned from samples, then with H, E, then the model-based designs."""
NOT_SETTINGS = (
    "seed", "threads", "device", "resume", "train_cache", "trainer.progress", "logger", "logger.*", "hydra",
    "hydra.*",
    "hydra/*",
    "eval.figures",
)  # fmt: skip
"""Override keys (fnmatch patterns) that never split a cell: ``seed``, which a cell aggregates over,
and keys that cannot change a result: torch threads, the progress bar, where trainings are cached,
TensorBoard logging, Hydra's own settings (launcher, output folders) and whether the jobs drew figures."""
PAPER_KEYS = ("algo", "controller", "plant", "delay@eval.delay", "eval.delay.*", "delay", "delay.*")
"""Overrides that keep a job within the paper's protocol: the algorithm, the paper's plant, the
evaluation delay, and the training delay (checked to be τ = 2); besides, ``plant.rho`` for the
reactor and ``experiment=table1|table2|table3`` (the paper's tables as this repository runs them)."""
CHOOSERS = ("algo", "controller (override)")
"""The records' columns of the overrides that choose the controller: a table's columns, not its rows."""
SETTING = ("plant", "delay", "rho")
"""The setting every job reports itself (metrics.json or .hydra/config.yaml), beside its overrides."""
STATS = ("runs", "settled", "success_rate", "t_s_median", "t_s_min", "t_s_max", "e_ss_median", "J_median")
HONEST = (
    "n", "success", "incomplete", "J_iqm", "J_iqm_lo", "J_iqm_hi", "J_median_all", "J_star", "gap_iqm",
    "gap_iqm_lo", "gap_iqm_hi", "gap_median_all", "fixed_cost", "gap_c_iqm", "gap_c_iqm_lo", "gap_c_iqm_hi",
    "gap_c_median_all", "knows",
)  # fmt: skip
"""The CSV columns over all runs: n runs, successes, incomplete ones; J's IQM and its 95 % interval (empty
for n < 3) and median with failures as +∞; the bound J* and the gap J/J* − 1 aggregated alike; c, the
cost no controller changes, and the gap on the controllable part (J − c)/(J* − c) − 1 (``gap_c``)."""
BOUND_KEY = ("plant", "plant_config", "delay", "rho", "eval_delay_config")
"""What a run shares with the bound it is compared with: the true plant and the evaluation delay."""


def knows(controller: str, uncertainty: str | None = None, phase: int = 0, scheduled: bool = False) -> str:
    """What ``controller`` knows about the plant: a trained one (dhp, hdp) learns from samples, with
    ``algo.uncertainty`` expected or worst_case also uses the structure H, E (and the law of F), with
    ``algo.phase`` ≥ 1 the samples' steps k and the step k at run time, and with an action scheduled on
    the delay (``scheduled``: ``algo.action.per_delay``) τ(k) at run time."""
    if controller in ("dhp", "hdp") and uncertainty in ("expected", "worst_case"):
        return SAMPLES_AND_STRUCTURE
    steps = columns_label(phase).steps  # it reads the step k at run time (a clock)
    if controller in ("dhp", "hdp") and (steps or scheduled):
        return {(True, False): SAMPLES_AND_CLOCK, (False, True): SAMPLES_AND_DELAY}.get(
            (steps, scheduled), SAMPLES_CLOCK_AND_DELAY
        )
    return KNOWS.get(controller, UNKNOWN)


def controller_label(controller: str, distribution: str | None = None) -> str:
    """The comparison table's name of a controller: the bound says what it knows, stochastic_lqr its law."""
    if controller == BOUND:
        return BOUND_LABEL
    if controller == "stochastic_lqr" and distribution:
        return f"stochastic_lqr ({'uniform' if distribution == 'scalar' else distribution})"
    return controller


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
        head |= {"plant_config": j.plant_config, "eval_delay_config": j.eval_delay_config}
        head |= {
            "knows": knows(j.controller, j.uncertainty, j.phase, j.scheduled),
            "distribution": j.distribution or "",
        }
        head |= {
            "state": j.state or "",
            "uncertainty": j.uncertainty or "",
            "train_delay": j.train_delay or "",
            "phase": str(j.phase) if j.phase else "",  # as it ran (also a sized one)
        }
        rows += [{**head, **run} for run in j.runs()]
    df = pd.DataFrame(rows)
    df.attrs["settings"] = [*SETTING, *map(_column, keys)]
    if not df.empty:
        df["gap"] = gaps(df)
        df["gap_c"] = controllable_gaps(df)
    return df


def controllable_gaps(df: pd.DataFrame) -> pd.Series:
    """(J − c)/(J* − c) − 1 per run (+∞ for a failed run), c the cost no controller changes, as its
    bound's run recorded it (:func:`dhp_torch.core.metrics.fixed_cost`), J* from :func:`gaps`; NaN without
    them or for J* − c ≤ 0."""
    bound = df[(df.controller == BOUND) & (df.status != INVALID) & np.isfinite(df.J.astype(float))]
    c = bound.groupby(list(BOUND_KEY)).fixed_cost.first().rename("c")
    joined = df.join(c, on=list(BOUND_KEY))
    df["fixed_cost"] = joined.c.to_numpy()
    room = joined.J_star - joined.c
    return (joined.J_all - joined.c) / room.where(room > 0) - 1.0


def gaps(df: pd.DataFrame) -> pd.Series:
    """J/J* − 1 per run (+∞ for a failed run), J* the least cost of a :data:`BOUND` run sharing its
    :data:`BOUND_KEY`; NaN where there is none or J* ≤ 0 (no ratio)."""
    bound = df[(df.controller == BOUND) & (df.status != INVALID) & np.isfinite(df.J.astype(float))]
    J_star = bound.groupby(list(BOUND_KEY)).J.min().rename("J_star")
    joined = df.join(J_star, on=list(BOUND_KEY))
    ratio = joined.J_all / joined.J_star.where(joined.J_star > 0) - 1.0
    df["J_star"] = joined.J_star.to_numpy()
    return ratio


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
    cells = (
        valid.groupby(["controller", *settings, "plant_config"], sort=False)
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
            success=("success", "sum"),
            incomplete=("incomplete", "sum"),
            J_values=("J_all", list),
            gap_values=("gap", list),
            gap_c_values=("gap_c", list),
            J_star=("J_star", "min"),
            fixed_cost=("fixed_cost", "first"),
            knows=("knows", lambda s: " / ".join(sorted(set(s)))),
            distribution=("distribution", lambda s: ", ".join(sorted(set(s) - {""}))),
            state=("state", _joined),
            uncertainty=("uncertainty", _joined),
            train_delay=("train_delay", _joined),
            phase=("phase", _joined),
        )
        .reset_index()
    )
    cells["n"] = cells.runs
    cells["success_rate"] = cells.success / cells.runs
    cells = cells.join(cells.apply(_cost_stats, axis=1, result_type="expand"))
    cells["label"] = [
        controller_label(c, d) for c, d in zip(cells.controller, cells.distribution, strict=True)
    ]
    first = cells[base].map(lambda v: v if base == "delay" else rho_label(v) if v else UNKNOWN)
    parts = cells.apply(lambda r: [_text(c, r[c]) for c in extras], axis=1)
    cells["first"] = first
    plant = _plant_labels(cells, first, parts)
    several_plants = plant[plant != ""].nunique() > 1
    cells["plant_label"] = plant if several_plants else ""
    cells["row"] = [
        " ".join(p for p in [name if several_plants else "", f, *ps] if p)
        for name, f, ps in zip(plant, first, parts, strict=True)
    ]
    cells["order"] = [
        (name if several_plants else "", row_key(f), tuple(_natural(r[c]) for c in extras))
        for name, f, (_, r) in zip(plant, first, cells.iterrows(), strict=True)
    ]
    cells["setting"] = [  # the comparison table's setting: the true plant and the evaluation delay
        " ".join(p for p in [name if several_plants else "", f, *ps] if p)
        for name, f, ps in zip(plant, first, _plant_parts(cells, extras), strict=True)
    ]
    cells["variant"] = [  # … and what else differs: the controller's own settings
        " ".join([label, *(_text(c, r[c]) for c in extras if not _is_plant_key(c))])
        for label, (_, r) in zip(cells.label, cells.iterrows(), strict=True)
    ]
    paper = [
        paper_value(table, r.controller, r.delay, r.rho) if r.protocol else (None, None)
        for r in cells.itertuples()
    ]
    cells["paper_t_s"], cells["paper_e_ss"] = [p[0] for p in paper], [p[1] for p in paper]
    cells.attrs["extras"] = extras
    return cells.astype(object).where(cells.notna(), None)


def _joined(values: pd.Series) -> str:
    """The distinct non-empty values of a cell's runs, "/"-joined ("" for none)."""
    return "/".join(sorted(set(values) - {""}))


def _cost_stats(cell: pd.Series) -> dict:
    """J and gap over all of a cell's runs (+∞ for a failure): IQM, its 95 % interval, the median."""
    out = {}
    for name, values in (("J", cell.J_values), ("gap", cell.gap_values), ("gap_c", cell.gap_c_values)):
        x = np.asarray(values, dtype=float)
        if name != "J" and (x.size == 0 or np.isnan(x).any()):  # no bound for some run: no gap
            out |= {f"{name}_iqm": None, f"{name}_iqm_lo": None, f"{name}_iqm_hi": None}
            out[f"{name}_median_all"] = None
            continue
        interval = iqm_interval(x)
        out[f"{name}_iqm"] = iqm(x)
        out[f"{name}_iqm_lo"], out[f"{name}_iqm_hi"] = interval if interval is not None else (None, None)
        out[f"{name}_median_all"] = median_all(x)
    return out


def _is_plant_key(column: str) -> bool:
    """Whether a setting column changes the true plant (a ``plant.*`` override or the plant choice)."""
    key = column.removesuffix(" (override)")
    return key == "plant" or key.startswith(("plant.", "+plant."))


def _plant_parts(cells: pd.DataFrame, extras: list[str]) -> list[list[str]]:
    return [[_text(c, r[c]) for c in extras if _is_plant_key(c)] for _, r in cells.iterrows()]


def _plant_labels(cells: pd.DataFrame, first: pd.Series, parts: pd.Series) -> pd.Series:
    """The plant name of each cell, with a short hash of its resolved config where two plants of one
    name (different matrices, γ², …) would otherwise share a row."""
    named = [" ".join([p, f, *ps]) for p, f, ps in zip(cells.plant, first, parts, strict=True)]
    clash = cells.assign(named=named).groupby("named").plant_config.transform("nunique") > 1
    shared = set(cells.plant[clash])
    return pd.Series(
        [
            f"{p} [{h}]" if p in shared and h else p
            for p, h in zip(cells.plant, cells.plant_config, strict=True)
        ],
        index=cells.index,
    )


def _settings(df: pd.DataFrame) -> dict[str, list[str]]:
    """{setting column: its values} over the jobs that ran, for the settings that vary."""
    ran = df[df.status != INVALID]
    return {c: sorted(set(ran[c]), key=_natural) for c in df.attrs["settings"] if ran[c].nunique() > 1}
