"""Copy a report folder into docs/results under one name: how the results pages are made.

    python experiments/publish.py outputs/multirun/table1/<date>/report table1

writes docs/results/table1.md (the report's report.md), table1_detail.md (its table.md), table1.csv
(its table.csv) and table1_<figure>.png (each figure), with the pages' links to each other and to the
figures renamed to match. Figures of an earlier publication under the same name are removed first, so
that a figure the report no longer draws does not linger.
"""

from __future__ import annotations

import argparse
import re
import shutil
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs" / "results"
PAGES = {"report.md": "{name}.md", "table.md": "{name}_detail.md", "table.csv": "{name}.csv"}


def published(file: str, name: str) -> str:
    """The docs/results file name of the report's ``file``."""
    return PAGES.get(file, f"{name}_{{file}}").format(name=name, file=file)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", type=Path, help="a report folder (python -m dhp_torch.report … --out)")
    parser.add_argument("name", help="the name in docs/results, e.g. table1 (letters, digits, _)")
    args = parser.parse_args()
    if not re.fullmatch(r"[A-Za-z0-9_]+", args.name):
        parser.error(f"name: {args.name!r}: letters, digits and _ only")
    if not (args.report / "report.md").is_file():
        parser.error(f"report: {args.report} has no report.md")
    files = sorted(p.name for p in args.report.iterdir() if p.suffix in (".md", ".csv", ".png"))
    for old in DOCS.glob(f"{args.name}_*.png"):
        old.unlink()
    link = re.compile(r"\[([^\]]*)\]\(([^)/]+)\)")

    def renamed(m: re.Match) -> str:
        text, file = m[1], m[2]
        if file not in files:
            return m[0]
        new = published(file, args.name)
        return f"[{new if text == file else text}]({new})"

    for file in files:
        target = DOCS / published(file, args.name)
        if file.endswith(".md"):
            text = (args.report / file).read_text()
            text = link.sub(renamed, text)
            target.write_text(text)
        else:
            shutil.copyfile(args.report / file, target)
        print(f"{file} → {target.relative_to(DOCS.parents[1])}")


if __name__ == "__main__":
    main()
