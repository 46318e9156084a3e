"""Plants: one module per family. Build one from its config with :func:`build_plant`."""

from __future__ import annotations

from dhp_torch.plants.base import Plant, UncertaintyStructure
from dhp_torch.plants.build import EQ1_FIELDS, EQ1_TARGET, build_plant
from dhp_torch.plants.delayed_linear import DelayedLinearPlant
from dhp_torch.plants.from_data import DataPlant
from dhp_torch.plants.reactor import ReactorPlant

__all__ = [
    "EQ1_FIELDS",
    "EQ1_TARGET",
    "DataPlant",
    "DelayedLinearPlant",
    "Plant",
    "ReactorPlant",
    "UncertaintyStructure",
    "build_plant",
]
