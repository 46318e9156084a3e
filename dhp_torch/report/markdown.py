"""table.md: the header saying what was grouped and aggregated, the Markdown table, the job lists."""

from __future__ import annotations

from pathlib import Path

from dhp_torch.paper import FAILED, PAPER
from dhp_torch.report.jobs import INVALID, UNKNOWN, Job
from dhp_torch.report.records import CHOOSERS, NOT_SETTINGS

LEGEND = "t_s median (min–max), success k/n, e_ss median %, J median"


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
