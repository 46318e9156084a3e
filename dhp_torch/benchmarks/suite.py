"""One cell of the suite, (plant, seed, settings): train as a new user would, evaluate on the true plant.

A cell builds the training source of its benchmark (the plant of equations itself, a recording of it
read through :class:`~dhp_torch.plants.DataPlant`, or its Gymnasium env through ``DHP.from_env``),
trains ``DHP(source, delay=τ, seed=s, **settings).learn()`` and evaluates on the true plant
(``.evaluate()``; for data and envs the true plant is the named ``plant.simulator``). The references of
a plant do not depend on the seed or the settings and are computed once per plant: the clairvoyant
bound J* (as ``analyze`` computes it, from the plant's φ), the nominal delay-augmented LQR
(``controller=lqr``) and, where the plant declares H, E and F(k) has a law, the stochastic LQR.
A cell also records the LQR of the linear model its run fitted to its own samples, on the true plant
(:func:`samples_lqr`): the one reference that knows only what the trained controller knew.

Every record is written atomically (:func:`dhp_torch.core.artifacts.write_json`) as soon as it is done, and a
record already on disk is read instead of recomputed, so a killed suite resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.stochastic_lqr import StochasticLQR
from dhp_torch.analysis.bound import clairvoyant_bound
from dhp_torch.analysis.closed_loop import AnalysisSettings
from dhp_torch.api import DHP, HDP
from dhp_torch.benchmarks.fresh import fresh_benchmark
from dhp_torch.benchmarks.plants import SUITE, Benchmark
from dhp_torch.config import CONFIG_DIR, ConfigError
from dhp_torch.core.artifacts import read_json, write_json
from dhp_torch.data import record_plant
from dhp_torch.dynamics.builders import config_file, make_delay
from dhp_torch.dynamics.operating_box import sizing_model
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import DataPlant, Plant

PACKAGE_DIR = Path(__file__).resolve().parents[1]
RECORDING = {"episodes": 500, "steps": 20, "seed": 0}
"""The recordings of the data benchmarks, as the issue's recorded-data target has them: episodes from
constant histories uniform in the plant's box (±1.5), inputs uniform in its input box (±2)
(:func:`dhp_torch.data.record_plant`); the same recording for every seed."""
ENV_STEPS = 20
"""Steps per episode of ``DHP.from_env`` (its default ``samples``, resets uniform in the plant's box)."""
LAWS = {"random": "uniform", "cos": "arcsine", "sin": "arcsine"}
"""The law of F(k) the stochastic LQR plans with; F = 0 and a constant F have none."""
PRESENTATION = ("table.py", "__main__.py")
"""Files of this folder that do not change a cell's numbers, left out of the code fingerprint."""


def code_fingerprint() -> str:
    """sha256 of the package's source and ``configs/``: a change of code or of a default is a new folder."""
    digest = hashlib.sha256()
    files = [p for p in sorted(PACKAGE_DIR.rglob("*.py")) if not _presentation(p)]
    files += sorted(Path(CONFIG_DIR).rglob("*.yaml"))
    for path in files:
        digest.update(path.name.encode() + b"\0" + hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def _presentation(path: Path) -> bool:
    return path.parent == Path(__file__).parent and path.name in PRESENTATION


def settings_hash(algo: str | None, settings: dict, fingerprint: str) -> str:
    """The folder name of one set of settings: 12 hex digits of (algo, settings, code)."""
    text = json.dumps({"algo": algo, "settings": settings, "code": fingerprint}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def agent_settings(algo: str | None, settings: dict) -> tuple[type, dict]:
    """The agent class and its keyword settings: ``algo=<name>`` becomes that ``configs/algo/`` file."""
    if algo is None:
        return DHP, dict(settings)
    cfg = config_file("algo", algo)  # ConfigError naming ``algo`` for a missing file
    target = str(cfg.get("_target_", ""))
    classes = {"dhp_torch.algorithms.dhp.DHP": DHP, "dhp_torch.algorithms.hdp.HDP": HDP}
    if target not in classes:
        raise ConfigError(
            "algo", f"{algo!r} is not a trained algorithm (DHP or HDP), its _target_ is {target!r}"
        )
    return classes[target], {"algo": OmegaConf.to_container(cfg), **settings}


def training_source(b: Benchmark, seed: int) -> tuple[Plant, dict]:
    """What a cell trains on and the plant settings it passes: the plant, a recording of it, or its env."""
    plant = b.build()
    if b.kind == "equations":
        return plant, {}
    user = {"x0": plant.x0.tolist(), "horizon": plant.horizon, "simulator": b.simulator}
    if b.kind == "data":
        r = RECORDING
        rec = record_plant(plant, make_delay(b.delay), r["episodes"], r["steps"], seed=r["seed"])
        return DataPlant(rec, name=b.name, **user), {}
    return plant, {**user, "name": b.name, "steps": ENV_STEPS}


def build_agent(b: Benchmark, seed: int, algo: str | None, settings: dict):
    """The untrained agent of one cell; every setting is checked here, before any work."""
    cls, kwargs = agent_settings(algo, settings)
    source, plant_settings = training_source(b, seed)
    if b.kind == "env":
        return cls.from_env(state_only_env(source, b.delay), b.delay, seed=seed, **plant_settings, **kwargs)
    return cls(source, b.delay, seed=seed, **kwargs)


def state_only_env(plant: Plant, delay: int | dict):
    """The project's env of ``plant`` (resets uniform in its box), observed as x(k) alone."""
    import gymnasium as gym

    from dhp_torch.envs import DelayedPlantEnv

    env = DelayedPlantEnv(plant, delay=delay, obs="current", initial="random")
    n = plant.n
    space = env.observation_space
    box = gym.spaces.Box(space.low[:n], space.high[:n], dtype=np.float32)
    return gym.wrappers.TransformObservation(env, lambda obs: obs[:n], box)


def run_cell(b: Benchmark, seed: int, algo: str | None, settings: dict) -> dict:
    """Train and evaluate one (plant, seed, settings) cell; its record (J, t_s, status, seconds).

    Settings the plant's own data refuse, when its agent is built (a critic the clock its samples
    show cannot read) or once the training has started (``algo.phase`` where the samples show no
    period), make a record too: no controller (J ``None``, not settled), status ``refused`` and the
    error's line as its verdict. (The command checks the settings on one plant before any cell.)"""
    start = time.perf_counter()
    cell = {"plant": b.name, "seed": seed, "algo": algo, "settings": settings}
    try:
        agent = build_agent(b, seed, algo, settings)
        agent.learn()
    except ConfigError as exc:
        return {
            **cell,
            **dict.fromkeys(("J", "settling_time", "horizon", "evaluated_on")),
            "settled": False,
            "diverged": False,
            "status": "refused",
            "verdict": str(exc),
            "iterations": 0,
            "train_seconds": time.perf_counter() - start,
        }
    seconds = time.perf_counter() - start
    metrics, _ = agent.evaluate(unverified=True)  # a failed training is a row of the table, with its verdict
    training = agent.training or {}
    return {
        **cell,
        "J": metrics["cost"],
        "settling_time": metrics["settling_time"],
        "settled": bool(metrics["settled"]),
        "diverged": bool(metrics["diverged"]),
        "horizon": metrics["horizon"],
        "evaluated_on": metrics.get("evaluated_on", "plant"),
        "status": training.get("status"),
        "verdict": training.get("verdict"),
        "iterations": training.get("iterations"),
        "train_seconds": seconds,
        "samples_lqr": samples_lqr(agent, b),
    }


def samples_lqr(agent, b: Benchmark) -> dict | None:
    """The delay-augmented LQR of the linear model the run fitted to its own samples (the sizing model:
    the plant's samples, a recording's or an env's transitions), on the true plant: a comparator that
    knows what the trained controller knew; ``None`` where the run fitted no stabilisable model."""
    record = agent.plant.sizing
    if record is None or record.get("linear") is None:
        return None
    try:
        lqr = AugmentedLQR(sizing_model(record["linear"], agent.plant), tau=record["b"])
    except (ValueError, np.linalg.LinAlgError, ArithmeticError):
        return None
    return _closed_loop(b.build(), lqr, make_delay(b.delay))


def _closed_loop(plant: Plant, controller, delay) -> dict:
    m = simulate(plant, controller, delay).metrics(plant)
    return {"J": m["cost"], "settling_time": m["settling_time"], "settled": bool(m["settled"])}


def references(b: Benchmark) -> dict:
    """J*, the nominal LQR and the stochastic LQR (or why it does not exist) of the true plant."""
    plant, delay = b.build(), make_delay(b.delay)
    s = AnalysisSettings()
    start = time.perf_counter()
    bound = clairvoyant_bound(plant, delay, restarts=s.restarts, iterations=s.iterations)
    out = {"plant": b.name, "J_star": bound.J, "bound_converged": bound.converged, "horizon": plant.horizon}
    out["lqr"] = _closed_loop(plant, AugmentedLQR(plant, delay), delay)
    law = LAWS.get(b.F)
    if plant.uncertainty_structure() is None or law is None:
        out["stochastic_lqr"] = {"exists": False, "reason": f"F(k) {b.F}: no law to plan with"}
    else:
        try:
            stochastic = StochasticLQR(plant, delay, distribution=law)
        except ConfigError as exc:
            out["stochastic_lqr"] = {"exists": False, "reason": str(exc)}
        else:
            out["stochastic_lqr"] = {"exists": True, "law": law, **_closed_loop(plant, stochastic, delay)}
    out["seconds"] = time.perf_counter() - start
    return out


def benchmark(name: str) -> Benchmark:
    """The suite's benchmark ``name``, or a drawn plant ``fresh_NN`` (:mod:`dhp_torch.benchmarks.fresh`)."""
    found = SUITE.get(name) or fresh_benchmark(name)
    if found is None:
        raise KeyError(name)
    return found


def cached(path: Path, compute, *args) -> dict:
    """The record at ``path``, or ``compute(*args)`` written there atomically first."""
    if path.is_file():
        return read_json(path)
    record = compute(*args)
    write_json(path, record)
    return record


def cell_path(out: Path, folder: str, plant: str, seed: int) -> Path:
    return out / folder / plant / f"seed{seed}.json"


def reference_path(out: Path, plant: str, fingerprint: str) -> Path:
    """The references of a plant, under the code that defines it (the plant functions are code)."""
    return out / "references" / fingerprint[:12] / f"{plant}.json"


def do_cell(
    out: str, folder: str, name: str, seed: int, algo: str | None, settings: dict, fingerprint: str
) -> dict:
    """One cell into its file (a worker's job: one torch thread), skipped when its file exists."""
    torch.set_num_threads(1)
    b = benchmark(name)
    cached(reference_path(Path(out), name, fingerprint), references, b)
    return cached(cell_path(Path(out), folder, name, seed), run_cell, b, seed, algo, settings)
