"""The paper's Tables 1-3 and figures from a run or a Hydra multirun directory.

``python -m dhp_torch.report outputs/multirun/train/2024-01-01/12-00-00`` finds every job directory
below the root (one holding ``metrics.json``, ``error.json`` or a ``.hydra/`` folder) and reads each
into one record per run: its overrides (``.hydra/overrides.yaml``), seed, setting (plant, evaluation
delay, ρ, training delay) and metrics; a seed ensemble's ``members`` are one record each. pandas
groups the records by controller and by every override except those in :data:`NOT_SETTINGS`, so
two different settings never share a cell and a new swept key needs no new code. A row is named by
the evaluation delay (or ρ) and by every other setting that differs between jobs of one column.

A cell holds t_s median (min–max) over the settled runs, the success rate k/n over all its runs
(crashed and diverged ones count as failures, never dropped), e_ss and J medians over the
non-diverged runs, and the paper's value where the row was run by the paper's protocol
(:func:`in_protocol`). A job refused for a bad config (``error.json``) is listed apart, in no cell.
Everything is written into ``root/report``: ``table.md``, ``table.csv`` and PNG figures.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass, field
from fnmatch import fnmatch
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator
from omegaconf import OmegaConf

from dhp_torch.artifacts import read_json, save_figure, write_csv, write_text
from dhp_torch.config import ERROR_FILE
from dhp_torch.figures import curves_figure, delay_figure, state_figure
from dhp_torch.paper import FAILED, PAPER, PAPER_OF_PLANT
from dhp_torch.paths import child, slug

UNKNOWN = "unknown"
DEFAULT = "(default)"
"""The value of an override a job did not set, beside jobs that did."""
INVALID = "invalid config"
ROW_MODES = ("auto", "delay", "rho")
PAPER_CHOICES = ("auto", *PAPER, "none")
CONTROLLER_ORDER = ("dhp", "hdp", "guaranteed_cost", "output_feedback", "lqr")
CONTROLLER_OF_CLASS = {
    "DHP": "dhp", "HDP": "hdp", "GuaranteedCost": "guaranteed_cost", "OutputFeedback": "output_feedback",
    "AugmentedLQR": "lqr", "ZeroController": "zero",
}  # fmt: skip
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
LEGEND = "t_s median (min–max), success k/n, e_ss median %, J median"


@dataclass
class Job:
    """One job directory; ``metrics`` is None for a job that crashed or was refused (``error``)."""

    path: Path
    controller: str
    delay: str
    plant: str | None = None
    rho: float | None = None
    seed: int | None = None
    metrics: dict | None = None
    overrides: dict[str, str] | None = None  # None: no readable .hydra/overrides.yaml
    train_delay: str | None = None
    error: dict | None = None  # error.json of a job refused for a bad config
    row: str = UNKNOWN
    members: list[dict] = field(default_factory=list)

    @property
    def status(self) -> str:
        return "ok" if self.metrics is not None else INVALID if self.error is not None else "failed"

    def runs(self) -> list[dict]:
        """One record per run: the job itself, or each member of a seed ensemble."""
        if self.metrics is None:
            return [{"seed": self.seed, **_outcome(None)}]
        if self.members:
            return [{"seed": _int(m.get("seed"), self.seed), **_outcome(m)} for m in self.members]
        return [{"seed": self.seed, **_outcome(self.metrics)}]


def _num(v: object) -> float | None:
    try:
        v = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _int(v: object, default: int | None = None) -> int | None:
    v = _num(v)
    return default if v is None else int(v)


def _outcome(m: dict | None) -> dict:
    """settled, t_s (settled runs), e_ss and J (non-diverged runs) of one run's metrics; NaN = none."""
    diverged = m is None or bool(m.get("diverged"))
    t_s = None if diverged else _num(m.get("settling_time"))
    settled = t_s is not None and bool(m.get("settled", True))
    value = {k: None if diverged else _num(m.get(k)) for k in ("steady_state_error_pct", "cost")}
    nan = float("nan")
    return {
        "settled": settled,
        "t_s": t_s if settled else nan,
        "e_ss": nan if value["steady_state_error_pct"] is None else value["steady_state_error_pct"],
        "J": nan if value["cost"] is None else value["cost"],
    }


# ---------------------------------------------------------------------------------------- finding jobs
def find_jobs(root: Path, exclude: Path | None = None) -> list[Path]:
    """Job directories under ``root`` (itself included): with metrics.json, error.json or ``.hydra/``."""
    found = {p.parent for name in ("metrics.json", ERROR_FILE, ".hydra") for p in root.rglob(name)}
    skip = exclude.resolve() if exclude is not None else None
    return sorted(
        p for p in found if skip is None or not (p.resolve() == skip or skip in p.resolve().parents)
    )


def load_job(path: Path) -> Job:
    """Read a job's metrics.json (or error.json); the setting of a job without one is from ``.hydra/``."""
    m = _read_dict(path / "metrics.json")
    hydra = _setting_from_hydra(path)
    if m is None:
        error = _read_dict(path / ERROR_FILE)
        if error is None and (path / ERROR_FILE).exists():
            error = {"message": f"unreadable {ERROR_FILE}"}
        return Job(path, **hydra, error=error)
    info = m.get("plant_info") if isinstance(m.get("plant_info"), dict) else {}
    members = m.get("members") if isinstance(m.get("members"), list) else []
    name = m.get("controller")
    return Job(
        path,
        controller=str(CONTROLLER_OF_CLASS.get(name, name) or hydra["controller"]),
        delay=m.get("delay") or hydra["delay"],
        plant=m.get("plant") or info.get("name") or hydra["plant"],
        rho=_num(info.get("rho")) if "rho" in info else hydra["rho"],
        seed=_int(m.get("seed"), hydra["seed"]),
        metrics=m,
        overrides=hydra["overrides"],
        train_delay=m.get("train_delay") if "train_delay" in m else hydra["train_delay"],
        members=[x for x in members if isinstance(x, dict)],
    )


def _read_dict(path: Path) -> dict | None:
    try:
        data = read_json(path)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _load_yaml(path: Path) -> object:
    try:
        return OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    except Exception:  # a missing or broken file: recover what we can elsewhere
        return None


def _setting_from_hydra(job: Path) -> dict:
    """controller, delay, plant, rho, seed, training delay and overrides from ``.hydra/``."""
    cfg = _load_yaml(job / ".hydra" / "config.yaml")
    cfg = cfg if isinstance(cfg, dict) else {}
    listed = _load_yaml(job / ".hydra" / "overrides.yaml")
    overrides = _parse_overrides(listed) if isinstance(listed, list) else None
    given = overrides or {}
    plant = cfg.get("plant") if isinstance(cfg.get("plant"), dict) else {}
    eval_cfg = cfg.get("eval") if isinstance(cfg.get("eval"), dict) else {}
    dt = _num(plant.get("dt"))
    delay = eval_cfg.get("delay") or cfg.get("delay")
    return {
        "controller": _controller_of(cfg.get("algo") or cfg.get("controller"))
        or given.get("algo")
        or given.get("controller")
        or UNKNOWN,
        "delay": _delay_label(delay, dt) or UNKNOWN,
        "plant": plant.get("name") or given.get("plant"),
        "rho": _num(plant.get("rho", given.get("plant.rho"))),
        "seed": _int(cfg.get("seed", given.get("seed"))),
        "overrides": overrides,
        "train_delay": _delay_label(cfg.get("delay"), dt) if _trains(cfg.get("algo")) else None,
    }


def _parse_overrides(listed: list) -> dict[str, str]:
    """{key: value} of Hydra override strings, parsed as Hydra does (``0.10`` and ``0.1`` are one value).

    ``delay@eval.delay=tau1`` has the key ``delay@eval.delay``; ``+key=v`` the key ``key``; a deletion
    ``~key`` the key ``~key``. A value reads as typed for a string, else as JSON (``false``, ``[1, 2]``).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser, parsed = OverridesParser.create(), {}
    for text in (o for o in listed if isinstance(o, str)):
        try:
            (o,) = parser.parse_overrides([text])
        except Exception:  # not Hydra's syntax (a hand-written file): key=value as it stands
            key, _, value = text.partition("=")
            parsed[key.lstrip("+")] = value
            continue
        key = o.key_or_group + (f"@{o.package}" if o.package else "")
        value = o.value()
        parsed[f"~{key}" if o.is_delete() else key] = value if isinstance(value, str) else json.dumps(value)
    return parsed


def _trains(algo: object) -> bool:
    """Whether an ``algo`` config trains networks (DHP, HDP: it has a critic), so has a training delay."""
    return isinstance(algo, dict) and "critic" in algo


def _controller_of(cfg: object) -> str | None:
    """The controller name from a config's ``_target_``: ``dhp_torch.algorithms.dhp.DHP`` → "dhp"."""
    if not isinstance(cfg, dict) or not isinstance(cfg.get("_target_"), str):
        return None
    name = cfg["_target_"].rsplit(".", 1)[-1]
    if name == "trained_controller" and cfg.get("run_dir"):  # re-evaluation of a training run
        trained = _read_dict(Path(cfg["run_dir"]) / "metrics.json")
        return None if trained is None else trained.get("controller")
    return CONTROLLER_OF_CLASS.get(name, re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower())


def _delay_label(cfg: object, dt: float | None) -> str | None:
    """The DelaySchedule.label() of a ``delay/`` config: "tau=2", "Rand[1,5]", "sin[1,4]"."""
    if not isinstance(cfg, dict) or not isinstance(cfg.get("_target_"), str):
        return None
    scale = dt if cfg.get("unit") == "time" and dt else 1.0

    def steps(key: str, default: int) -> int | None:
        v = _num(cfg.get(key, default))
        return None if v is None else round(v / scale)

    kind = cfg["_target_"].rsplit(".", 1)[-1]
    if kind == "ConstantDelay" and steps("tau", 2) is not None:
        return f"tau={steps('tau', 2)}"
    prefix = {"RandomDelay": "Rand", "TimeVaryingDelay": "sin"}.get(kind)
    a, b = steps("a", 1), steps("b", 5 if kind == "RandomDelay" else 4)
    return f"{prefix}[{a},{b}]" if prefix and a is not None and b is not None else None


# ---------------------------------------------------------------------------------------------- records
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


def _fmt(v: float | None, spec: str = "g") -> str:
    return "" if v is None else format(v, spec)


def _paper_text(t_s: float | str | None, e_ss: float | None) -> str:
    if t_s is None:
        return ""
    return FAILED if t_s == FAILED else f"{t_s:g} / {e_ss:g}"


def _t_s_text(c: dict) -> str:
    if not c["settled"]:
        return FAILED
    spread = f" ({c['t_s_min']:g}–{c['t_s_max']:g})" if c["t_s_min"] != c["t_s_max"] else ""
    return f"{c['t_s_median']:g}{spread}"


def markdown_table(cells: dict, rows: list[str], controllers: list[str], paper: str | None) -> str:
    """Rows × controller groups (t_s, success, e_ss %, J, seeds, and the paper's t_s / e_ss)."""
    header, groups = ["row"], []
    for c in controllers:
        with_paper = paper is not None and c in PAPER[paper]
        groups.append((c, with_paper))
        header += [f"{c} t_s", f"{c} success", f"{c} e_ss %", f"{c} J", f"{c} seeds"]
        header += [f"{c} paper t_s / e_ss"] if with_paper else []
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        line = [row.replace("|", "\\|")]
        for c, with_paper in groups:
            cell = cells.get(f"{row}|{c}")
            if cell is None:
                line += [""] * (5 + with_paper)
                continue
            line += [_t_s_text(cell), f"{cell['settled']}/{cell['runs']}", _fmt(cell["e_ss_median"], ".3g")]
            line += [_fmt(cell["J_median"], ".4g"), str(cell["seeds"])]
            line += [_paper_text(cell["paper_t_s"], cell["paper_e_ss"])] if with_paper else []
        lines.append("| " + " | ".join(line) + " |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- figures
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
            if j.metrics:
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
    """Median over seeds of V_model and V_true per iteration i, from training.json histories.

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
        history = training_json.get("history") or []
        key = (group, j.seed if j.seed is not None else str(j.path), json.dumps(history, sort_keys=True))
        histories.setdefault(key, history)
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


# ----------------------------------------------------------------------------------------------- report
def build_report(root: Path, out: Path | None = None, rows: str = "auto", paper: str = "auto") -> dict:
    """Write ``table.md``, ``table.csv`` and the figures into ``out`` (default ``root / "report"``).

    Parameters
    ----------
    root : a run or multirun directory, searched recursively for job directories.
    out : the output folder; excluded from the search.
    rows : "auto" (by ρ if the jobs have more than one ρ, else by evaluation delay), "delay" or "rho".
    paper : "auto" (by plant: example1 → table1, example2 → table2, reactor → table3), a table, "none".

    Returns
    -------
    dict
        ``cells``: {"<row>|<controller>": the CSV fields}, where ``success_rate`` is settled / runs and
        ``paper_t_s`` is a number, "—" (the paper's failure) or None; ``rows``, ``controllers``,
        ``jobs`` (count), ``failed`` (paths of crashed jobs), ``invalid`` (paths of jobs refused for
        a bad config), ``settings`` (the swept keys and their values), ``paper`` (table or None),
        ``figures``, ``out``.
    """
    root = Path(root)
    out = Path(out) if out is not None else root / "report"
    for key, value, allowed in (("--rows", rows, ROW_MODES), ("--paper", paper, PAPER_CHOICES)):
        if value not in allowed:
            raise ValueError(f"{key}: expected one of {', '.join(allowed)}, got {value!r}")
    if not root.is_dir():
        raise ValueError(f"root: {root} is not a directory")
    jobs = [load_job(p) for p in find_jobs(root, exclude=out)]
    if not jobs:
        raise ValueError(f"root: no job directories (metrics.json or .hydra/) under {root}")

    table = _paper_table(jobs, paper)
    by_rho = rows == "rho" or (rows == "auto" and len({j.rho for j in jobs if j.rho is not None}) > 1)
    df = records(jobs, table)
    cells = table_cells(df, by_rho, table)
    for cell in cells.itertuples():
        for i in cell.jobs:
            jobs[i].row = cell.row
    ordered = cells.sort_values("order", kind="stable")
    report = {
        "rows": list(dict.fromkeys(ordered.row)),
        "controllers": sorted(set(cells.controller), key=controller_key),
        "jobs": len(jobs),
        "failed": [str(j.path) for j in jobs if j.status == "failed"],
        "invalid": [str(j.path) for j in jobs if j.status == INVALID],
        "settings": _settings(df),
        "paper": table,
        "out": str(out),
    }
    columns = ["row", "controller", *df.attrs["settings"], *STATS, "seeds", "paper_t_s", "paper_e_ss"]
    report["cells"] = {f"{c['row']}|{c['controller']}": c for c in ordered[columns].to_dict("records")}
    csv_rows = [["" if v is None else v for v in c.values()] for c in report["cells"].values()]
    write_csv(child(out, "table.csv", key="out"), columns, csv_rows)
    report["figures"] = write_figures(jobs, df, cells, out)
    write_text(child(out, "table.md", key="out"), _document(root, jobs, report))
    return report


def _settings(df: pd.DataFrame) -> dict[str, list[str]]:
    """{setting column: its values} over the jobs that ran, for the settings that vary."""
    ran = df[df.status != INVALID]
    return {c: sorted(set(ran[c]), key=_natural) for c in df.attrs["settings"] if ran[c].nunique() > 1}


def _document(root: Path, jobs: list[Job], report: dict) -> str:
    """table.md: where it came from, what was grouped, the legend, the table, failed jobs, figures."""
    failed = [j for j in jobs if j.status == "failed"]
    invalid = [j for j in jobs if j.status == INVALID]
    plants = ", ".join(sorted({j.plant for j in jobs if j.plant})) or UNKNOWN
    table = report["paper"]
    swept = "; ".join(
        f"`{k.removesuffix(' (override)')}`: {', '.join(v)}"
        for k, v in report["settings"].items()
        if k not in CHOOSERS  # the table's columns
    )
    ignored = ", ".join(f"`{k}`" for k in NOT_SETTINGS if k != "seed")
    md = [
        f"# Results from `{root}`",
        "",
        f"{len(jobs)} jobs ({len(failed)} failed, {len(invalid)} invalid config), plant {plants}.",
        "",
        f"Cells: one per controller and setting; a setting is every override but `seed` and {ignored} "
        f"(they cannot change a result), with the plant, evaluation delay and ρ each "
        f"job reports. Differing here: {swept or 'nothing but the controller and seed'}.",
        "",
        f"Legend: {LEGEND}. Medians over seeds; t_s over the settled runs, e_ss and J over the "
        f"non-diverged runs; success counts crashed and diverged runs as failures; "
        f"{FAILED} = no run settled within the horizon.",
    ]
    if table:
        md += [
            "",
            f"paper: its Table {table[-1]}, one run per row ({FAILED}: failed to settle), shown only in "
            "rows run by its protocol (its plant, training delay τ = 2, its evaluation delay, no "
            "override but the algorithm, seed, evaluation delay and, for the reactor, ρ).",
        ]
    md += ["", markdown_table(report["cells"], report["rows"], report["controllers"], table)]
    if failed:
        md += ["## Failed jobs", "", "Crashed or unfinished (`.hydra/`, no metrics.json); not settled:", ""]
        md += [f"- `{j.path.relative_to(root)}`: {j.row}, {j.controller}" for j in failed] + [""]
    if invalid:
        md += ["## Invalid config", "", "Refused before running (error.json); in no cell:", ""]
        md += [f"- `{j.path.relative_to(root)}`: {(j.error or {}).get('message', '')}" for j in invalid]
        md += [""]
    if report["figures"]:
        md += ["## Figures", ""] + [f"![{name[:-4]}]({name})\n" for name in report["figures"]]
    return "\n".join(md)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dhp_torch.report",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "The paper's Tables 1-3 and figures from a run or a Hydra multirun directory.\n\n"
            "Reads every job below ROOT (a folder with metrics.json or .hydra/), groups the jobs by row\n"
            "(evaluation delay or ρ) and controller, and writes table.md, table.csv and PNG figures.\n"
            "A cell: t_s median (min–max) over the settled runs · success k/n over all runs (crashed\n"
            "and diverged ones count as failures) · e_ss and J medians; the paper's value beside it."
        ),
        epilog=(
            "examples:\n"
            "  python -m dhp_torch.train -m experiment=table1      # the sweep behind Table 1\n"
            "  python -m dhp_torch.report outputs/multirun/table1/<date>_<time>\n"
            "  python -m dhp_torch.report outputs/multirun/train/<date>/<time> --paper none --out my_report"
        ),
    )
    parser.add_argument("root", type=Path, help="a run or Hydra multirun directory")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: ROOT/report)")
    parser.add_argument(
        "--rows", choices=ROW_MODES, default="auto", help="rows by evaluation delay or ρ (default: auto)"
    )
    parser.add_argument(
        "--paper", choices=PAPER_CHOICES, default="auto", help="the paper's table beside ours (default: auto)"
    )
    args = parser.parse_args(argv)
    try:
        report = build_report(args.root, args.out, rows=args.rows, paper=args.paper)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    invalid = f", {len(report['invalid'])} invalid config" if report["invalid"] else ""
    counts = f"{report['jobs']} jobs ({len(report['failed'])} failed{invalid})"
    print(f"{counts} → {Path(report['out']) / 'table.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
