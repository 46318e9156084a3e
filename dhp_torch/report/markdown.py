"""table.md: the header saying what was grouped and aggregated, the Markdown table, the job lists."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from dhp_torch.core.paper import FAILED, PAPER
from dhp_torch.report.jobs import INCOMPLETE, INVALID, UNKNOWN, Job
from dhp_torch.report.records import BOUND_LABEL, CHOOSERS, KNOWLEDGE_ORDER, NOT_SETTINGS, controller_key
from dhp_torch.report.stats import CONFIDENCE, MIN_INTERVAL_RUNS, RESAMPLES

LEGEND = "t_s median (min–max), success k/n, e_ss median %, J median over all runs (a failed run as ∞)"
INFINITE = "∞"
COST_RULES = (
    "Every run counts. A run is a success when its evaluation on the true plant settled (so did not "
    "diverge) and its training finished; any other run (diverged, not settled within the horizon, "
    f"crashed, incomplete) counts as J = +∞. J IQM: the interquartile mean (the mean of the middle 50 % "
    f"of the sorted runs) with its {CONFIDENCE:.0%} percentile-bootstrap interval ({RESAMPLES} resamples, "
    f"seed 0); with fewer than {MIN_INTERVAL_RUNS} runs the values are listed instead. {INFINITE} = more "
    "than a quarter of the runs failed (IQM), half or more (median): no finite aggregate. gap = J/J* − 1 "
    "per run against the clairvoyant bound J* for the same plant and evaluation delay (the least cost of "
    "its runs), aggregated the same way, in %; a negative gap says that J* missed the optimum. The "
    "controllable gap is (J − c)/(J* − c) − 1, c the cost no controller changes (x(0)ᵀQx(0) − γ² Σ "
    "‖x(k−τ(k))‖² over the steps whose delayed state is the given history): the gap on the part of J a "
    "controller can change."
)


def _fmt(v: float | None, spec: str = "g") -> str:
    if v is not None and math.isinf(v):
        return INFINITE if v > 0 else f"−{INFINITE}"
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
            line += [_t_s_text(cell), _success_text(cell), _fmt(cell["e_ss_median"], ".3g")]
            line += [_fmt(cell["J_median_all"], ".4g"), str(cell["seeds"])]
            line += [_paper_text(cell["paper_t_s"], cell["paper_e_ss"])] if with_paper else []
        lines.append("| " + " | ".join(line) + " |")
    return "\n".join(lines) + "\n"


def _success_text(cell: dict) -> str:
    """``k/n``, and how many of the n are incomplete when some are."""
    text = f"{cell['success']}/{cell['n']}"
    return text + (f", {cell['incomplete']} incomplete" if cell["incomplete"] else "")


def _aggregate_text(cell: dict, name: str, scale: float = 1.0, unit: str = "", spec: str = ".4g") -> str:
    """``IQM [lo, hi]`` of ``name`` ("J" or "gap"), or the IQM and the values for fewer than 3 runs."""
    value = cell[f"{name}_iqm"]
    if value is None:
        return ""

    def fmt(v: float) -> str:
        return _fmt(v * scale, spec) + unit if math.isfinite(v) else _fmt(v)

    if cell[f"{name}_iqm_lo"] is not None:
        return f"{fmt(value)} [{fmt(cell[f'{name}_iqm_lo'])}, {fmt(cell[f'{name}_iqm_hi'])}]"
    values = sorted(cell[f"{name}_values"])
    return fmt(value) if len(values) == 1 else f"{fmt(value)} (runs: {', '.join(map(fmt, values))})"


def comparison_table(cells: pd.DataFrame) -> str:
    """One line per setting (plant, evaluation delay) and controller variant, ordered by what the
    controller knows: success k/n, J over all runs (IQM [95 % CI], median), and the gap to J*."""
    with_gap = cells.gap_iqm.notna().any()
    header = ["setting", "controller", "knows", "success", "J IQM [95 % CI]", "J median"]
    with_c = with_gap and cells.gap_c_iqm.notna().any()
    header += ["gap IQM [95 % CI]", "gap median"] if with_gap else []
    header += ["controllable gap IQM [95 % CI]", "controllable gap median"] if with_c else []
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    rank = {k: i for i, k in enumerate(KNOWLEDGE_ORDER)}
    order = [
        (r.order[0], r.order[1], rank.get(r.knows, len(rank)), controller_key(r.controller), r.order[2])
        for r in cells.itertuples()
    ]
    for _, r in sorted(zip(order, cells.to_dict("records"), strict=True), key=lambda pair: pair[0]):
        line = [r["setting"], r["variant"], r["knows"], _success_text(r), _aggregate_text(r, "J")]
        line += [_fmt(r["J_median_all"], ".4g")]
        if with_gap:
            gap = r["gap_median_all"]
            line += [_aggregate_text(r, "gap", 100.0, " %", ".3g")]
            line += ["" if gap is None else f"{gap * 100:.3g} %" if math.isfinite(gap) else _fmt(gap)]
        if with_c:
            gap = r["gap_c_median_all"]
            line += [_aggregate_text(r, "gap_c", 100.0, " %", ".3g")]
            line += ["" if gap is None else f"{gap * 100:.3g} %" if math.isfinite(gap) else _fmt(gap)]
        lines.append("| " + " | ".join(v.replace("|", "\\|") for v in line) + " |")
    return "\n".join(lines) + "\n"


def _document(root: Path, jobs: list[Job], report: dict, cells: pd.DataFrame) -> str:
    """table.md: where it came from, what was grouped and how it was aggregated, the two tables,
    failed, incomplete and invalid jobs, figures."""
    failed = [j for j in jobs if j.status == "failed"]
    invalid = [j for j in jobs if j.status == INVALID]
    incomplete = [j for j in jobs if j.status == INCOMPLETE]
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
        f"{len(jobs)} jobs ({len(failed)} failed, {len(invalid)} invalid config"
        + (f", {len(incomplete)} incomplete" if incomplete else "")
        + f"), plant {plants}.",
        "",
        f"Cells: one per controller and setting; a setting is every override but `seed` and {ignored} "
        f"(they cannot change a result), with the plant, evaluation delay and ρ each "
        f"job reports. Differing here: {swept or 'nothing but the controller and seed'}.",
        "",
        f"Legend: {LEGEND}. Medians over seeds; t_s over the settled runs, e_ss over the "
        f"non-diverged runs, J over all runs; {FAILED} = no run settled within the horizon.",
        "",
        COST_RULES,
    ]
    if table:
        md += [
            "",
            f"paper: its Table {table[-1]}, one run per row ({FAILED}: failed to settle), shown only in "
            "rows run by its protocol (its plant, training delay τ = 2, its evaluation delay, no "
            "override but the algorithm, seed, evaluation delay and, for the reactor, ρ).",
        ]
    md += ["", markdown_table(report["cells"], report["rows"], report["controllers"], table)]
    md += ["## Cost over all runs, and what each controller knows", ""]
    md += [f"Rows by setting (the true plant and the evaluation delay); `{BOUND_LABEL}` is the bound.", ""]
    md += [comparison_table(cells)]
    md += job_lists(root, jobs)
    md += ["The page with the compact tables and the figures: [report.md](report.md).", ""]
    return "\n".join(md)


def job_lists(root: Path, jobs: list[Job]) -> list[str]:
    """The incomplete, failed and invalid jobs, each under its heading (nothing when there are none)."""
    failed = [j for j in jobs if j.status == "failed"]
    invalid = [j for j in jobs if j.status == INVALID]
    incomplete = [j for j in jobs if j.status == INCOMPLETE]
    md: list[str] = []
    if incomplete:
        md += [
            "## Incomplete jobs",
            "",
            "Training not finished; none of their unfinished members is a success:",
            "",
        ]
        md += [f"- `{j.path.relative_to(root)}`: {j.row}, {j.controller}: {j.incomplete}" for j in incomplete]
        md += [""]
    if failed:
        md += ["## Failed jobs", "", "Crashed or unfinished (`.hydra/`, no metrics.json); not settled:", ""]
        md += [f"- `{j.path.relative_to(root)}`: {j.row}, {j.controller}" for j in failed] + [""]
    if invalid:
        md += ["## Invalid config", "", "Refused before running (error.json); in no cell:", ""]
        md += [f"- `{j.path.relative_to(root)}`: {(j.error or {}).get('message', '')}" for j in invalid]
        md += [""]
    return md
