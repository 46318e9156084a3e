"""build_report: find the jobs, aggregate them into cells, write table.md, table.csv and the figures."""

from __future__ import annotations

from pathlib import Path

from dhp_torch.core.artifacts import write_csv, write_text
from dhp_torch.core.paper import PAPER
from dhp_torch.core.paths import child
from dhp_torch.report.figures import write_figures
from dhp_torch.report.jobs import INCOMPLETE, INVALID, find_jobs, load_job
from dhp_torch.report.markdown import _document
from dhp_torch.report.page import page
from dhp_torch.report.records import (
    HONEST,
    STATS,
    _paper_table,
    _settings,
    controller_key,
    records,
    table_cells,
)

ROW_MODES = ("auto", "delay", "rho")
PAPER_CHOICES = ("auto", *PAPER, "none")


def build_report(
    root: Path, out: Path | None = None, rows: str = "auto", paper: str = "auto", figures: bool = True
) -> dict:
    """Write report.md, table.md, table.csv and the figures into ``out`` (default ``root / "report"``).

    Parameters
    ----------
    root : a run or multirun directory, searched recursively for job directories.
    out : the output folder; excluded from the search.
    rows : "auto" (by ρ if the jobs have more than one ρ, else by evaluation delay), "delay" or "rho".
    paper : "auto" (by plant: example1 → table1, example2 → table2, reactor → table3), a table, "none".
    figures : ``False``: the tables and report.md without the PNG figures (rendering them is most of a
        report's time).

    Returns
    -------
    dict
        ``cells``: {"<row>|<controller>": the CSV fields and the runs' ``J_values``, ``gap_values``,
        ``gap_c_values``},
        where ``success_rate`` is success / n (:data:`~dhp_torch.report.records.HONEST`) and
        ``paper_t_s`` is a number, "—" (the paper's failure) or None; ``rows``, ``controllers``,
        ``jobs`` (count), ``failed`` (paths of crashed jobs), ``incomplete`` (paths of jobs whose
        training has not finished), ``invalid`` (paths of jobs refused for a bad config),
        ``settings`` (the swept keys and their values), ``paper`` (table or None), ``figures``
        ((file name, caption) per figure), ``out``.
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
        "incomplete": [str(j.path) for j in jobs if j.status == INCOMPLETE],
        "invalid": [str(j.path) for j in jobs if j.status == INVALID],
        "settings": _settings(df),
        "paper": table,
        "out": str(out),
    }
    columns = [
        "row",
        "controller",
        *df.attrs["settings"],
        *STATS,
        "seeds",
        "paper_t_s",
        "paper_e_ss",
        *HONEST,
    ]
    shown = [*columns, "J_values", "gap_values", "gap_c_values"]
    report["cells"] = {f"{c['row']}|{c['controller']}": c for c in ordered[shown].to_dict("records")}
    csv_rows = [["" if c[k] is None else c[k] for k in columns] for c in report["cells"].values()]
    write_csv(child(out, "table.csv", key="out"), columns, csv_rows)
    report["figures"] = write_figures(jobs, df, cells, out) if figures else []
    write_text(child(out, "table.md", key="out"), _document(root, jobs, report, ordered))
    write_text(child(out, "report.md", key="out"), page(root, jobs, report, ordered))
    return report
