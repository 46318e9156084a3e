"""The paper's Tables 1-3 and figures from a run or a Hydra multirun directory.

``python -m dhp_torch.report outputs/multirun/train/2024-01-01/12-00-00`` finds every job directory
below the root (one holding ``metrics.json`` or a ``.hydra/`` folder), groups the jobs by row (the
evaluation delay, or ρ) and controller, and writes ``table.md``, ``table.csv`` and PNG figures into
``root/report``. A cell holds t_s median (min–max) over the settled runs, the success rate k/n over all
its runs (crashed and diverged ones count as failures, never dropped), e_ss and J medians over the
non-diverged runs, and the paper's value where it has one (PAPER-NOTES, "The paper's own results").
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from dhp_torch.artifacts import read_json, save_figure, write_csv, write_text
from dhp_torch.figures import curves_figure, delay_figure, state_figure
from dhp_torch.paper import FAILED, PAPER, PAPER_OF_PLANT

UNKNOWN = "unknown"
ROW_MODES = ("auto", "delay", "rho")
PAPER_CHOICES = ("auto", *PAPER, "none")
CONTROLLER_ORDER = ("dhp", "hdp", "guaranteed_cost", "output_feedback", "lqr")
CONTROLLER_OF_CLASS = {
    "DHP": "dhp", "HDP": "hdp", "GuaranteedCost": "guaranteed_cost", "OutputFeedback": "output_feedback",
    "AugmentedLQR": "lqr", "ZeroController": "zero",
}  # fmt: skip
CSV_HEADER = (
    "row", "controller", "runs", "settled", "success_rate", "t_s_median", "t_s_min", "t_s_max",
    "e_ss_median", "J_median", "paper_t_s", "paper_e_ss", "seeds",
)  # fmt: skip
LEGEND = "t_s median (min–max), success k/n, e_ss median %, J median"


@dataclass
class Job:
    """One job directory; ``metrics`` is None for a job that crashed before writing metrics.json."""

    path: Path
    controller: str
    delay: str
    plant: str | None = None
    rho: float | None = None
    seed: int | None = None
    metrics: dict | None = None
    row: str = UNKNOWN

    @property
    def settled(self) -> bool:
        m = self.metrics
        return bool(
            m
            and not m.get("diverged")
            and m.get("settled", True)
            and _num(m.get("settling_time")) is not None
        )

    def value(self, key: str) -> float | None:
        """A finite metric of a non-diverged run, else None."""
        return None if not self.metrics or self.metrics.get("diverged") else _num(self.metrics.get(key))


def _num(v: object) -> float | None:
    try:
        v = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# ---------------------------------------------------------------------------------------- finding jobs
def find_jobs(root: Path, exclude: Path | None = None) -> list[Path]:
    """Job directories under ``root`` (itself included): those with metrics.json or ``.hydra/``."""
    found = {p.parent for p in root.rglob("metrics.json")} | {p.parent for p in root.rglob(".hydra")}
    skip = exclude.resolve() if exclude is not None else None
    return sorted(
        p for p in found if skip is None or not (p.resolve() == skip or skip in p.resolve().parents)
    )


def load_job(path: Path) -> Job:
    """Read a job's metrics.json; a crashed job's setting is recovered from ``.hydra/``."""
    try:
        m = read_json(path / "metrics.json")
    except (OSError, ValueError):
        m = None
    hydra = _setting_from_hydra(path)
    if m is None:
        return Job(path, **hydra)
    info = m.get("plant_info") or {}
    seed = m.get("seed", hydra["seed"])
    return Job(
        path,
        controller=CONTROLLER_OF_CLASS.get(m.get("controller"), m.get("controller")) or hydra["controller"],
        delay=m.get("delay") or hydra["delay"],
        plant=m.get("plant") or info.get("name") or hydra["plant"],
        rho=_num(info.get("rho")) if "rho" in info else hydra["rho"],
        seed=None if seed is None else int(seed),
        metrics=m,
    )


def _load_yaml(path: Path) -> object:
    try:
        return OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    except Exception:  # a missing or broken file: recover what we can elsewhere
        return None


def _setting_from_hydra(job: Path) -> dict:
    """controller, delay, plant, rho, seed from ``.hydra/config.yaml`` (then overrides.yaml)."""
    cfg = _load_yaml(job / ".hydra" / "config.yaml")
    cfg = cfg if isinstance(cfg, dict) else {}
    listed = _load_yaml(job / ".hydra" / "overrides.yaml")
    overrides = dict(o.lstrip("+~").split("=", 1) for o in listed or [] if isinstance(o, str) and "=" in o)
    plant = cfg.get("plant") if isinstance(cfg.get("plant"), dict) else {}
    eval_cfg = cfg.get("eval") if isinstance(cfg.get("eval"), dict) else {}
    delay = eval_cfg.get("delay") or cfg.get("delay")
    seed = _num(cfg.get("seed", overrides.get("seed")))
    return {
        "controller": _controller_of(cfg.get("algo") or cfg.get("controller"))
        or overrides.get("algo")
        or overrides.get("controller")
        or UNKNOWN,
        "delay": _delay_label(delay, _num(plant.get("dt"))) or UNKNOWN,
        "plant": plant.get("name") or overrides.get("plant"),
        "rho": _num(plant.get("rho", overrides.get("plant.rho"))),
        "seed": None if seed is None else int(seed),
    }


def _controller_of(cfg: object) -> str | None:
    """The controller name from a config's ``_target_``: ``dhp_torch.algorithms.dhp.DHP`` → "dhp"."""
    if not isinstance(cfg, dict) or not isinstance(cfg.get("_target_"), str):
        return None
    name = cfg["_target_"].rsplit(".", 1)[-1]
    if name == "trained_controller" and cfg.get("run_dir"):  # re-evaluation of a training run
        try:
            return read_json(Path(cfg["run_dir"]) / "metrics.json").get("controller")
        except (OSError, ValueError):
            return None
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


# ------------------------------------------------------------------------------------------ the table
def rho_label(rho: float) -> str:
    return f"ρ={rho:g}"


def row_key(row: str) -> tuple:
    """Sort key: ρ ascending; "tau=N" by N, then "Rand[a,b]", then other delays; "unknown" last.

    A row of a report over several plants is "<plant> <label>" and sorts by plant first.
    """
    plant, _, label = row.rpartition(" ")
    if match := re.fullmatch(r"ρ=(.+)", label):
        return (plant, 0, float(match[1]), label)
    if match := re.fullmatch(r"tau=(\d+)", label):
        return (plant, 1, int(match[1]), label)
    return (plant, 2 if label.startswith("Rand[") else 3 if label != UNKNOWN else 4, 0, label)


def controller_key(controller: str) -> tuple:
    order = CONTROLLER_ORDER.index(controller) if controller in CONTROLLER_ORDER else len(CONTROLLER_ORDER)
    return (order + (controller == UNKNOWN), controller)


def cell_stats(jobs: list[Job]) -> dict:
    """runs, settled, success_rate, t_s median/min/max (settled runs), e_ss and J medians, seeds."""
    t_s = [j.value("settling_time") for j in jobs if j.settled]
    e_ss = [v for j in jobs if (v := j.value("steady_state_error_pct")) is not None]
    J = [v for j in jobs if (v := j.value("cost")) is not None]
    return {
        "runs": len(jobs),
        "settled": len(t_s),
        "success_rate": len(t_s) / len(jobs),
        "t_s_median": _median(t_s),
        "t_s_min": min(t_s, default=None),
        "t_s_max": max(t_s, default=None),
        "e_ss_median": _median(e_ss),
        "J_median": _median(J),
        "seeds": len({j.seed for j in jobs}),
    }


def _median(values: list) -> float | None:
    return float(np.median(values)) if values else None


def _paper_table(jobs: list[Job], paper: str) -> str | None:
    if paper == "auto":
        plants = {j.plant for j in jobs if j.plant}
        return PAPER_OF_PLANT.get(plants.pop()) if len(plants) == 1 else None
    return None if paper == "none" else paper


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
        line = [row]
        for c, with_paper in groups:
            cell = cells.get(f"{row}|{c}")
            if cell is None:
                line += [""] * 5
            else:
                success = f"{cell['settled']}/{cell['runs']}"
                line += [_t_s_text(cell), success, _fmt(cell["e_ss_median"], ".3g")]
                line += [_fmt(cell["J_median"], ".4g"), str(cell["seeds"])]
            if with_paper:
                line.append(_paper_text(*PAPER[paper][c].get(row, (None, None))))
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
    """The finished job with the smallest seed whose trajectory.csv reads, with its x and τ."""
    for j in sorted(jobs, key=lambda j: (-1 if j.seed is None else j.seed, str(j.path))):
        try:
            if j.metrics:
                return (j, *read_trajectory(j.path / "trajectory.csv"))
        except (OSError, ValueError, KeyError):  # missing or malformed: try the next seed
            continue
    return None


def _slug(row: str) -> str:
    return re.sub(r"[^A-Za-z0-9._\-]", "", row.replace("ρ", "rho").replace(",", "-").replace(" ", "_"))


def convergence_curves(jobs: list[Job]) -> dict[str, np.ndarray]:
    """Median over seeds of V_model and V_true per iteration i, from training.json histories.

    Jobs sharing one training (same controller, seed and history, e.g. restored from ``train_cache``)
    count once; at iteration i the median is over the runs that reached i.
    """
    several_plants = len({j.plant for j in jobs if j.plant}) > 1
    histories: dict[tuple, tuple[tuple, list]] = {}
    for j in sorted(jobs, key=lambda j: str(j.path)):
        try:
            training = read_json(j.path / "training.json")
        except (OSError, ValueError):
            continue
        group = (j.plant or UNKNOWN if several_plants else "", training.get("algo") or j.controller)
        history = training.get("history") or []
        key = (*group, j.seed if j.seed is not None else str(j.path), json.dumps(history, sort_keys=True))
        histories.setdefault(key, (group, history))
    curves = {}
    for plant, c in sorted({g for g, _ in histories.values()}, key=lambda g: (g[0], controller_key(g[1]))):
        runs = [h for g, h in histories.values() if g == (plant, c)]
        for v in ("V_model", "V_true"):
            y = np.full(max(map(len, runs), default=0), np.nan)
            for i in range(len(y)):
                reached = [_num(h[i].get(v)) for h in runs if len(h) > i]
                if finite := [r for r in reached if r is not None]:
                    y[i] = np.median(finite)
            if np.isfinite(y).any():
                curves[f"{plant} {c} {v}".lstrip()] = y
    return curves


def write_figures(jobs: list[Job], rows: list[str], controllers: list[str], out: Path) -> list[str]:
    """states_<controller>_<row>.png, delay_draw.png, convergence.png; returns the file names."""
    names = []
    label = {r: r.rpartition(" ")[2] for r in rows}  # without the plant of a several-plant report
    shown = [r for r in rows if label[r] == "tau=2"] or rows[:1]
    shown += [r for r in rows if label[r].startswith("Rand[")]
    for row in dict.fromkeys(shown):
        for c in controllers:
            if found := _representative([j for j in jobs if j.row == row and j.controller == c]):
                rep, x, _ = found
                name = f"states_{c}_{_slug(row)}.png"
                save_figure(state_figure(x, f"{rep.plant}, {c}, {label[row]} (seed {rep.seed})"), out / name)
                names.append(name)
    rand = sorted({j.delay for j in jobs if j.delay.startswith("Rand[")}, key=row_key)
    if rand and (found := _representative([j for j in jobs if j.delay == rand[0]])):
        save_figure(delay_figure(found[2], f"one draw of τ(k): {rand[0]}"), out / "delay_draw.png")
        names.append("delay_draw.png")
    if curves := convergence_curves(jobs):
        values = np.concatenate(list(curves.values()))
        values = values[np.isfinite(values)]
        logy = bool(values.min() > 0 and values.max() > 100 * values.min())  # spans decades
        fig = curves_figure(curves, "$V_i(x_0)$", "V_i convergence: median over seeds", logy=logy)
        save_figure(fig, out / "convergence.png")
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
        ``jobs`` (count), ``failed`` (paths of crashed jobs), ``paper`` (table or None), ``figures``, ``out``.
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

    by_rho = rows == "rho" or (rows == "auto" and len({j.rho for j in jobs if j.rho is not None}) > 1)
    several_plants = len({j.plant for j in jobs if j.plant}) > 1  # then never pool two plants in a cell
    for j in jobs:
        j.row = (rho_label(j.rho) if j.rho is not None else UNKNOWN) if by_rho else j.delay
        j.row = f"{j.plant or UNKNOWN} {j.row}" if several_plants else j.row
    report = {
        "rows": sorted({j.row for j in jobs}, key=row_key),
        "controllers": sorted({j.controller for j in jobs}, key=controller_key),
        "jobs": len(jobs),
        "failed": [str(j.path) for j in jobs if j.metrics is None],
        "paper": _paper_table(jobs, paper),
        "out": str(out),
    }
    report["cells"] = cells = {}
    for row in report["rows"]:
        for c in report["controllers"]:
            if group := [j for j in jobs if j.row == row and j.controller == c]:
                cells[f"{row}|{c}"] = cell = {"row": row, "controller": c, **cell_stats(group)}
                paper_value = PAPER.get(report["paper"], {}).get(c, {}).get(row, (None, None))
                cell["paper_t_s"], cell["paper_e_ss"] = paper_value
    csv_rows = [["" if c[k] is None else c[k] for k in CSV_HEADER] for c in cells.values()]
    write_csv(out / "table.csv", CSV_HEADER, csv_rows)
    report["figures"] = write_figures(jobs, report["rows"], report["controllers"], out)
    write_text(out / "table.md", _document(root, jobs, report, by_rho))
    return report


def _document(root: Path, jobs: list[Job], report: dict, by_rho: bool) -> str:
    """table.md: where it came from, the legend, the table, the failed jobs and the figures."""
    failed, table = [j for j in jobs if j.metrics is None], report["paper"]
    plants = ", ".join(sorted({j.plant for j in jobs if j.plant})) or UNKNOWN
    md = [
        f"# Results from `{root}`",
        "",
        f"{len(jobs)} jobs ({len(failed)} failed), plant {plants}, rows by {'ρ' if by_rho else 'delay'}.",
        "",
        f"Legend: {LEGEND}. Medians over seeds; t_s over the settled runs, e_ss and J over the "
        f"non-diverged runs; success counts crashed and diverged runs as failures; "
        f"{FAILED} = no run settled within the horizon.",
    ]
    if table:
        md += ["", f"paper: its Table {table[-1]}, one run per row ({FAILED}: failed to settle)."]
    md += ["", markdown_table(report["cells"], report["rows"], report["controllers"], table)]
    if failed:
        md += ["## Failed jobs", "", "Crashed or unfinished (`.hydra/`, no metrics.json); not settled:", ""]
        md += [f"- `{j.path.relative_to(root)}`: {j.row}, {j.controller}" for j in failed] + [""]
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
    print(f"{report['jobs']} jobs ({len(report['failed'])} failed) → {Path(report['out']) / 'table.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
