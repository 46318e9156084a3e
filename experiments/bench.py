"""Where a training's time goes, and how it scales: the measurements behind the README's speed figures.

    python experiments/bench.py                                   # profile, threads, ensemble scaling
    python experiments/bench.py --baseline /path/to/old/.venv/bin/python --baseline-dir /path/to/old
    python experiments/bench.py --only profile analyze export --threads 1

Sections (each prints a markdown table):

- ``profile``: one default training as the CLI runs it (Example 2, τ = 2), phase by phase, one seed
  beside a 16-seed ensemble (``--profile-ensemble``): imports, building, identification, the
  iteration's steps (training states, the Newton solutions of (28), action fit, critic target, critic
  fit, change, V_i(x0) rollouts, verification, checkpoints and logs), the evaluation and its files;
  seconds, share, per iteration where it applies, and the ensemble's ratio to one seed.
- ``analyze``: ``analyze`` of a default Example 1 training at its defaults, step by step.
- ``export``: three ONNX and three TorchScript exports of one run in one process (the first pays the
  exporter's start-up).
- ``cli``: the end-to-end wall time of ``python -m dhp_torch.train plant=example2`` (median of
  ``--repeat`` runs, one after the other), and the same for a baseline checkout (``--baseline``: its
  Python, ``--baseline-dir``: its source tree) measured in the same run, with the ratio.
- ``startup``: each app's start, median of ``--repeat`` fresh processes: the wall time of importing
  ``dhp_torch.<app>``, of ``python -m dhp_torch.<app> --help`` and of a tiny training (Example 1, the
  sweeps' test budget); beside a baseline checkout (``--baseline``, ``--baseline-dir``) in the same run.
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
GAUSS_NEWTON = "of which: Gauss–Newton matrices JᵀΩJ (identification and fits)"
"""A part of the phases above, not beside them: the batched products of every Levenberg–Marquardt step.
Their arithmetic fixes the fitted weights to the last digit, so an ensemble cannot skip or reorder it."""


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


class Stopwatch:
    """Seconds and calls per label of the functions it wraps (a nested call of the same label, such as
    the mixed states' box and trajectory parts, counts once)."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._depth: dict[str, int] = {}
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, owner, name: str, label: str) -> None:
        real = getattr(owner, name)

        def wrapper(*a, **k):
            depth = self._depth.get(label, 0)
            self._depth[label] = depth + 1
            t = time.perf_counter()
            try:
                return real(*a, **k)
            finally:
                self._depth[label] = depth
                if depth == 0:
                    self.spent[label] = self.spent.get(label, 0.0) + time.perf_counter() - t
                    self.calls[label] = self.calls.get(label, 0) + 1

        self._undo.append((owner, name, real))
        setattr(owner, name, wrapper)

    def restore(self) -> None:
        for owner, name, real in reversed(self._undo):
            setattr(owner, name, real)
        self._undo.clear()


def _training_phases() -> list[tuple[object, str, str]]:
    import dhp_torch.algorithms.adp as adp
    import dhp_torch.api as api
    import dhp_torch.dynamics.sampling as sampling
    import dhp_torch.models.lm as lm
    import dhp_torch.pipeline.train as pipeline_train
    import dhp_torch.training.callbacks as callbacks
    import dhp_torch.training.change as change
    import dhp_torch.training.fit_step as fit_step
    import dhp_torch.training.trainer as trainer
    from dhp_torch.algorithms.dhp import DHP

    return [
        (api.ADPAgent, "from_config", "build: settings, networks, trainer"),
        (pipeline_train, "identify", "identification"),
        (sampling.BoxStates, "sample", "iteration: training states"),
        (sampling.TrajectoryStates, "sample", "iteration: training states"),
        (sampling.MixedStates, "sample", "iteration: training states"),
        (adp.ADPAlgorithm, "action_solution", "iteration: Newton solutions of (28)"),
        (fit_step, "fit_action", "iteration: action fit"),
        (DHP, "critic_target", "iteration: critic target (26)"),
        (fit_step, "fit_critic", "iteration: critic fit"),
        (change.CriticChange, "__call__", "iteration: change criterion"),
        (trainer.ADPTrainer, "rollout_costs", "iteration: V_i(x0) rollouts"),
        (trainer.ADPTrainer, "_verify", "iteration: verification"),
        (callbacks.CheckpointCallback, "on_iteration_end", "iteration: checkpoint"),
        (callbacks.LogCallback, "on_iteration_end", "iteration: log"),
        (callbacks.TensorBoardCallback, "on_iteration_end", "iteration: TensorBoard"),
        (api, "evaluate_trained", "evaluation and its files"),
        (lm, "_normal_matrix", GAUSS_NEWTON),
    ]


def _profile_one(overrides: list[str], threads: int) -> tuple[dict[str, float], float, int]:
    """(seconds per phase, train.run's total, iterations of the longest member) of one training."""
    import torch
    from hydra import compose, initialize_config_dir

    from dhp_torch import train
    from dhp_torch.config import CONFIG_DIR

    watch = Stopwatch()
    phases = _training_phases()
    for owner, name, label in phases:
        watch.wrap(owner, name, label)
    torch.set_num_threads(threads)
    try:
        with (
            tempfile.TemporaryDirectory() as tmp,
            initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"),
        ):
            cfg = compose("train", [*TRAIN[2:], *overrides, f"threads={threads}"])
            t0 = time.perf_counter()
            metrics = train.run(cfg, out_dir=tmp)
            total = time.perf_counter() - t0
    finally:
        watch.restore()
    return watch.spent, total, metrics["training"]["iterations"]


def profile(threads: int, ensemble: int = 16) -> None:
    """Phase-by-phase seconds of one in-process training, one seed and an ``ensemble`` side by side."""
    t0 = time.perf_counter()
    import torch  # noqa: F401
    from hydra import compose, initialize_config_dir  # noqa: F401

    from dhp_torch import train  # noqa: F401

    imports = time.perf_counter() - t0
    runs = {1: _profile_one([], threads), ensemble: _profile_one([f"ensemble={ensemble}"], threads)}
    labels = list(dict.fromkeys(label for _, _, label in _training_phases()))
    header = ["phase"]
    for E, (_, _, iterations) in runs.items():
        header += [f"E={E} s", f"E={E} share", f"E={E} per iteration ({iterations})"]
    header.append(f"ratio E={ensemble} / E=1")
    rows = [["imports (in this process)", f"{imports:.2f}", "", "", "", "", "", ""]]
    for label in labels:
        if not any(label in spent for spent, _, _ in runs.values()):
            continue
        row = [label]
        for spent, total, iterations in runs.values():
            sec = spent.get(label, 0.0)
            per = f"{1000 * sec / iterations:.0f} ms" if label.startswith("iteration") else ""
            row += [f"{sec:.2f}", f"{100 * sec / total:.0f} %", per]
        one, many = runs[1][0].get(label, 0.0), runs[ensemble][0].get(label, 0.0)
        row.append(f"{many / one:.1f}×" if one > 0 else "")
        rows.append(row)
    row = ["other (configs, cache, writer, records)"]
    for spent, total, _ in runs.values():
        row += [f"{total - sum(s for k, s in spent.items() if k != GAUSS_NEWTON):.2f}", "", ""]
    rows.append([*row, ""])
    row = ["**train.run total**"]
    for _, total, iterations in runs.values():
        row += [f"**{total:.2f}**", "100 %", f"{iterations} iterations"]
    rows.append([*row, f"**{runs[ensemble][1] / runs[1][1]:.2f}×**"])
    print(f"### Profile: Example 2, τ = 2, DHP defaults, {threads} thread(s), E = 1 beside E = {ensemble}\n")
    _table(header, rows)
    floor = runs[ensemble][0].get(GAUSS_NEWTON, 0.0) / runs[1][1]
    print(
        f"\nFloor at the same numbers: the E = {ensemble} Gauss–Newton matrices alone take {floor:.2f}× "
        f"one seed's whole training (every other phase free, the ratio could not fall below it)."
    )
    gram_throughput(ensemble, threads)


def gram_throughput(ensemble: int, threads: int, N: int = 2000, P: int = 128, repeat: int = 20) -> None:
    """Seconds of one batched Gram product GᵀG, G ``(E, N, P)`` (the shape of the identification's
    √ω·g on Example 2), for one member and for ``ensemble`` members: whether batching amortises it."""
    import torch

    torch.set_num_threads(threads)
    times = {}
    for E in (1, ensemble):
        G = torch.randn(E, N, P, dtype=torch.float64)
        t = time.perf_counter()
        for _ in range(repeat):
            G.transpose(1, 2) @ G
        times[E] = (time.perf_counter() - t) / repeat
    rates = {E: E * 2 * N * P * P / t / 1e9 for E, t in times.items()}
    print(
        f"GᵀG of ({N}, {P}) per member: E = 1 {1e3 * times[1]:.1f} ms ({rates[1]:.1f} GFLOP/s), "
        f"E = {ensemble} {1e3 * times[ensemble]:.1f} ms ({rates[ensemble]:.1f} GFLOP/s): "
        f"{times[ensemble] / times[1]:.1f}× for {ensemble}× the members."
    )


def _trained_run(root: Path, plant: str, threads: int) -> Path:
    """A default training of ``plant`` saved as a run folder under ``root`` (in this process)."""
    import torch
    from hydra import compose, initialize_config_dir

    from dhp_torch import train
    from dhp_torch.config import CONFIG_DIR

    torch.set_num_threads(threads)
    run = root / plant
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        train.run(
            compose("train", [f"plant={plant}", "trainer.progress=false", f"threads={threads}"]), out_dir=run
        )
    return run


def analyze_section(threads: int) -> None:
    """``analyze`` of a default Example 1 training at its defaults, step by step (in this process)."""
    import dhp_torch.analysis.bound as bound
    import dhp_torch.analysis.stage as analysis
    from dhp_torch.analysis.closed_loop import AnalysisSettings
    from dhp_torch.api import load

    with tempfile.TemporaryDirectory() as tmp:
        run = _trained_run(Path(tmp), "example1", threads)
        watch = Stopwatch()
        steps = [
            (analysis, "robustness", "robustness (every scenario)"),
            (analysis, "_comparators", "of it: the comparators' designs (LQR, guaranteed cost)"),
            (analysis, "GuaranteedCost", "of those: the guaranteed-cost LMI designs"),
            (bound, "clairvoyant_bound", "the clairvoyant bound J* (φ and every history)"),
            (analysis, "clairvoyant_bounds", "the clairvoyant bound J* (φ and every history)"),
            (analysis, "write_analysis", "analysis.json, .png, .md"),
        ]
        for owner, name, label in steps:
            if hasattr(owner, name):  # the bounds of every history at once, or (before) one by one
                watch.wrap(owner, name, label)
        try:
            t0 = time.perf_counter()
            agent = load(run)
            loaded = time.perf_counter() - t0
            t0 = time.perf_counter()
            analysis.analyze(agent, AnalysisSettings(), out_dir=run)
            total = time.perf_counter() - t0
        finally:
            watch.restore()
    rows = [["load the run", f"{loaded:.2f}", ""]]
    for label in dict.fromkeys(label for _, _, label in steps):
        sec = watch.spent.get(label, 0.0)
        rows.append([label, f"{sec:.2f}", f"{100 * sec / total:.0f} %"])
    rows.append(["**analyze total**", f"**{total:.2f}**", "100 %"])
    print(f"### analyze: Example 1, defaults, {threads} thread(s)\n")
    _table(["step", "seconds", "share"], rows)


def export_section(threads: int, repeat: int = 3) -> None:
    """``export`` of a default Example 2 training, each format ``repeat`` times in one process."""
    from hydra import compose, initialize_config_dir

    from dhp_torch import export
    from dhp_torch.config import CONFIG_DIR

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        run = _trained_run(Path(tmp), "example2", threads)
        for fmt, suffix in (("onnx", "onnx"), ("torchscript", "pt")):
            walls = []
            for j in range(repeat):
                with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
                    cfg = compose("export", [f"run={run}", f"out={tmp}/policy{j}.{suffix}", f"format={fmt}"])
                t0 = time.perf_counter()
                export.run(cfg)
                walls.append(time.perf_counter() - t0)
            rows.append([fmt, f"{walls[0]:.2f}", ", ".join(f"{w:.2f}" for w in walls[1:])])
    print(f"### export: Example 2, {repeat} exports per format in one process\n")
    _table(["format", "first s", "then s"], rows)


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


APPS = ("train", "evaluate", "analyze", "export", "report")
TINY_TRAIN = ["-m", "dhp_torch.train", "model.samples=300", "model.iterations=2", "trainer.i_max=2"]
TINY_TRAIN += [
    "trainer.states=32",
    "trainer.fit_iterations=3",
    "trainer.eval_states=8",
    "logger.enabled=false",
]
IMPORT = "import time; t = time.perf_counter(); import dhp_torch.{}; print(time.perf_counter() - t)"


def _median_wall(python: str, args: list[str], cwd: Path, repeat: int, inner: bool = False) -> float:
    """The median over ``repeat`` fresh processes of their wall time (``inner``: the time they print);
    PYTHONPATH is ``cwd``, so that the checkout's own package is imported."""
    walls = []
    for _ in range(repeat):
        env = {**os.environ, "PYTHONPATH": str(cwd)}
        t0 = time.perf_counter()
        out = subprocess.run([python, *args], cwd=cwd, check=True, capture_output=True, text=True, env=env)
        walls.append(float(out.stdout.split()[-1]) if inner else time.perf_counter() - t0)
    return statistics.median(walls)


def startup(repeat: int, baseline: str | None, baseline_dir: Path | None) -> None:
    checkouts = [("this checkout", sys.executable, REPO), ("baseline", baseline, baseline_dir)]
    checkouts = [c for c in checkouts if c[1] is not None]
    rows = []
    for app in APPS:
        imports = [
            _median_wall(py, ["-c", IMPORT.format(app)], cwd, repeat, True) for _, py, cwd in checkouts
        ]
        rows.append([f"`import dhp_torch.{app}`", *(f"{w:.2f}" for w in imports)])
        module = "dhp_torch.report" if app == "report" else f"dhp_torch.{app}"
        helps = [_median_wall(py, ["-m", module, "--help"], cwd, repeat) for _, py, cwd in checkouts]
        rows.append([f"`python -m {module} --help`", *(f"{w:.2f}" for w in helps)])
    with tempfile.TemporaryDirectory() as tmp:
        tiny = [*TINY_TRAIN, f"hydra.run.dir={tmp}/run"]
        rows.append(
            ["a tiny training", *(f"{_median_wall(py, tiny, cwd, repeat):.2f}" for _, py, cwd in checkouts)]
        )
    print(f"### Start-up: wall seconds, median of {repeat} fresh processes each\n")
    _table(["what", *(label for label, _, _ in checkouts)], rows)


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
    ap.add_argument(
        "--only",
        nargs="+",
        choices=["profile", "analyze", "export", "cli", "startup", "threads", "ensemble"],
    )
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", help="the Python of a baseline checkout (with dhp_torch installed from it)")
    ap.add_argument("--baseline-dir", type=Path, help="that checkout's folder (the runs' working directory)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the profile and the ensembles")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64])
    ap.add_argument("--profile-ensemble", type=int, default=16, help="the ensemble profiled beside one seed")
    args = ap.parse_args()
    sections = args.only or ["profile", "analyze", "export", "cli", "startup", "threads", "ensemble"]
    if "profile" in sections:
        profile(args.threads, args.profile_ensemble)
    if "analyze" in sections:
        analyze_section(args.threads)
    if "export" in sections:
        export_section(args.threads)
    if "cli" in sections:
        cli(
            args.repeat,
            args.baseline,
            args.baseline_dir or (Path(args.baseline).parents[2] if args.baseline else None),
        )
    if "startup" in sections:
        startup(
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
