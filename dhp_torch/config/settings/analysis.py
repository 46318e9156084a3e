"""The settings of the ``analyze`` app (:mod:`dhp_torch.analysis.stage`), checked when built."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

from dhp_torch.config.hydra_errors import app_keys
from dhp_torch.config.settings.keys import key
from dhp_torch.config.values import integer, random_seed
from dhp_torch.core.errors import ConfigError


@dataclass
class AnalysisSettings:
    """The settings of the analysis (``python -m dhp_torch.analyze`` keys).

    Attributes
    ----------
    histories
        Initial histories φ(s) = x0 drawn uniformly in the operating box (robustness, gap).
    F_values
        Constant F values evenly across the admissible set [−1, 1].
    F_sequences
        Random admissible sequences F(k), independent uniform in [−1, 1] per step (seeds 0 …).
    schedules
        Random delay schedules Rand[1, b] (seeds 0 …), b the training delay's bound (at least 2).
    restarts, iterations
        Of the clairvoyant bound's optimiser (:func:`dhp_torch.analysis.bound.clairvoyant_bound`).
    seed
        Of the drawn histories.
    """

    histories: int = key(8, "initial histories drawn in the operating box (robustness, gap), besides φ")
    F_values: int = key(5, "constant F evenly across [−1, 1]")
    F_sequences: int = key(4, "random admissible sequences F(k) (seeds 0 …)")
    schedules: int = key(3, "random delay schedules Rand[1, b] (seeds 0 …), b the training delay's bound")
    restarts: int = key(4, "of the clairvoyant bound's optimiser")
    iterations: int = key(200, "of the clairvoyant bound's optimiser, per restart")
    seed: int = key(0, "of the drawn histories")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # the seed as torch's generators take it (0 … 2⁶⁴ − 1)
            value, name = getattr(self, f.name), f.name
            setattr(
                self, name, random_seed(value, name) if name == "seed" else integer(value, name, minimum=1)
            )

    @classmethod
    def from_config(cls, cfg: Mapping) -> AnalysisSettings:
        """From ``analyze``'s config (its settings, ``run``, ``threads``); any other key is refused."""
        names = [f.name for f in dataclasses.fields(cls)]
        keys = app_keys("analyze")
        unknown = sorted(set(cfg) - {*names, *keys, "hydra"})
        if unknown:
            raise ConfigError(unknown[0], f"is not a setting of analyze; allowed: {', '.join(keys)}")
        return cls(**{k: v for k, v in dict(cfg).items() if k in names})
