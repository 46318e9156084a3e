"""``python -m dhp_torch.benchmarks half=… seeds=3 out=<folder> [plants=…] [jobs=1] [algo=…] [paper=true]
[key=value …]``.

Runs every (plant, seed) cell of the chosen half with the given training settings, writes each cell
to ``<out>/<settings-hash>/<plant>/seed<k>.json`` as it finishes (a re-run skips cells done), then
prints the table and writes it to ``<out>/table.md`` (and ``<out>/<settings-hash>/table.md``). Any
other ``key=value`` is a training setting as :class:`~dhp_torch.api.DHP` takes it (``trainer.i_max=120
model.samples=20000``; values are read as YAML). ``paper=true`` also runs every cell with the same
settings under ``sizing=paper`` (the paper's Algorithm 1 as its tables run it: 40 iterations, the fixed
box ±1.5 / ±2), into its own folder, and the table gets its column. ``half=fresh`` runs the plants
drawn at random instead of the suite's, ``half=wide`` those drawn with 5 or 6 states
(:mod:`dhp_torch.benchmarks.fresh`). A bad
argument is one line naming the key, exit 2.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import yaml

from dhp_torch.benchmarks.fresh import FRESH_COUNT, WIDE_COUNT, fresh_names, wide_names
from dhp_torch.benchmarks.plants import HALVES, SUITE
from dhp_torch.benchmarks.suite import (
    benchmark,
    build_agent,
    cell_path,
    code_fingerprint,
    do_cell,
    reference_path,
    settings_hash,
)
from dhp_torch.benchmarks.table import markdown
from dhp_torch.config import ConfigError
from dhp_torch.core.artifacts import read_json, write_json, write_text
from dhp_torch.dynamics.builders import make_delay

OPTIONS = {
    "half": "all",
    "seeds": "3",
    "plants": None,
    "out": "outputs/benchmarks",
    "jobs": "1",
    "algo": None,
    "paper": "false",
}
"""The command's own keys and their defaults; every other key is a training setting."""


def parse(argv: list[str]) -> tuple[dict, dict]:
    """(options, training settings) from ``key=value`` arguments; a :class:`ConfigError` names a bad key."""
    options, settings = dict(OPTIONS), {}
    for arg in argv:
        key, eq, value = arg.partition("=")
        if not eq or not key:
            raise ConfigError(
                arg, "expected key=value (half, seeds, plants, out, jobs, algo or a training setting)"
            )
        if key in options:
            options[key] = value
        else:
            try:
                settings[key] = yaml.safe_load(value) if value else value
            except yaml.YAMLError:
                raise ConfigError(key, f"cannot read {value!r} as a value") from None
    half = options["half"]
    if half not in (*HALVES, "all", "fresh", "wide"):
        raise ConfigError("half", f"must be development, held_out, all, fresh or wide, got {half!r}")
    options["halves"] = sections(half)
    options["names"] = [n for names in options["halves"].values() for n in names]
    if options["plants"]:
        chosen = [p for p in options["plants"].split(",") if p]
        unknown = [p for p in chosen if p not in SUITE and p not in FRESH and p not in WIDE]
        if unknown:
            raise ConfigError(
                "plants",
                f"unknown {', '.join(unknown)}; the suite has {', '.join(SUITE)}, half=fresh "
                f"{FRESH[0]} … {FRESH[-1]} and half=wide {WIDE[0]} … {WIDE[-1]}",
            )
        options["names"] = [n for n in options["names"] if n in chosen]
        if not options["names"]:
            raise ConfigError("plants", f"none of {options['plants']} is in half={half}")
    if options["paper"] not in ("true", "false"):
        raise ConfigError("paper", f"must be true or false, got {options['paper']!r}")
    options["paper"] = options["paper"] == "true"
    if options["paper"] and settings.get("sizing", "paper") != "paper":
        raise ConfigError("paper", "runs the settings under sizing=paper beside them: leave sizing out")
    for key in ("seeds", "jobs"):
        try:
            options[key] = int(options[key])
        except ValueError:
            raise ConfigError(key, f"must be a whole number ≥ 1, got {options[key]!r}") from None
        if options[key] < 1:
            raise ConfigError(key, f"must be ≥ 1, got {options[key]}")
    return options, settings


FRESH = fresh_names(FRESH_COUNT)
"""``half=fresh``: the drawn plants (:mod:`dhp_torch.benchmarks.fresh`)."""
WIDE = wide_names(WIDE_COUNT)
"""``half=wide``: the plants drawn with 5 or 6 states."""


def sections(half: str) -> dict[str, tuple[str, ...]]:
    """The table's sections of ``half=…`` and their plants: ``all`` is both halves, development first
    (the drawn plants are not in it: they have a command of their own)."""
    if half == "fresh":
        return {"fresh": FRESH}
    if half == "wide":
        return {"wide": WIDE}
    return {h: names for h, names in HALVES.items() if half in (h, "all")}


def check(names: list[str], algo: str | None, settings: dict) -> None:
    """Build each plant's agent once (no training): every setting is checked before any long work."""
    for name in names:
        b = benchmark(name)
        if b.kind == "equations":  # data and env agents take the same settings; building one is enough
            build_agent(b, 0, algo, settings)
            return
    build_agent(benchmark(names[0]), 0, algo, settings)


def collect(
    out: Path, folder: str, fingerprint: str, names: list[str], seeds: int, halves_of: dict | None = None
) -> dict:
    """The table's rows by section (``halves_of``, :func:`sections`; default both halves), from the
    records on disk."""
    halves = {}
    for half, members in (HALVES if halves_of is None else halves_of).items():
        rows = []
        for name in (n for n in members if n in names):
            ref_file = reference_path(out, name, fingerprint)
            if not ref_file.is_file():
                continue
            cells = [read_json(p) for k in range(seeds) if (p := cell_path(out, folder, name, k)).is_file()]
            b = benchmark(name)
            plant, delay = b.build(), make_delay(b.delay)
            shape = f"{plant.n}, {plant.m}, {delay.label()}"
            rows.append(
                (f"{name} ({b.kind})" if b.kind != "equations" else name, shape, read_json(ref_file), cells)
            )
        halves[half] = rows
    return halves


def main(argv: list[str]) -> int:
    try:
        options, settings = parse(argv)
        runs = [settings, {**settings, "sizing": "paper"}] if options["paper"] else [settings]
        for each in runs:
            check(options["names"], options["algo"], each)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out, algo, seeds = Path(options["out"]), options["algo"], options["seeds"]
    fingerprint = code_fingerprint()
    folders = [settings_hash(algo, each, fingerprint) for each in runs]
    for folder, each in zip(folders, runs, strict=True):
        write_json(out / folder / "settings.json", {"algo": algo, "settings": each, "command": argv})
    jobs = [
        (str(out), folder, name, k, algo, each, fingerprint)
        for folder, each in zip(folders, runs, strict=True)
        for name in options["names"]
        for k in range(seeds)
    ]
    start = time.perf_counter()
    if options["jobs"] == 1:
        for job in jobs:
            _report(job, do_cell(*job), start)
    else:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with ProcessPoolExecutor(options["jobs"], mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(do_cell, *job): job for job in jobs}
            for future in as_completed(futures):
                _report(futures[future], future.result(), start)
    command = "python -m dhp_torch.benchmarks " + " ".join(argv)
    halves = [
        collect(out, folder, fingerprint, options["names"], seeds, options["halves"]) for folder in folders
    ]
    table = markdown(halves[0], seeds, command, paper=halves[1] if options["paper"] else None)
    write_text(out / folders[0] / "table.md", table + "\n")
    write_text(out / "table.md", table + "\n")
    print(table)
    return 0


def _report(job: tuple, cell: dict, start: float) -> None:
    J = "—" if cell["J"] is None else f"{cell['J']:.4f}"
    print(
        f"{job[2]} seed{job[3]}: J={J} t_s={cell['settling_time']} {cell['status']} "
        f"({cell['train_seconds']:.1f} s; {time.perf_counter() - start:.0f} s in all)",
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
