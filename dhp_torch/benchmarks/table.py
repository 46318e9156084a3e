"""The suite's table: one row per plant from its cells' records, grouped by half (markdown).

The target of issue 35 per plant: the median J is within 5 % of J* or within 1 % of the nominal LQR,
whichever is larger; where the nominal LQR is more than 20 % above J*, within 5 % of J*
(:func:`target_met`); and every seed settles within the horizon and ends ``converged``
(:func:`all_seeds_good`, counted per half).

J* is the least J the optimiser of the clairvoyant bound found. Where a trained seed's J on the plant
is lower (the optimiser stopped above it, on a plant where its starts diverge), the row takes that J
as J*, the least cost of any input sequence seen, and marks it ‡ (:func:`best_bound`): a gap to a J*
above a trained controller's J would say the controller beats the optimum.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

from dhp_torch.core.metrics import least_cost

TARGET_BOUND = 0.05
"""Median J within 5 % of J* …"""
TARGET_LQR = 0.01
"""… or within 1 % of the nominal LQR, whichever allows more …"""
LQR_FAR = 0.20
"""… unless the nominal LQR is more than 20 % above J*: then within 5 % of J* only."""

HEADER = (
    "| plant | n, m, τ | J* | LQR J (/J*−1) | stoch. LQR J | samples' LQR J (/J*−1) | trained median J | "
    "/J*−1 | t_s (seeds) | settled | converged | train s | target |"
)
KNOWS = (
    "J* knows the plant, F(k) and τ(k) (clairvoyant); the LQR, the nominal A, Ad, B; the stochastic "
    "LQR, those and the law of F(k); the samples' LQR, the linear model fitted to the run's own samples, "
    "as the trained controller knows only those samples (median over the seeds)."
)
"""What each column knows of the plant (a line under the table)."""


PAPER_HEADER = "paper's algorithm J (/J*−1), settled"
"""The column of ``paper=true``: the same settings under ``sizing=paper``."""


def target_allowance(J_star: float, J_lqr: float | None) -> float:
    """The largest median J that meets the target (module docstring); ``inf``-free inputs."""
    by_bound = (1 + TARGET_BOUND) * J_star
    if J_lqr is None or not math.isfinite(J_lqr) or J_lqr > (1 + LQR_FAR) * J_star:
        return by_bound
    return max(by_bound, (1 + TARGET_LQR) * J_lqr)


def target_met(J: float | None, J_star: float, J_lqr: float | None) -> bool:
    """Whether a median J meets the issue's target against J* and the nominal LQR's J."""
    return J is not None and math.isfinite(J) and J <= target_allowance(J_star, J_lqr)


def all_seeds_good(cells: Sequence[dict], seeds: int) -> bool:
    """The issue's other target: every seed settled within the horizon and ended ``converged``."""
    return len(cells) == seeds and all(c["settled"] and c["status"] == "converged" for c in cells)


def median_J(cells: Sequence[dict]) -> float | None:
    """The median over seeds, a diverged seed counted as +inf (``None`` if the median is infinite)."""
    if not cells:
        return None
    J = statistics.median(math.inf if c["J"] is None else c["J"] for c in cells)
    return J if math.isfinite(J) else None


def best_bound(ref: dict, *cells: Sequence[dict] | None) -> tuple[float, bool]:
    """J* of a row and whether a seed of ``cells`` (the default's, the paper's) undercut the optimiser's:
    the least of the optimiser's J* and every finite J of those seeds (module docstring)."""
    least = least_cost(ref["J_star"], (c["J"] for group in cells for c in group or ()))
    return least, least < ref["J_star"]


def _num(v: float | None, digits: int = 3) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:.3g}" if abs(v) >= 1e4 else f"{v:.{digits}f}"


def _gap(J: float | None, J_star: float) -> str:
    if J is None or not math.isfinite(J) or J_star <= 0:
        return "—"
    gap = 100 * (J / J_star - 1)
    return "> +1000 %" if gap > 1000 else f"{gap:+.1f} %"


def paper_column(J_star: float, cells: Sequence[dict] | None) -> str:
    """The paper's algorithm (``sizing=paper``) on a plant: its median J, the gap to J*, seeds settled."""
    if not cells:
        return "—"
    J = median_J(cells)
    return f"{_num(J)} ({_gap(J, J_star)}), {sum(c['settled'] for c in cells)}/{len(cells)}"


def row(
    name: str, shape: str, ref: dict, cells: Sequence[dict], seeds: int, paper: Sequence[dict] | None = None
) -> str:
    """One markdown row of a plant: references, the trained controller over its seeds, the target; with
    ``paper`` (the cells under ``sizing=paper``), that column too."""
    (J_star, undercut), lqr = best_bound(ref, cells, paper), ref["lqr"]
    s = ref["stochastic_lqr"]
    stochastic = f"{_num(s['J'])} ({s['law']})" if s.get("exists") else "does not exist"
    J_samples = median_J([c["samples_lqr"] for c in cells if c.get("samples_lqr")])
    samples = "—" if J_samples is None else f"{_num(J_samples)} ({_gap(J_samples, J_star)})"
    J = median_J(cells)
    t_s = "/".join("—" if c["settling_time"] is None else str(c["settling_time"]) for c in cells)
    settled = sum(c["settled"] for c in cells)
    converged = sum(c["status"] == "converged" for c in cells)
    seconds = statistics.median(c["train_seconds"] for c in cells) if cells else None
    done = len(cells) == seeds
    target = ("pass" if target_met(J, J_star, lqr["J"]) else "miss") if done else f"{len(cells)}/{seeds} done"
    statuses = sorted({c["status"] for c in cells if c["status"] != "converged"})
    mark = " ‡" if undercut else "" if ref.get("bound_converged") else " †"
    verdict = f"{converged}/{len(cells)}" + (f" ({', '.join(statuses)})" if statuses else "")
    return (
        f"| {name} | {shape} | {_num(J_star)}{mark} | {_num(lqr['J'])} ({_gap(lqr['J'], J_star)}) | "
        f"{stochastic} | {samples} | "
        f"{_num(J)} | {_gap(J, J_star)} | {t_s} (N={ref['horizon']}) | {settled}/{len(cells)} | {verdict} | "
        f"{_num(seconds, 0)} | {target} |" + ("" if paper is None else f" {paper_column(J_star, paper)} |")
    )


def markdown(
    halves: dict[str, list[tuple[str, str, dict, list[dict]]]],
    seeds: int,
    command: str,
    paper: dict[str, list[tuple[str, str, dict, list[dict]]]] | None = None,
) -> str:
    """The whole table: a section per half, a row per plant, and a count of targets met; with ``paper``
    (the same halves under ``sizing=paper``) a column of the paper's algorithm."""
    lines = [f"`{command}`", ""]
    header, columns = HEADER, 13
    if paper is not None:
        header, columns = HEADER + f" {PAPER_HEADER} |", 14
        paper_cells = {name: cells for rows in paper.values() for name, _, _, cells in rows}
    for half, rows in halves.items():
        if not rows:
            continue
        met = sum(
            target_met(median_J(c), best_bound(r, c, paper_cells.get(n) if paper else None)[0], r["lqr"]["J"])
            for n, _, r, c in rows
        )
        every = sum(all_seeds_good(c, seeds) for _, _, _, c in rows)
        counts = (
            f"{met}/{len(rows)} meet the J target, {every}/{len(rows)} have every seed settled and converged"
        )
        lines += [f"**{half}** ({counts})", "", header, "|---" * columns + "|"]
        lines += [
            row(name, shape, ref, cells, seeds, None if paper is None else paper_cells.get(name, []))
            for name, shape, ref, cells in rows
        ]
        lines.append("")
    lines.append(KNOWS)
    lines.append("† the optimiser of J* stopped short of its gradient tolerance: J* may lie a little lower.")
    if any(" ‡ |" in line for line in lines):
        lines.append("‡ a trained seed's J was below the optimiser's J*: J* is that J, the least found.")
    return "\n".join(lines)
