"""algo.uncertainty=none|expected|worst_case|ensemble beside the LQR and the LMI controller; constant F.

Reads a sweep of ``experiment=uncertainty1`` (Example 1) or ``uncertainty2`` (Example 2): one trained
ensemble per mode (every job of a mode holds the same networks, from the train cache). Prints one table
of J (median over the seeds, min–max) per evaluation delay under the plant's own F(k), and a row per
constant F = +1, F = −1 held over the horizon at τ = 2, and the worse of the two, beside the
exact-delay LQR and the LMI guaranteed-cost controller; then the training time of each mode.

    python -m dhp_torch.train -m experiment=uncertainty1 hydra.sweep.dir=outputs/multirun/uncertainty1/run1
    python experiments/uncertainty.py outputs/multirun/uncertainty1/run1
    python experiments/uncertainty.py --time plant=example1 algo=dhp_window algo.window=5

``--time OVERRIDES…``: the training time of ``expected`` (``algo.draws``, default 8) and ``ensemble``
(``algo.models``, default 5) against ``none``: trainings of a fixed 10 iterations (``trainer.eps=0``),
5 seeds, one thread, interleaved none/expected/ensemble ``--repeat`` times; prints each run's seconds
(the ADP loop, and the model identification beside it) and the ratios of the medians.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from dhp_torch.algorithms.base import build_controller
from dhp_torch.config import CONFIG_DIR, ConfigError
from dhp_torch.dynamics.delays import build_delay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import build_plant
from dhp_torch.runs.checkpoint import trained_controller

MODES = ("none", "expected", "worst_case", "ensemble")
EVAL_DELAYS = {
    "example1": ("tau1", "tau2", "tau3", "tau4", "rand1_5"),
    "example2": ("tau1", "tau2", "tau3", "tau4", "rand4_8"),
}


def costs(plant, controller, delay) -> list[float]:
    """J of every member of ``controller`` from the plant's φ over its horizon."""
    members = getattr(controller, "members", 1)
    L = max(delay.bound, controller.history_len) + 1
    traj = simulate(plant, controller, delay, phi=plant.initial_history(L - 1).expand(members, L, plant.n))
    values = [traj.metrics(plant, j)["cost"] for j in range(members)]
    return [math.inf if v is None else float(v) for v in values]  # None: the member diverged


def cell(values: list[float] | None) -> str:
    if values is None:
        return "infeasible"
    med = statistics.median(values)
    diverged = sum(math.isinf(v) for v in values)
    note = f", {diverged} diverged" if diverged else ""
    if len(values) == 1:
        return f"{med:.4g}{note}"
    return f"{med:.4g} ({min(values):.4g}–{max(values):.4g}{note})"


def timing(overrides: list[str], repeat: int) -> None:
    """Seconds of the ADP loop and of the identification (training.json) per mode, interleaved; ratios."""
    fixed = ["ensemble=5", "threads=1", "trainer.i_max=10", "trainer.eps=0", "trainer.progress=false"]
    seconds: dict[str, list[float]] = {"none": [], "expected": [], "ensemble": []}
    identification: dict[str, list[float]] = {mode: [] for mode in seconds}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeat):
            for mode in seconds:
                run = Path(tmp) / f"{mode}{r}"
                cmd = [sys.executable, "-m", "dhp_torch.train", *fixed, *overrides]
                cmd += [f"algo.uncertainty={mode}", f"hydra.run.dir={run}"]
                subprocess.run(cmd, check=True, capture_output=True)
                t = json.loads((run / "metrics.json").read_text())["training"]
                ident = json.loads((run / "training.json").read_text())["identification"]
                ident = ident[0] if isinstance(ident, list) else ident
                seconds[mode].append(t["seconds"])
                identification[mode].append(ident["seconds"])
                took = f"{t['seconds']:.2f} s, identification {ident['seconds']:.2f} s"
                print(f"{mode} run {r}: {took}", flush=True)
    for mode in ("expected", "ensemble"):
        ratio = statistics.median(seconds[mode]) / statistics.median(seconds["none"])
        both = [a + b for a, b in zip(seconds[mode], identification[mode], strict=True)]
        base = [a + b for a, b in zip(seconds["none"], identification["none"], strict=True)]
        total = statistics.median(both) / statistics.median(base)
        print(f"{mode} / none (medians of {repeat}): ADP loop {ratio:.2f}, with identification {total:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, nargs="?", help="a sweep folder of experiment=uncertainty1|2")
    parser.add_argument("--time", nargs="*", metavar="OVERRIDE", help="measure training time instead")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    if args.time is not None:
        return timing(args.time, args.repeat)
    if args.sweep is None:
        parser.error("give a sweep folder, or --time")
    runs = {}
    for metrics_file in sorted(args.sweep.glob("*/metrics.json")):
        mode = metrics_file.parent.name.split("algo.uncertainty=")[1].split(",")[0]
        runs.setdefault(mode, metrics_file.parent)
    first = json.loads(next(iter(runs.values())).joinpath("metrics.json").read_text())
    plant_name = first["plant"]
    torch.set_num_threads(1)
    with initialize_config_dir(str(CONFIG_DIR), version_base=None):

        def load(delay_name: str, extra=()):
            cfg = compose("evaluate", overrides=[f"plant={plant_name}", f"delay={delay_name}", *extra])
            plant = build_plant(cfg.plant)
            return cfg, plant, build_delay(cfg.delay, dt=plant.dt, n=plant.n)

        rows: dict[str, dict[str, list[float] | None]] = {}
        infeasible: dict[str, str] = {}
        settings = [(d, d, ()) for d in EVAL_DELAYS[plant_name]] + [
            ("F=+1 held, tau2", "tau2", ("plant.uncertainty.kind=constant", "plant.uncertainty.value=1.0")),
            ("F=-1 held, tau2", "tau2", ("plant.uncertainty.kind=constant", "plant.uncertainty.value=-1.0")),
        ]
        for label, delay_name, extra in settings:
            _, plant, delay = load(delay_name, extra)
            row = rows.setdefault(label, {})
            for mode in MODES:
                if mode in runs:
                    row[mode] = costs(plant, trained_controller(plant, delay, str(runs[mode])), delay)
            for name in ("lqr", "guaranteed_cost"):
                ccfg = compose(
                    "evaluate",
                    overrides=[f"plant={plant_name}", f"delay={delay_name}", f"controller={name}", *extra],
                )
                try:
                    row[name] = costs(plant, build_controller(ccfg.controller, plant, delay), delay)
                except ConfigError as exc:  # the LMI is infeasible for Example 1
                    row[name] = None
                    infeasible[name] = str(exc)
        plus, minus = rows["F=+1 held, tau2"], rows["F=-1 held, tau2"]
        rows["worst constant F, tau2"] = {
            k: None if plus[k] is None else [max(a, b) for a, b in zip(plus[k], minus[k], strict=True)]
            for k in plus
        }
    columns = [m for m in MODES if m in runs] + ["lqr", "guaranteed_cost"]
    view = first["training"]["state"]
    critic = f"window critic (b = {view['b']})" if view["kind"] == "window" else "the paper's critic"
    print(f"# {plant_name}: J median over seeds (min–max), trained at tau=2, {critic}")
    print("| row | " + " | ".join(columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for label, row in rows.items():
        print(f"| {label} | " + " | ".join(cell(row[c]) for c in columns) + " |")
    for name, why in infeasible.items():
        print(f"\n{name}: {why}")
    print()
    print("| mode | training s | iterations (per seed) | s per iteration |")
    print("|---|---|---|---|")
    for mode, run in runs.items():
        t = json.loads((run / "metrics.json").read_text())["training"]
        its = [m["iterations"] for m in t["members"]]
        print(f"| {mode} | {t['seconds']:.2f} | {its} | {t['seconds'] / max(its):.3f} |")


if __name__ == "__main__":
    main()
