"""A plant known only from recorded trajectories (``plant=from_data plant.data=<file>``).

Its dynamics are the identified model network x̂(k+1) (Section 4.1), or a simulator the user names;
the cost (2), φ, the horizon and the operating box are settings as for any plant, n and m come from
the data.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from dhp_torch.config import ConfigError, integer, number
from dhp_torch.core.paths import check_name
from dhp_torch.core.presets import config_file
from dhp_torch.data import MIN_TRANSITIONS, Recording, Transitions, collect_env, load_recording, transitions
from dhp_torch.plants.base import Plant
from dhp_torch.plants.build import build_plant
from dhp_torch.plants.model import ModelPlant


class DataPlant(Plant):
    """x(k+1) = x̂(k+1) of the identified model, or ``simulator.step``; n, m, box from a recording.

    Shapes as every plant: ``(batch, n), (batch, n), (batch, m), (batch,)`` → ``(batch, n)``; dt
    ``None``. Until a model is attached (:meth:`attach`) and without a simulator, ``step`` raises: the
    plant's equations are unknown.

    Parameters
    ----------
    data
        A CSV, Parquet or NPZ file (absolute or relative to the working directory), one row per step,
        or a :class:`~dhp_torch.data.Recording`; ``None`` for a plant rebuilt from a run folder (its
        model is then loaded, never identified, and ``n``, ``m``, ``box`` must be given).
    columns
        ``{episode, k, state: [...], input: [...]}``; default ``episode``, ``k``, every ``x<i>`` and ``u<i>``.
    x0
        x(0) of the evaluation; default the first state of the first episode.
    Q, R, gamma2
        Weights of eq. (2); default I, I, 0.1.
    box
        ``{x, u}`` half-widths of the operating box. Without ``box.x`` it is sized from the data's own
        closed loop when a run is set up (:mod:`dhp_torch.dynamics.operating_box`), starting from the data's
        range (per state max |x|, per input max |u|), which is also box.u's default.
    near
        Identify on the transitions whose x(k) and x(k−τ) lie within ±near only (``None``: all); the
        box sizing sets it.
    n, m, source
        Only for a plant rebuilt from a run folder without its data: the sizes and the file it was
        recorded in (informative).
    simulator
        Evaluate on a plant of equations instead of the model: a ``configs/plant/`` name
        (``example2``) or ``"module:function"`` returning a :class:`Plant` with the same n and m.
    """

    def __init__(
        self,
        data: str | Recording | None = None,
        columns: Mapping[str, Any] | None = None,
        x0: Sequence[float] | None = None,
        Q: Sequence | None = None,
        R: Sequence | None = None,
        gamma2: float = 0.1,
        horizon: int = 100,
        history: Sequence[Sequence[float]] | None = None,
        box: Mapping | None = None,
        simulator: str | None = None,
        name: str = "from_data",
        n: int | None = None,
        m: int | None = None,
        source: str | None = None,
        near: float | None = None,
    ) -> None:
        if isinstance(data, Recording):
            self.recording: Recording | None = data
        elif data is None:
            self.recording = None
            if n is None or m is None or box is None:
                raise ConfigError(
                    "plant.data", "is required: plant.data=<a CSV, Parquet or NPZ file of recorded steps>"
                )
        else:
            self.recording = load_recording(str(data), columns)
        rec = self.recording
        if rec is not None:
            for key, value, have in (("plant.n", n, rec.n), ("plant.m", m, rec.m)):
                if value is not None and int(value) != have:
                    raise ConfigError(key, f"is {value} but {rec.source} has {have} columns")
            n, m = rec.n, rec.m
        n, m = int(n), int(m)
        eye = lambda d: torch.eye(d, dtype=torch.float64).tolist()  # noqa: E731
        box = dict(box or {})
        auto = box.get("x") is None  # sized from the data's closed loop (dhp_torch.dynamics.operating_box)
        if rec is not None:
            if box.get("x") is None:
                box["x"] = np.abs(rec.x).max(0).clip(min=1e-12).tolist()
            if box.get("u") is None:
                box["u"] = np.nanmax(np.abs(rec.u), 0).clip(min=1e-12).tolist()
        if x0 is None:
            if rec is None:
                raise ConfigError("plant.x0", "is required for a plant rebuilt without its data")
            x0 = rec.x[0].tolist()
        super().__init__(
            name=name,
            n=n,
            m=m,
            x0=x0,
            Q=eye(n) if Q is None else Q,
            R=eye(m) if R is None else R,
            gamma2=gamma2,
            horizon=horizon,
            history=history,
            box=box,
        )
        self.simulator_spec = simulator
        self.source = source if rec is None else f"{rec.source} (sha256 {rec.digest()[:16]})"
        self.simulator = None if simulator is None else load_simulator(simulator, n, m)
        self.model = None
        self._transitions: Transitions | None = None
        self.reward_record: dict = {}
        self.box_auto = auto and rec is not None
        self.near = None if near is None else number(near, "plant.near", minimum=0.0)

    # the data
    def make_transitions(self, tau, min_count: int = MIN_TRANSITIONS) -> Transitions:
        """The model samples at the training delay (checked: one line naming the file if too few)."""
        if self.recording is None:
            raise ConfigError("plant.data", "this plant was rebuilt without its data: nothing to identify on")
        made = transitions(self.recording, tau, min_count)
        self._transitions = made if self.near is None else made.within(self.near)
        return self._transitions

    def keep_near(self, near: float) -> Transitions:
        """Identify on the samples within ±``near`` only (``plant.near``), of those made already."""
        self.near = near
        self._transitions = self._transitions.within(near)
        return self._transitions

    @property
    def transitions(self) -> Transitions | None:
        """The samples of the last :meth:`make_transitions` (the identification's data)."""
        return self._transitions

    def identification_data(self) -> tuple[torch.Tensor, ...]:
        """(x, x_del, u, x_next) of :meth:`make_transitions`: what the model network is fitted on."""
        if self._transitions is None:
            raise ConfigError(
                "plant.data",
                "this plant holds no transitions to identify on (rebuilt from a run folder without its "
                "data: give plant.data to train anew)",
            )
        return self._transitions.as_tuple()

    def attach(self, model: torch.nn.Module) -> None:
        """x(k+1) = model(x(k), x(k−τ), u(k)) from now on (without a simulator)."""
        self.model = model

    @property
    def evaluated_on(self) -> str:
        return "model" if self.simulator is None else "simulator"

    def step(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        if self.simulator is not None:
            return self.simulator.step(x, x_del, u, k)
        if self.model is None:
            raise ConfigError(
                "plant.simulator",
                "a plant from data has no equations: its model network is identified by a training "
                "(load(run) evaluates on it), or name a plant of equations to simulate it",
            )
        return ModelPlant(self.model, self).step(x, x_del, u, k)

    def nominal_linear(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The simulator's (A, Ad, B), else the model's Jacobians at 0 (:class:`ModelPlant`)."""
        if self.simulator is not None:
            return self.simulator.nominal_linear()
        if self.model is None:
            raise RuntimeError("a plant from data has no equations: identify its model network first")
        return ModelPlant(self.model, self).nominal_linear()

    def info(self) -> dict:
        info = {**super().info(), "evaluated_on": self.evaluated_on}
        if self.recording is not None:
            info["data"] = self.recording.source
        if self.simulator_spec is not None:
            info["simulator"] = self.simulator_spec
        return info

    def data_record(self) -> dict:
        """metrics.json's ``data``: the recording's facts and the transitions used and dropped."""
        out = {} if self.recording is None else self.recording.summary()
        if self._transitions is not None:
            out.update(transitions=len(self._transitions), dropped=self._transitions.dropped)
        return {**out, **self.reward_record}

    def rebuild_config(self) -> dict:
        """The config a run folder records: every derived setting written out, the data named, not read.

        A run folder's plant is rebuilt from it without the data file (``data`` null): its model
        comes from networks.pt; nothing is read from outside the run folder.
        """
        return {
            "_target_": "dhp_torch.plants.DataPlant",
            "name": self.name,
            "data": None,
            "source": self.source,
            "n": self.n,
            "m": self.m,
            "x0": self.x0.tolist(),
            "history": None if self.history is None else self.history.tolist(),
            "horizon": self.horizon,
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "gamma2": self.gamma2,
            "box": {"x": self.box_x.tolist(), "u": self.box_u.tolist()},
            "simulator": self.simulator_spec,
            "near": self.near,
        }


def load_simulator(spec: str, n: int, m: int) -> Plant:
    """``plant.simulator``: a ``configs/plant/`` name, or ``module:function`` returning a Plant (checked)."""
    key = "plant.simulator"
    if not isinstance(spec, str) or not spec:
        raise ConfigError(key, f"expected a configs/plant/ name or 'module:function', got {spec!r}")
    if ":" in spec:
        module, _, name = spec.partition(":")
        try:
            fn = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError, ValueError) as exc:
            raise ConfigError(key, f"cannot import {spec!r} ({type(exc).__name__}: {exc})") from None
        if not callable(fn):
            raise ConfigError(key, f"{spec!r} is not a function")
        plant = fn()
    else:
        if check_name(spec, key) == "from_data":
            raise ConfigError(key, "a simulator must be a plant of equations, not from_data")
        plant = build_plant(config_file("plant", spec))
    if not isinstance(plant, Plant):
        raise ConfigError(key, f"{spec!r} returned a {type(plant).__name__}, not a dhp_torch Plant")
    if (plant.n, plant.m) != (n, m):
        raise ConfigError(key, f"{spec!r} has n={plant.n}, m={plant.m}; the data has n={n}, m={m}")
    return plant


PLANT_SETTINGS = ("x0", "Q", "R", "gamma2", "horizon", "history", "simulator", "name", "plant_box")
"""Settings of :func:`from_env` that belong to the plant (the cost (2), φ, the horizon, a simulator)."""


def from_env(
    cls,
    env,
    delay=2,
    *,
    seed: int = 0,
    box: Any = None,
    samples: int = 10_000,
    steps: int | None = None,
    **settings: Any,
):
    """``DHP.from_env(env, …)``: collect random-input trajectories of ``env``, then train as on recorded data.

    Parameters
    ----------
    cls
        :class:`~dhp_torch.api.DHP` or :class:`~dhp_torch.api.HDP`.
    env
        A Gymnasium env whose observation is x(k) ``(n,)`` and whose action is u(k) in a Box.
    delay
        The training delay: an int τ, ``"estimate"`` (chosen from the collected data), or any
        delay spec of :class:`~dhp_torch.api.ADPAgent`.
    seed
        Seeds the env's first reset, the random inputs, and the training.
    box
        Half-width of the random inputs (default the action box).
    samples
        Steps collected (each gives at most one transition).
    steps
        Steps per episode at most (default: until the env ends the episode).
    **settings
        ``x0``, ``Q``, ``R``, ``gamma2`` (defaults I, I, 0.1: the cost U of eq. (2) the controller is
        trained on), ``horizon``, ``history``, ``simulator``, ``name`` and ``plant_box`` (the operating
        box ``{x, u}`` of training and verification, ``plant.box``; default the data's range) of the
        plant; everything else is a setting of the agent (``i_max=10``, ``algo.uncertainty="ensemble"``).
    """
    samples = integer(samples, "samples", minimum=MIN_TRANSITIONS)
    if steps is not None:
        steps = integer(steps, "steps", minimum=1)
    plant_settings = {k: settings.pop(k) for k in PLANT_SETTINGS if k in settings}
    plant_settings.setdefault("name", "from_env")
    if "plant_box" in plant_settings:
        plant_settings["box"] = plant_settings.pop("plant_box")
    rec = collect_env(env, samples, seed=seed, box=box, steps=steps)
    plant = DataPlant(rec, **plant_settings)
    return cls(plant, delay, seed=seed, **settings)
