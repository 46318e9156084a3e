"""The presets of ``configs/``: a group's file by name, as Hydra would compose it.

Below the plants, so that a plant built from data can load its simulator (a plant of equations) by
name without importing the builders that build plants.
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from dhp_torch.config import CONFIG_DIR
from dhp_torch.core.errors import ConfigError
from dhp_torch.core.paths import child


def config_file(group: str, name: str, key: str | None = None) -> DictConfig:
    """``configs/<group>/<name>.yaml``, with its defaults list of files of the same group merged in.

    The presets (``delay/tau2.yaml``: ``defaults: [constant, _self_]``) are what Hydra would compose.
    ``name`` is checked as a file name (:func:`~dhp_torch.core.paths.child`): ``../x`` or ``/abs/x`` never
    reaches a YAML outside the group's folder, whose nested ``_target_`` fields would be built. ``key``
    names the config key in the error (default ``group``).
    """
    path = child(CONFIG_DIR, group, f"{name}.yaml", key=key or group)
    if not path.is_file():
        names = ", ".join(sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml")))
        raise ConfigError(group, f"no file {group}/{name}.yaml; available: {names}")
    cfg = OmegaConf.load(path)
    defaults = cfg.pop("defaults", ["_self_"])
    if "_self_" not in defaults:
        defaults = [*defaults, "_self_"]
    parts = [cfg if entry == "_self_" else config_file(group, str(entry)) for entry in defaults]
    return OmegaConf.merge(*parts)
