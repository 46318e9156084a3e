"""A plant from its config: the ``_target_`` class, validated in its ``__init__``.

Beside the plant families rather than in the package's ``__init__``, so that a family (a plant built
from data loading its simulator by name) can build a plant without importing the package's face.
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from dhp_torch.config import ConfigError, instantiate_checked, target_class
from dhp_torch.plants.base import Plant
from dhp_torch.plants.nonlinearities import callable_spec

EQ1_TARGET = "dhp_torch.plants.DelayedLinearPlant"
"""The class of eq. (1), the default ``_target_`` of a plant config that has its fields A, Ad, B."""

EQ1_FIELDS = ("A", "Ad", "B")


def build_plant(cfg: DictConfig, **objects: object) -> Plant:
    """Instantiate a ``plant/`` config; validation happens in __init__.

    ``_target_`` must name a :class:`Plant` subclass; without it, a config with any of eq. (1)'s
    fields A, Ad, B is a :class:`DelayedLinearPlant`. ``objects`` are fields that a config cannot hold
    (a Python callable ``f``). The plant keeps the resolved config it was built from as ``.config``
    (a callable as its ``module:qualname``), which a saved run records in ``run_config.json``.
    """
    record = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    cfg = dict(cfg)
    if "_target_" not in cfg:
        if not any(name in cfg for name in EQ1_FIELDS):
            raise ConfigError(
                "plant._target_",
                f"is missing; it must name a plant class, e.g. {EQ1_TARGET} (eq. (1): A, Ad, B, …) "
                "or dhp_torch.plants.ReactorPlant",
            )
        cfg["_target_"] = EQ1_TARGET
    target_class(cfg["_target_"], "plant._target_", Plant)
    plant = instantiate_checked(cfg, "plant", **objects)
    record = {"_target_": cfg["_target_"], **record}
    record.update({k: callable_spec(v) if callable(v) else v for k, v in objects.items()})
    plant.config = record
    return plant
