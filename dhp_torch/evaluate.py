"""Closed-loop evaluation of a controller, or of a trained run directory, on the true plant.

``python -m dhp_torch.evaluate plant=example2 controller=lqr delay=constant delay.tau=2`` prints a
one-line summary (also to the job's log) and writes ``metrics.json``, ``trajectory.csv``,
``states.png`` and, where τ(k) varies, ``delay.png`` into its Hydra run directory.

``python -m dhp_torch.evaluate run=<dir> [delay=…] [plant.x0=…]`` evaluates a trained run from its folder
alone (:func:`evaluate_run`): its plant, delays and networks are read back with :func:`dhp_torch.api.load`,
which checks the folder as data; the files go into this app's own run directory, never into ``<dir>``.
The app is the edge over two stages: :mod:`dhp_torch.pipeline.evaluate` (the closed loop, its metrics) and
:mod:`dhp_torch.pipeline.save` (the files).
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from dhp_torch.algorithms.base import Controller, as_controller, build_controller
from dhp_torch.api import load
from dhp_torch.config import CONFIG_DIR, ConfigError, boolean, exit_on_config_error, exit_on_hydra_error
from dhp_torch.core.labels import run_label
from dhp_torch.core.provenance import stamp
from dhp_torch.core.runtime import configure
from dhp_torch.core.verdict import training_status
from dhp_torch.dynamics.delays import DelaySchedule, build_delay
from dhp_torch.dynamics.state import check_window
from dhp_torch.pipeline.evaluate import (  # noqa: F401  (re-exported: they had their home here)
    SUMMARY_KEYS,
    ensemble_metrics,
    evaluation,
    setting,
)
from dhp_torch.pipeline.save import write_evaluation, write_trajectory  # noqa: F401  (re-exported)
from dhp_torch.plants import Plant, build_plant
from dhp_torch.runs.resume import RUN_CONFIG, unfinished_note

log = logging.getLogger(__name__)


def evaluate_controller(
    plant: Plant,
    controller: Controller,
    delay: DelaySchedule,
    out_dir: str | Path,
    prefix: str = "",
    seeds: list[int] | None = None,
    figures: bool = True,
) -> dict:
    """Simulate one closed loop from the plant's φ over its horizon and write its artifacts.

    Writes ``{prefix}metrics.json``, ``{prefix}trajectory.csv`` (k, tau, x_1…x_n, u_1…u_m),
    ``{prefix}states.png`` (x and u over k) and, only where τ(k) takes more than one value over the
    horizon, ``{prefix}delay.png`` into ``out_dir`` (a constant τ is in metrics.json and the CSV);
    returns the metrics. An ensemble controller (``controller.members`` > 1) is simulated member by
    member in one batch: the files show member 0, the metrics every member (:func:`ensemble_metrics`).
    ``figures=False``: no PNG (``eval.figures=false`` of the train app).
    """
    controller = as_controller(controller, plant.m)
    metrics, traj = evaluation(plant, controller, delay, seeds)
    write_evaluation(out_dir, plant, controller.name, delay, traj, metrics, prefix, seeds, figures)
    return metrics


def summary_line(m: dict, out_dir: str | Path | None = None, uncertainty: str | None = None) -> str:
    """One line: plant | controller | delays | t_s e_ss J | training status | run directory.

    E.g. ``example1 | dhp | train tau=2 → eval tau=2 | t_s=15 e_ss=0.0000% J=9.0123 |
    converged after 8 iterations | outputs/train/…`` (one line). The training part is there for a trained
    controller (``m["training"]``), the directory when ``out_dir`` is given. The controller is named
    with its critic view and ``uncertainty`` mode (:func:`dhp_torch.core.labels.run_label`: ``dhp/window``).
    """
    ts = "n/a" if m["settling_time"] is None else f"{m['settling_time']:g}"
    ess = "n/a" if m["steady_state_error_pct"] is None else f"{m['steady_state_error_pct']:.4f}%"
    J = "n/a" if m["cost"] is None else f"{m['cost']:.4f}"
    delays = f"train {m['train_delay']} → eval {m['delay']}" if m.get("train_delay") else f"eval {m['delay']}"
    result = f"t_s={ts} e_ss={ess} J={J}" + (" diverged" if m["diverged"] else "")
    parts = [m["plant"], run_label(m, uncertainty), delays, result]
    if m.get("training"):
        parts.append(training_status(m["training"], m))
    if out_dir is not None:
        parts.append(_shown_path(out_dir))
    return " | ".join(parts)


def _shown_path(path: str | Path) -> str:
    """``path`` relative to the working directory when inside it (as the user typed it), else absolute."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


RUN_KEYS = ("run", "delay", "plant", "threads", "device", "hydra", "unverified")
"""What ``run=<dir>`` takes from the command line: the evaluation delay, plant settings, where to compute."""


def run(cfg: DictConfig, out_dir: str | Path | None = None, overrides: list[str] | None = None) -> dict:
    """Build plant, delay and controller from ``cfg``, evaluate, return the metrics dict.

    With ``run=<dir>``, :func:`evaluate_run` of the command line's ``overrides`` (default Hydra's).
    """
    configure(cfg.get("threads"), cfg.get("device", "cpu"))
    if cfg.get("run") is not None:
        return evaluate_run(cfg, output_dir(out_dir), command_line_keys(overrides))
    plant = build_plant(cfg.plant)
    delay = build_delay(cfg.delay, dt=plant.dt, n=plant.n)
    controller = build_controller(cfg.controller, plant, delay)
    plant.initial_history(max(delay.bound, controller.history_len))  # φ long enough, before simulating
    if (run_dir := cfg.controller.get("run_dir")) and (note := unfinished_note(run_dir)):
        print(note, file=sys.stderr)  # controller=trained of a training that never finished
    out_dir = output_dir(out_dir)
    return stamp(evaluate_controller(plant, controller, delay, out_dir), out_dir / "metrics.json")


def command_line_keys(overrides: list[str] | None = None) -> list[str]:
    """The keys the command line set (``plant.x0=[1,2]`` → ``plant.x0``), from Hydra's task overrides."""
    if overrides is None:
        overrides = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
    return [o.lstrip("+~").partition("=")[0] for o in overrides]


def evaluate_run(cfg: DictConfig, out_dir: Path, keys: list[str]) -> dict:
    """``run=<dir>``: the run's controller on its own plant, from its folder alone; the metrics dict.

    The plant, the delays and the networks are those the folder records (read and checked by
    :func:`~dhp_torch.api.load`). Of the command line, ``delay``/``delay.*`` set the evaluation delay
    (default: the run's evaluation delay) and ``plant.<key>`` changes one setting of the recorded plant
    (``plant.x0``, ``plant.history``, ``plant.horizon``; for a run from recorded data
    ``plant=from_data plant.simulator=<name>`` evaluates on a plant of equations instead of the model).
    Anything else (another plant, ``controller=…``) is a :class:`ConfigError`. Writes metrics.json,
    trajectory.csv and states.png into ``out_dir``, never into the run folder.
    """
    for key in keys:
        group = key.partition(".")[0].partition("@")[0]
        if group == "controller":
            raise ConfigError(
                key, "run=<dir> evaluates that run's action network; controller=… is for the others"
            )
        if group not in RUN_KEYS:
            raise ConfigError(key, f"is not a setting of run=<dir>, which takes {', '.join(RUN_KEYS)}")
    run_dir = Path(str(cfg.run))
    if run_dir.resolve() == out_dir.resolve():
        raise ConfigError(
            "hydra.run.dir", f"is the run folder {run_dir}: evaluate writes into a folder of its own"
        )
    agent = _loaded(run_dir)
    recorded = OmegaConf.create(OmegaConf.to_container(agent.cfg.plant))
    if "plant" in keys and cfg.plant.get("name") != recorded.get("name"):
        problem = (
            f"{run_dir} was trained on plant {recorded.get('name')!r}: leave plant= out, or set plant.<key>"
        )
        raise ConfigError("plant", problem)
    changed = [key for key in keys if key.startswith("plant.")]
    for key in changed:
        OmegaConf.update(
            recorded, key.partition(".")[2], OmegaConf.select(cfg, key), merge=False, force_add=True
        )
    if changed:  # the recorded plant with the command line's settings; the rest of the folder as recorded
        agent = _loaded(run_dir, build_plant(recorded))
    delay = None
    if any(key.partition(".")[0] == "delay" for key in keys):
        delay = build_delay(cfg.delay, dt=agent.plant.dt, n=agent.plant.n)
        check_window(agent.view, delay, "delay")
    unverified = boolean(cfg.get("unverified", False), "unverified")
    metrics, _ = agent.evaluate(delay, out_dir=out_dir, unverified=unverified)
    return stamp(metrics, out_dir / "metrics.json")


def planned(cfg: DictConfig) -> str | None:
    """The planning mode of the run ``run=<dir>`` evaluates, as its run_config.json records it (the mode
    it ran, also one its training sized from the data), for the summary line; ``None`` without one."""
    run_dir = cfg.get("run")
    try:
        recorded = json.loads((Path(str(run_dir)) / RUN_CONFIG).read_text()) if run_dir else None
    except (OSError, ValueError):
        return None
    algo = recorded.get("algo") if isinstance(recorded, dict) else None
    return algo.get("uncertainty") if isinstance(algo, dict) else None


def _loaded(run_dir: Path, plant: Plant | None = None):
    """:func:`~dhp_torch.api.load` of ``run_dir``, its errors naming the key ``run``."""
    try:
        return load(run_dir, plant)
    except ConfigError as exc:
        if exc.key != "path":
            raise
        raise ConfigError("run", str(exc).split(": ", 1)[1]) from None


def output_dir(out_dir: str | Path | None) -> Path:
    """``out_dir`` if given (tests, scripts), else the Hydra job's output directory (never the cwd)."""
    if out_dir is not None:
        return Path(out_dir)
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


@exit_on_hydra_error
@hydra.main(config_path=str(CONFIG_DIR), config_name="evaluate", version_base="1.3")
@exit_on_config_error
def main(cfg: DictConfig) -> float | None:
    metrics = run(cfg)
    line = summary_line(metrics, output_dir(None), uncertainty=planned(cfg))
    log.info(line)  # into the job's evaluate.log
    print(line)
    return metrics["cost"]


if __name__ == "__main__":
    main()
