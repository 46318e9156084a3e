"""The paper's Tables 1-3 and figures from a run or a Hydra multirun directory.

``python -m dhp_torch.report outputs/multirun/train/2024-01-01/12-00-00`` finds every job directory
below the root (:mod:`~dhp_torch.report.jobs`: a ``.hydra/`` folder, ``error.json``, a metrics.json
naming its setting, or a training.json beside run_config.json) and reads each into one record per run
(:mod:`~dhp_torch.report.records`): its overrides, seed, setting (plant, evaluation delay, ρ, training
delay, a hash of the resolved plant config) and metrics; a seed ensemble's ``members`` are one record
each. pandas groups the records by controller and by every override except those in
:data:`NOT_SETTINGS`, so two different settings never share a cell and a new swept key needs no new
code. A row is named by the evaluation delay (or ρ) and by every other setting that differs between
jobs of one column; two same-named plants with different configs get their hash in the name.

Every aggregate counts every run. A run is a success when it settled on the true plant (so did not
diverge) and its training finished. A cell holds t_s median (min–max) over the settled runs, success
k/n, e_ss median over the non-diverged runs, and J over all runs with a failure as +∞
(:mod:`~dhp_torch.report.stats`): the median, and the interquartile mean with a seeded 95 % percentile
bootstrap interval; where the folder holds the clairvoyant bound J* for the same plant and evaluation
delay, the gap J/J* − 1 aggregated alike; what the controller knows about the plant; and the paper's
value where the row was run by the paper's protocol (:func:`in_protocol`). A job refused for a bad
config (``error.json``) is listed apart, in no cell; a job whose training has not finished is listed as
incomplete and none of its unfinished members is a success.
Everything is written into ``root/report``: ``report.md`` (:mod:`~dhp_torch.report.page`: one page,
a compact table per sweep that fits a 120-character screen, rows the methods named by
:mod:`dhp_torch.core.labels`, and the figures of :mod:`~dhp_torch.report.figures` with their captions),
``table.md`` (:mod:`~dhp_torch.report.markdown`: every statistic of every cell), ``table.csv`` and the
PNG figures.
"""

from __future__ import annotations

import dhp_torch.variants  # noqa: F401  (registers the research members whose labels the report reads)
from dhp_torch.report.build import PAPER_CHOICES, ROW_MODES, build_report
from dhp_torch.report.cli import main
from dhp_torch.report.figures import convergence_curves, read_trajectory, write_figures
from dhp_torch.report.jobs import Job, find_jobs, load_job
from dhp_torch.report.markdown import comparison_table, markdown_table
from dhp_torch.report.page import compact_tables, sweeps
from dhp_torch.report.records import (
    NOT_SETTINGS,
    controller_key,
    in_protocol,
    is_setting,
    knows,
    records,
    row_key,
    table_cells,
)

__all__ = [
    "NOT_SETTINGS",
    "PAPER_CHOICES",
    "ROW_MODES",
    "Job",
    "build_report",
    "compact_tables",
    "comparison_table",
    "controller_key",
    "convergence_curves",
    "find_jobs",
    "in_protocol",
    "is_setting",
    "knows",
    "load_job",
    "main",
    "markdown_table",
    "read_trajectory",
    "records",
    "row_key",
    "sweeps",
    "table_cells",
    "write_figures",
]
