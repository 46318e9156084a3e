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

from dhp_torch.report.build import PAPER_CHOICES, ROW_MODES, build_report
from dhp_torch.report.cli import main
from dhp_torch.report.figures import convergence_curves, read_trajectory, write_figures
from dhp_torch.report.jobs import Job, find_jobs, load_job
from dhp_torch.report.markdown import markdown_table
from dhp_torch.report.records import (
    NOT_SETTINGS,
    controller_key,
    in_protocol,
    is_setting,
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
    "controller_key",
    "convergence_curves",
    "find_jobs",
    "in_protocol",
    "is_setting",
    "load_job",
    "main",
    "markdown_table",
    "read_trajectory",
    "records",
    "row_key",
    "table_cells",
    "write_figures",
]
