"""Closed-loop evaluation of a controller, or of a trained run directory, on the true plant.

``python -m dhp_torch.evaluate plant=example2 controller=lqr delay=constant delay.tau=2`` prints a
one-line summary and writes ``metrics.json``, ``trajectory.csv``, ``states.png`` and ``delay.png``
into its Hydra run directory.
"""

from __future__ import annotations

from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from dhp_torch.algorithms.base import Controller, build_controller
from dhp_torch.artifacts import save_figure, write_csv, write_json
from dhp_torch.config import exit_on_config_error
from dhp_torch.delays import DelaySchedule, build_delay
from dhp_torch.figures import delay_figure, state_figure
from dhp_torch.plants import Plant, build_plant
from dhp_torch.provenance import stamp
from dhp_torch.simulate import Trajectory, simulate


def evaluate_controller(
    plant: Plant,
    controller: Controller,
    delay: DelaySchedule,
    out_dir: str | Path,
    prefix: str = "",
) -> dict:
    """Simulate one closed loop from the plant's φ over its horizon and write its artifacts.

    Writes ``{prefix}metrics.json``, ``{prefix}trajectory.csv`` (k, tau, x_1…x_n, u_1…u_m),
    ``{prefix}states.png`` and ``{prefix}delay.png`` into ``out_dir``; returns the metrics.
    """
    out_dir = Path(out_dir)
    traj = simulate(plant, controller, delay)
    metrics = traj.metrics(plant)
    metrics.update(setting(plant, controller.name, delay, controller.info()))
    write_trajectory(out_dir / f"{prefix}trajectory.csv", traj)
    title = f"{plant.name}, {controller.name}, {delay.label()}"
    save_figure(state_figure(traj.x[0].numpy(), title), out_dir / f"{prefix}states.png")
    save_figure(delay_figure(traj.tau, f"τ(k): {delay.label()}"), out_dir / f"{prefix}delay.png")
    write_json(out_dir / f"{prefix}metrics.json", metrics)
    return metrics


def setting(plant: Plant, controller: str, delay: DelaySchedule, controller_info: dict | None = None) -> dict:
    """What a run was: plant, controller, evaluation delay (the keys a report groups by)."""
    return {
        "plant": plant.name,
        "controller": controller,
        "delay": delay.label(),
        "delay_bound": delay.bound,
        "controller_info": controller_info or {},
        "plant_info": plant.info(),
    }


def write_trajectory(path: Path, traj: Trajectory, member: int = 0) -> None:
    """trajectory.csv: one row per step k = 0 … N; τ and u are empty at k = N."""
    x = traj.x[member].numpy()
    u = traj.u[member].numpy()
    N, n, m = u.shape[0], x.shape[1], u.shape[1]
    tau = np.append(traj.tau.astype(float), np.nan)
    u = np.vstack((u, np.full((1, m), np.nan)))
    rows = [[k, "" if np.isnan(tau[k]) else int(tau[k]), *x[k], *u[k]] for k in range(N + 1)]
    header = ["k", "tau", *(f"x_{i + 1}" for i in range(n)), *(f"u_{j + 1}" for j in range(m))]
    write_csv(path, header, rows)


def summary_line(m: dict) -> str:
    """One line: plant | controller | delay | t_s e_ss J diverged."""
    ts = "n/a" if m["settling_time"] is None else f"{m['settling_time']:g}"
    ess = "n/a" if m["steady_state_error_pct"] is None else f"{m['steady_state_error_pct']:.4f}%"
    J = "n/a" if m["cost"] is None else f"{m['cost']:.4f}"
    return (
        f"{m['plant']} | {m['controller']} | {m['delay']} | t_s={ts} e_ss={ess} J={J} "
        f"diverged={m['diverged']}"
    )


def run(cfg: DictConfig, out_dir: str | Path | None = None) -> dict:
    """Build plant, delay and controller from ``cfg``, evaluate, return the metrics dict."""
    plant = build_plant(cfg.plant)
    delay = build_delay(cfg.delay, dt=plant.dt)
    controller = build_controller(cfg.controller, plant, delay)
    plant.initial_history(max(delay.bound, controller.history_len))  # φ long enough, before simulating
    out_dir = output_dir(out_dir)
    return stamp(evaluate_controller(plant, controller, delay, out_dir), out_dir / "metrics.json")


def output_dir(out_dir: str | Path | None) -> Path:
    """``out_dir`` if given (tests, scripts), else the Hydra job's output directory (never the cwd)."""
    if out_dir is not None:
        return Path(out_dir)
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


@hydra.main(config_path="../configs", config_name="evaluate", version_base="1.3")
@exit_on_config_error
def main(cfg: DictConfig) -> float | None:
    metrics = run(cfg)
    print(summary_line(metrics))
    return metrics["cost"]


if __name__ == "__main__":
    main()
