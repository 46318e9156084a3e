"""docs/config.md, generated from :mod:`dhp_torch.config.schema` (``--help`` lists the same meanings).

``python -m dhp_torch.config.reference`` writes docs/config.md; ``--check`` exits with status 1 when
the page on disk is not what the schema generates (``tests/test_config_schema.py`` checks it too).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dhp_torch.config import schema
from dhp_torch.config.location import CONFIG_DIR

PAGE = CONFIG_DIR.parent / "docs" / "config.md"
"""The generated reference page."""

INTRO = """\
# Configuration reference

Every key of the `train` config with the default options (`plant=example1`, `delay=constant`,
`algo=dhp`) by its full dotted path, with its default and its meaning. Set one on the command line as
`key=value` (`trainer.i_max=20`), in the Python API as a keyword (`DHP(plant, delay, i_max=20)`), or in
an `experiment=` preset. Keys marked *research* are research and solver settings
([research/](research/README.md)): the shipped YAML leaves them out, so that `--cfg job` lists only
what a user tunes, and the code's defaults (the values below) apply. They are set as any key
(`algo.phase=3`: the train app passes it to Hydra as `++algo.phase=3`, which adds it). Another option
of a group (`plant=reactor`, `algo=hdp`) has its own keys: `python -m dhp_torch.train plant=reactor
--cfg job` prints them, and the file `configs/<group>/<option>.yaml` says what each means. Recipes:
[howto.md](howto.md).

This page is generated from `dhp_torch/config/schema.py` by `python -m dhp_torch.config.reference`;
do not edit it by hand.
"""


def _value(default: Any) -> str:
    """A default as JSON writes it (``null``, ``true``, ``"cpu"``, ``[[1.0, 0.0], …]``)."""
    return json.dumps(default, ensure_ascii=False)


def config_page() -> str:
    """The text of docs/config.md: one table per group, every leaf key by its full dotted path."""
    groups = schema.groups()
    by_group: dict[str, list[schema.Key]] = {}
    for k in schema.leaves():
        by_group.setdefault(k.path.rpartition(".")[0], []).append(k)
    order = [name for name in [*groups, ""] if name in by_group]  # each group before its subgroups
    out = [INTRO, "## Contents", ""]
    for name in order:
        title = f"`{name}`" if name else "Top-level keys"
        anchor = name.replace(".", "") if name else "top-level-keys"
        out.append(f"- [{title}](#{anchor}): {groups.get(name, 'seed, ensemble, threads, device, …')}")
    out.append("")
    for name in order:
        title = f"`{name}`" if name else "Top-level keys"
        meaning = f"{groups[name][0].upper()}{groups[name][1:]}." if name else "The keys outside the groups."
        out += [f"## {title}", "", meaning, "", "| key | default | meaning |", "|---|---|---|"]
        for k in by_group[name]:
            meaning = k.meaning.replace("|", "\\|") + (" *(research)*" if k.research else "")
            out.append(f"| `{k.path}` | `{_value(k.default)}` | {meaning} |")
        out.append("")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    """Write docs/config.md, or with ``--check`` say whether it is current (status 1 if not)."""
    parser = argparse.ArgumentParser(prog="python -m dhp_torch.config.reference", description=__doc__)
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/config.md is not current")
    parser.add_argument("--out", type=Path, default=PAGE, help="the page to write (default: docs/config.md)")
    args = parser.parse_args(argv)
    text = config_page()
    if args.check:
        current = args.out.is_file() and args.out.read_text(encoding="utf-8") == text
        if not current:
            print(f"{args.out} is not current: run python -m dhp_torch.config.reference", file=sys.stderr)
        return 0 if current else 1
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} ({len(list(schema.leaves()))} keys)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
