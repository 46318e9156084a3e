"""The command line: ``python -m dhp_torch.report root=ROOT [out=DIR] [rows=…] [paper=…] [figures=false]``.

``key=value`` as every other app takes its settings; the older ``ROOT --out DIR --rows … --paper …``
stay as aliases. The report path pattern of the docs and of ``--help`` is :data:`PATTERN`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dhp_torch.config import ConfigError
from dhp_torch.report.build import PAPER_CHOICES, ROW_MODES, build_report

KEYS = ("root", "out", "rows", "paper", "figures")
"""The settings of ``python -m dhp_torch.report``, as ``key=value``."""
PATTERN = "outputs/multirun/<experiment>/<date>_<time>"
"""Where an experiment's sweeps are: ``hydra.sweep.dir`` of ``configs/experiment/``, experiments/tables.sh."""


def flags(argv: list[str]) -> list[str]:
    """``key=value`` arguments as argparse's ``ROOT --out DIR``; anything else as it is.

    An argument with ``=`` whose key is not one of :data:`KEYS` is a :class:`ConfigError` (a path
    with ``=`` in it is given as ``root=<path>``)."""
    out: list[str] = []
    for arg in argv:
        key, eq, value = arg.partition("=")
        if not eq or arg.startswith("-"):
            out.append(arg)
        elif key == "root":
            out.append(value)
        elif key in KEYS:
            out += [f"--{key}", value]
        else:
            raise ConfigError(key, f"is not a setting of report; allowed: {', '.join(KEYS)} (key=value)")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dhp_torch.report",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "The paper's Tables 1-3 and figures from a run or a Hydra multirun directory.\n\n"
            "Settings as key=value: root=ROOT (required), out=DIR, rows=…, paper=…, figures=false (the\n"
            "tables alone, much faster on a large sweep) (or ROOT --out …).\n"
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
            "  python -m dhp_torch.report root=outputs/multirun/table1/<date>_<time>\n"
            "  python -m dhp_torch.report root=outputs/multirun/train/<date>/<time> paper=none out=mine\n"
            "  python -m dhp_torch.report outputs/multirun/train/<date>/<time> --paper none --out mine\n"
            "(the last: the older ROOT --out form, still taken)\n"
            f"an experiment's sweeps are in {PATTERN}; a sweep of your own in\n"
            "outputs/multirun/<app>/<date>/<time>; the report goes into ROOT/report/ (report.md)"
        ),
    )
    parser.add_argument("root", type=Path, help=f"root=: a run or Hydra multirun directory ({PATTERN})")
    parser.add_argument("--out", type=Path, default=None, help="out=: output folder (default: ROOT/report)")
    parser.add_argument(
        "--rows", choices=ROW_MODES, default="auto", help="rows=: by evaluation delay or ρ (default: auto)"
    )
    parser.add_argument(
        "--paper",
        choices=PAPER_CHOICES,
        default="auto",
        help="paper=: the paper's table beside ours (default auto)",
    )
    parser.add_argument(
        "--figures",
        choices=("true", "false"),
        default="true",
        help="figures=: false writes the tables and report.md without the PNG figures (default true)",
    )
    try:
        args = parser.parse_args(flags(sys.argv[1:] if argv is None else list(argv)))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        report = build_report(
            args.root, args.out, rows=args.rows, paper=args.paper, figures=args.figures == "true"
        )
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
