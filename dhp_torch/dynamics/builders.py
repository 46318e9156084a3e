"""Plants and delay schedules from Python: by ``configs/`` name, from the matrices of eq. (1), or as is.

Every builder validates through the same code as the CLI (:func:`dhp_torch.plants.build_plant`,
:func:`dhp_torch.dynamics.delays.build_delay`), so a mistake raises the same
:class:`~dhp_torch.config.ConfigError`
naming the same key. A plant or schedule built here keeps the config it was built from (``.config``):
a saved run records it in ``run_config.json``, and :func:`dhp_torch.api.load` rebuilds the plant from it.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from dhp_torch.config import ConfigError
from dhp_torch.core.presets import config_file
from dhp_torch.dynamics.delays import DelaySchedule, build_delay
from dhp_torch.plants import EQ1_TARGET, Plant, build_plant

PlantSpec = str | Mapping | DictConfig | Plant
DelaySpec = int | str | Mapping | DictConfig | DelaySchedule


def make_plant(name: str = "example1", **overrides: Any) -> Plant:
    """A plant of ``configs/plant/<name>.yaml`` (``example1``, ``example2``, ``reactor``), fields overridden.

    Parameters
    ----------
    name
        The config file's name.
    **overrides
        Fields of that config, e.g. ``horizon=50``, ``gamma2=0.05``, ``uncertainty={"kind": "zero"}``
        (a mapping is merged into the field), ``rho=0.3`` for the reactor. ``f`` may also be a Python
        callable ``f(x, x_del) -> (batch, n)`` (the nonlinear term of eq. (1)).

    Returns
    -------
    Plant
        Validated as the CLI validates ``plant=<name> plant.<field>=…``; an unknown field raises
        :class:`ConfigError` naming ``plant.<field>``.

    Examples
    --------
    >>> plant = make_plant("example2", horizon=60)
    """
    cfg = config_file("plant", name)
    objects = {k: overrides.pop(k) for k in list(overrides) if callable(overrides[k])}
    for key, value in overrides.items():
        OmegaConf.update(cfg, key, _plain(value, f"plant.{key}"), merge=True, force_add=True)
    return build_plant(cfg, **objects)


def linear_plant(
    A: Sequence,
    Ad: Sequence,
    B: Sequence,
    H: Sequence | None = None,
    E1: Sequence | None = None,
    E2: Sequence | None = None,
    Ed: Sequence | None = None,
    *,
    x0: Sequence[float],
    Q: Sequence | None = None,
    R: Sequence | None = None,
    gamma2: float = 0.0,
    f: str | Callable | None = None,
    uncertainty: Mapping | None = None,
    horizon: int = 100,
    history: Sequence | None = None,
    box: Mapping | None = None,
    name: str = "delayed_linear",
) -> Plant:
    """The plant of eq. (1) from its matrices, x(k+1) = (A+ΔA)x(k) + (Ad+ΔAd)x(k−τ(k)) + (B+ΔB)u(k) + f.

    Parameters
    ----------
    A, Ad, B
        (n, n), (n, n), (n, m) nested lists, numpy arrays or tensors.
    H, E1, E2, Ed
        The uncertainty ΔA = H F(k) E1, ΔB = H F(k) E2, ΔAd = H F(k) Ed: (n, p), (p, n), (p, m),
        (p, n). ``H=None``: no uncertainty.
    x0
        x(0); the initial history is φ(s) = x0 unless ``history`` (oldest first, last = x0) is given.
    Q, R, gamma2
        The weights of the cost (2), U(k) = xᵀQx + uᵀRu − γ² x(k−τ)ᵀx(k−τ); default Q = I, R = I,
        γ² = 0; γ² < λ_min(Q) is checked.
    f
        The nonlinear term f(x(k), x(k−τ(k))): a name (``zero``, ``example2``), ``"module:function"``
        or a callable mapping ``(batch, n), (batch, n)`` tensors to ``(batch, n)``. A callable defined
        at module level is recorded as ``module:function`` so that :func:`~dhp_torch.api.load` can
        rebuild the plant; a lambda cannot be rebuilt (pass ``load(dir, plant=…)``).
    uncertainty
        F(k) of Remark 1: ``{"kind": "cos" | "sin" | "zero" | "constant" | "random", "value", "seed"}``;
        default ``zero``.
    horizon, box, name
        Evaluation horizon N, operating box half-widths ``{"x": …, "u": …}``, the plant's name.

    Examples
    --------
    >>> plant = linear_plant([[0, 1], [-1, 1]], [[0.3, 0.2], [0.2, 0.3]], [[0], [1]], x0=[1, -1])
    """
    A_ = _plain(A, "plant.A")
    n = len(A_) if isinstance(A_, list) else 1
    B_ = _plain(B, "plant.B")
    m = len(B_[0]) if isinstance(B_, list) and B_ and isinstance(B_[0], list) else 1
    cfg = {
        "_target_": EQ1_TARGET,
        "name": name,
        "A": A_,
        "Ad": _plain(Ad, "plant.Ad"),
        "B": B_,
        "H": _plain(H, "plant.H"),
        "E1": _plain(E1, "plant.E1"),
        "E2": _plain(E2, "plant.E2"),
        "Ed": _plain(Ed, "plant.Ed"),
        "uncertainty": _plain(uncertainty, "plant.uncertainty") or {"kind": "zero"},
        "x0": _plain(x0, "plant.x0"),
        "history": _plain(history, "plant.history"),
        "horizon": horizon,
        "Q": _plain(Q, "plant.Q") if Q is not None else np.eye(n).tolist(),
        "R": _plain(R, "plant.R") if R is not None else np.eye(m).tolist(),
        "gamma2": gamma2,
        "box": _plain(box, "plant.box"),  # None: sized from the plant (dhp_torch.dynamics.operating_box)
    }
    objects = {}
    if callable(f):
        objects["f"] = f
    else:
        cfg["f"] = f or "zero"
    return build_plant(OmegaConf.create(cfg), **objects)


def importable(spec: str, fn: Callable) -> bool:
    """Whether ``module:name`` imports back to ``fn`` itself (a lambda or a closure does not)."""
    module, _, name = spec.partition(":")
    try:
        return getattr(importlib.import_module(module), name) is fn
    except (ImportError, AttributeError, ValueError):
        return False


def load_plant(plant: PlantSpec) -> Plant:
    """A plant from a ``configs/plant/`` file name, a plant config (with ``_target_``) or itself."""
    if isinstance(plant, Plant):
        return plant
    if isinstance(plant, str):
        plant = config_file("plant", plant)
    if isinstance(plant, Mapping):  # a DictConfig is a Mapping too
        built = build_plant(plant if isinstance(plant, DictConfig) else OmegaConf.create(dict(plant)))
        if isinstance(built, Plant):
            return built
    raise ConfigError("plant", f"expected a configs/plant/ name, a plant config or a Plant, got {plant!r}")


def make_delay(delay: DelaySpec | None, plant: Plant | None = None, key: str = "delay") -> DelaySchedule:
    """τ(k) of Section 2, 0 ≤ τ(k) ≤ b, from a spec.

    Parameters
    ----------
    delay
        An int τ (a constant delay, b = τ); a ``configs/delay/`` name (``"tau2"``, ``"rand1_5"``,
        ``"time_varying"``); a mapping as a ``delay:`` config, e.g. ``{"a": 1, "b": 5, "seed": 0}``
        (Rand[1, 5]) or ``{"_target_": "dhp_torch.dynamics.delays.TimeVaryingDelay", "a": 1, "b": 4}``, with
        ``unit: time`` for delays in the plant's time unit; or a :class:`DelaySchedule` as is.
        ``None``: the paper's constant τ = 2.
    plant
        Gives dt (``unit: time``) and n (the memory check of the history).
    key
        The config key errors name (``delay`` or ``eval.delay``).
    """
    if isinstance(delay, DelaySchedule):
        return delay
    if delay is None:
        delay = 2
    if isinstance(delay, int | np.integer) and not isinstance(delay, bool):
        delay = {"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": int(delay)}
    if isinstance(delay, str):
        delay = config_file("delay", delay)
    if not isinstance(delay, Mapping):
        raise ConfigError(
            key, f"expected an int τ, a configs/delay/ name, a delay config or a schedule, got {delay!r}"
        )
    dt, n = (plant.dt, plant.n) if plant is not None else (None, 1)
    return build_delay(delay, dt=dt, key=key, n=n)


def load_delay(delay: DelaySpec | None, plant: Plant) -> DelaySchedule:
    """τ(k) from a ``configs/delay/`` file name, a delay config or itself; ``None``: constant τ = 2."""
    return make_delay(delay, plant)


def plant_config(plant: Plant) -> dict | None:
    """The config ``plant`` was built from (JSON-ready), ``None`` for a plant built otherwise."""
    return getattr(plant, "config", None)


def delay_config(delay: DelaySchedule) -> dict:
    """The config of a schedule: the one it was built from, else read off its settings."""
    if getattr(delay, "config", None) is not None:
        return delay.config
    cls = type(delay)
    cfg: dict = {"_target_": f"{cls.__module__}.{cls.__name__}"}
    for name in inspect.signature(cls).parameters:
        value = delay.bound if name == "b" else getattr(delay, name, None)
        if value is None:
            return {**cfg, "label": delay.label()}  # a record only: not rebuildable
        cfg[name] = value
    return {**cfg, "unit": "steps"}


def _plain(value: Any, key: str) -> Any:
    """Tensors and arrays as nested lists, mappings as dicts: what a config (and JSON) holds."""
    if value is None or isinstance(value, str | bool | int | float):
        return value
    if isinstance(value, DictConfig):
        return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Mapping):
        return {k: _plain(v, f"{key}.{k}") for k, v in value.items()}
    try:
        return np.asarray(value, dtype=np.float64).tolist()
    except (TypeError, ValueError):
        raise ConfigError(key, f"expected numbers, a list or a mapping, got {value!r}") from None
