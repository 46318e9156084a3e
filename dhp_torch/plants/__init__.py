"""Plants: one module per family. Build one from its config with :func:`build_plant`."""

from __future__ import annotations

from omegaconf import DictConfig

from dhp_torch.config import instantiate_checked
from dhp_torch.plants.base import Plant
from dhp_torch.plants.delayed_linear import DelayedLinearPlant
from dhp_torch.plants.reactor import ReactorPlant

__all__ = ["DelayedLinearPlant", "Plant", "ReactorPlant", "build_plant"]


def build_plant(cfg: DictConfig) -> Plant:
    """Instantiate ``cfg`` (a ``plant/`` config with ``_target_``); validation happens in __init__."""
    return instantiate_checked(cfg, "plant")
