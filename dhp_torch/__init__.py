"""dhp_torch: iterative Dual Heuristic Programming for uncertain systems with state delay.

The package follows Wang, Zhao, Alippi and Liu, "Dual Heuristic Dynamic Programming for Nonlinear
Discrete-Time Uncertain Systems with State Delay"; equation numbers in docstrings are the paper's.

The Python API (:mod:`dhp_torch.api`, docs/api.md) is importable from here::

    from dhp_torch import DHP, load, make_plant
    from dhp_torch.dynamics import simulate

Its names are imported on first use, so that ``import dhp_torch`` stays as cheap as importing torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from dhp_torch.core.constants import DTYPE, VERSION

__version__ = VERSION

_EXPORTS = {
    "DHP": "dhp_torch.api",
    "HDP": "dhp_torch.api",
    "ADPAgent": "dhp_torch.api",
    "Evaluation": "dhp_torch.api",
    "load": "dhp_torch.api",
    "make_plant": "dhp_torch.dynamics.builders",
    "linear_plant": "dhp_torch.dynamics.builders",
    "make_delay": "dhp_torch.dynamics.builders",
    "simulate": "dhp_torch.dynamics.simulate",
    "Trajectory": "dhp_torch.dynamics.simulate",
    "Controller": "dhp_torch.algorithms.base",
    "PolicyFunction": "dhp_torch.algorithms.base",
    "Plant": "dhp_torch.plants",
    "DelaySchedule": "dhp_torch.dynamics.delays",
    "ConstantDelay": "dhp_torch.dynamics.delays",
    "RandomDelay": "dhp_torch.dynamics.delays",
    "TimeVaryingDelay": "dhp_torch.dynamics.delays",
    "ConfigError": "dhp_torch.config",
}

__all__ = [
    "DHP",
    "DTYPE",
    "HDP",
    "ADPAgent",
    "ConfigError",
    "ConstantDelay",
    "Controller",
    "DelaySchedule",
    "Evaluation",
    "Plant",
    "PolicyFunction",
    "RandomDelay",
    "TimeVaryingDelay",
    "Trajectory",
    "__version__",
    "linear_plant",
    "load",
    "make_delay",
    "make_plant",
    "simulate",
]


def __getattr__(name: str):
    """The public API, imported lazily (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'dhp_torch' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:
    from dhp_torch.algorithms.base import Controller, PolicyFunction
    from dhp_torch.api import DHP, HDP, ADPAgent, Evaluation, load
    from dhp_torch.config import ConfigError
    from dhp_torch.dynamics.builders import linear_plant, make_delay, make_plant
    from dhp_torch.dynamics.delays import ConstantDelay, DelaySchedule, RandomDelay, TimeVaryingDelay
    from dhp_torch.dynamics.simulate import Trajectory, simulate
    from dhp_torch.plants import Plant
