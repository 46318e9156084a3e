"""Where a training's time goes, and how it scales: the measurements behind the README's speed figures.

    python experiments/bench.py                                   # profile, threads, ensemble scaling
    python experiments/bench.py --baseline /path/to/old/.venv/bin/python --baseline-dir /path/to/old
    python experiments/bench.py --only profile

Sections (each prints a markdown table):

- ``profile``: one default training as the CLI runs it (Example 2, τ = 2), phase by phase: imports,
  building, identification, the iteration's steps (training states, the Newton solutions of (28),
  action fit, critic target, critic fit, V_i(x0) rollouts and change, checkpoints and logs), the
  evaluation and its files; seconds and share, per iteration where it applies.
- ``cli``: the end-to-end wall time of ``python -m dhp_torch.train plant=example2`` (median of
  ``--repeat`` runs, one after the other), and the same for a baseline checkout (``--baseline``: its
  Python, ``--baseline-dir``: its source tree) measured in the same run, with the ratio.
- ``threads``: one job with 1 and with 2 torch threads; two jobs at once with 1 thread each against
  the same two jobs one after the other with 2 threads.
- ``ensemble``: ``ensemble`` = 1, 16, 64 end to end: wall time, ratio to 1, peak memory.

Timings on a shared machine are noisy: run it alone, and compare ratios measured in one run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TRAIN = ["-m", "dhp_torch.train", "plant=example2", "trainer.progress=false"]


def _run(python: str, args: list[str], cwd: Path, env: dict | None = None) -> tuple[float, int]:
    """(wall seconds, peak resident kB) of one command, through GNU time when it is there."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [python, *args, f"hydra.run.dir={tmp}/run"]
        timer = Path("/usr/bin/time")
        report = Path(tmp) / "time.txt"
        if timer.exists():
            cmd = [str(timer), "-f", "%e %M", "-o", str(report), *cmd]
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=cwd, check=True, capture_output=True, env={**os.environ, **(env or {})})
        wall = time.perf_counter() - t0
        rss = int(report.read_text().split()[-1]) if report.exists() else -1
    return wall, rss


def _table(header: list[str], rows: list[list]) -> None:
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(str(v) for v in row) + " |")
    print()


def profile(threads: int) -> None:
    """Phase-by-phase seconds of one in-process training, by timing the functions that make the phases."""
    t0 = time.perf_counter()
    import torch
    from hydra import compose, initialize_config_dir

    from dhp_torch import train
    from dhp_torch.config import CONFIG_DIR

    imports = time.perf_counter() - t0
    import dhp_torch.algorithms.adp as adp
    import dhp_torch.callbacks as callbacks
    import dhp_torch.sampling as sampling
    import dhp_torch.trainer as trainer
    from dhp_torch.algorithms.dhp import DHP

    spent: dict[str, float] = {}
    calls: dict[str, int] = {}

    def timed(owner, name: str, label: str) -> None:
        real = getattr(owner, name)

        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return real(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t
                calls[label] = calls.get(label, 0) + 1

        setattr(owner, name, wrapper)

    phases = [
        (train, "_networks", "build: networks"),
        (trainer.ADPTrainer, "__init__", "build: trainer (fixed states)"),
        (train, "_identify", "identification"),
        (sampling.BoxStates, "sample", "iteration: training states"),
        (sampling.TrajectoryStates, "sample", "iteration: training states"),
        (adp.ADPAlgorithm, "action_solution", "iteration: Newton solutions of (28)"),
        (trainer, "fit_action", "iteration: action fit"),
        (DHP, "critic_target", "iteration: critic target (26)"),
        (trainer, "fit_critic", "iteration: critic fit"),
        (trainer.ADPTrainer, "rollout_costs", "iteration: V_i(x0) rollouts"),
        (trainer.ADPTrainer, "_change", "iteration: change criterion"),
        (callbacks.CheckpointCallback, "on_iteration_end", "iteration: checkpoint"),
        (callbacks.LogCallback, "on_iteration_end", "iteration: log"),
        (train, "evaluate_controller", "evaluation and its files"),
        (train, "_log_evaluation", "TensorBoard evaluation and HParams"),
    ]
    for owner, name, label in phases:
        timed(owner, name, label)
    torch.set_num_threads(threads)
    with (
        tempfile.TemporaryDirectory() as tmp,
        initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"),
    ):
        cfg = compose("train", [*TRAIN[2:], f"threads={threads}"])
        t0 = time.perf_counter()
        metrics = train.run(cfg, out_dir=tmp)
        total = time.perf_counter() - t0
    iterations = metrics["training"]["iterations"]
    rows = [["imports (in this process)", f"{imports:.2f}", "", ""]]
    for label in dict.fromkeys(label for _, _, label in phases):
        if label in spent:
            per = f"{1000 * spent[label] / iterations:.0f} ms" if label.startswith("iteration") else ""
            rows.append([label, f"{spent[label]:.2f}", f"{100 * spent[label] / total:.0f} %", per])
    rows.append(["other (cache, configs, writer, callbacks)", f"{total - sum(spent.values()):.2f}", "", ""])
    rows.append(["**train.run total**", f"**{total:.2f}**", "100 %", f"{iterations} iterations"])
    print(f"### Profile: Example 2, τ = 2, DHP defaults, {threads} thread(s)\n")
    _table(["phase", "seconds", "share of run", "per iteration"], rows)


def cli(repeat: int, baseline: str | None, baseline_dir: Path | None) -> None:
    rows = []
    for label, python, cwd in [("this checkout", sys.executable, REPO), ("baseline", baseline, baseline_dir)]:
        if python is None:
            continue
        walls = [_run(python, TRAIN, cwd)[0] for _ in range(repeat)]
        rows.append([label, f"{statistics.median(walls):.2f}", ", ".join(f"{w:.2f}" for w in walls)])
    if len(rows) == 2:
        rows.append(["speed-up (baseline / this)", f"{float(rows[1][1]) / float(rows[0][1]):.1f}×", ""])
    print(f"### End to end: `python -m dhp_torch.train plant=example2` (median of {repeat})\n")
    _table(["code", "wall s", "runs"], rows)


def threads_section() -> None:
    one = _run(sys.executable, [*TRAIN, "threads=1"], REPO)[0]
    two = _run(sys.executable, [*TRAIN, "threads=2"], REPO)[0]
    t0 = time.perf_counter()
    procs = []
    with tempfile.TemporaryDirectory() as tmp:
        for j in range(2):
            cmd = [sys.executable, *TRAIN, "threads=1", f"seed={j}", f"hydra.run.dir={tmp}/{j}"]
            procs.append(
                subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            )
        for p in procs:
            p.wait()
    parallel = time.perf_counter() - t0
    sequential = sum(_run(sys.executable, [*TRAIN, "threads=2", f"seed={j}"], REPO)[0] for j in range(2))
    print("### Threads (2 cores)\n")
    _table(
        ["setting", "wall s"],
        [
            ["one job, threads=1", f"{one:.2f}"],
            ["one job, threads=2", f"{two:.2f}"],
            ["two jobs at once, threads=1 each", f"{parallel:.2f}"],
            ["the same two jobs one after the other, threads=2", f"{sequential:.2f}"],
        ],
    )


def ensemble_section(sizes: list[int], threads: int) -> None:
    rows, base = [], None
    for E in sizes:
        wall, rss = _run(sys.executable, [*TRAIN, f"ensemble={E}", f"threads={threads}"], REPO)
        base = base or wall
        rows.append([E, f"{wall:.2f}", f"{wall / base:.2f}×", f"{rss / 1024:.0f} MiB" if rss > 0 else "n/a"])
    print(f"### Ensembles: `python -m dhp_torch.train plant=example2 ensemble=E threads={threads}`\n")
    _table(["E", "wall s", "ratio to E=1", "peak memory"], rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=["profile", "cli", "threads", "ensemble"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", help="the Python of a baseline checkout (with dhp_torch installed from it)")
    ap.add_argument("--baseline-dir", type=Path, help="that checkout's folder (the runs' working directory)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the profile and the ensembles")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64])
    args = ap.parse_args()
    sections = args.only or ["profile", "cli", "threads", "ensemble"]
    if "profile" in sections:
        profile(args.threads)
    if "cli" in sections:
        cli(
            args.repeat,
            args.baseline,
            args.baseline_dir or (Path(args.baseline).parents[2] if args.baseline else None),
        )
    if "threads" in sections:
        threads_section()
    if "ensemble" in sections:
        ensemble_section(args.sizes, args.threads)


if __name__ == "__main__":
    main()
