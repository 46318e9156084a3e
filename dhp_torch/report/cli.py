"""The command line: ``python -m dhp_torch.report ROOT [--out DIR] [--rows …] [--paper …]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dhp_torch.report.build import PAPER_CHOICES, ROW_MODES, build_report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dhp_torch.report",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "The paper's Tables 1-3 and figures from a run or a Hydra multirun directory.\n\n"
            "Reads every job below ROOT (a folder with metrics.json or .hydra/), groups the jobs by row\n"
            "(evaluation delay or ρ) and controller, and writes report.md (one page: a compact table per\n"
            "sweep, figures with captions), table.md and table.csv (every statistic) and PNG figures.\n"
            "A cell: t_s median (min–max) over the settled runs · success k/n over all runs (a success\n"
            "settled on the true plant after a finished training) · e_ss median · J over all runs, a\n"
            "failure as +inf: median, and IQM with a 95 % bootstrap interval · the gap J/J* - 1 to the\n"
            "clairvoyant bound where the folder holds one; the paper's value beside it."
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
    invalid += f", {len(report['incomplete'])} incomplete" if report["incomplete"] else ""
    counts = f"{report['jobs']} jobs ({len(report['failed'])} failed{invalid})"
    print(f"{counts} → {Path(report['out']) / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
