"""``model.*``: the model network and the settings of its identification (Section 4.1), checked when
built (:mod:`dhp_torch.models.identification`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from dhp_torch.config.settings.keys import group, key, known_keys
from dhp_torch.config.values import affordable, integer, number
from dhp_torch.core.errors import ConfigError

if TYPE_CHECKING:
    from dhp_torch.plants import Plant


@dataclass
class ModelNetConfig:
    """``model.net``: the model network; Example 1: 5-8-2 (its constructor checks it)."""

    _target_: str = key("dhp_torch.models.networks.ModelNet", "the model network's class")
    hidden: int = key(8, "hidden tanh units of the model network")
    bias: bool = key(True, "hidden bias", research=True)
    init: float = key(0.5, "initial weights uniform in [−init, init]", research=True)


@dataclass
class IdentificationSettings:
    """``model``: identification of the model network (Section 4.1), frozen afterwards.

    Attributes
    ----------
    net
        The model network's specification (a mapping with its ``_target_``), checked where the
        network is built (:func:`dhp_torch.pipeline.identify.build_networks`).
    samples
        Transitions of the true uncertain plant (Section 4.1: 10 000).
    val_fraction
        Share held out for the validation error, in (0, 1). A share that leaves fewer equations
        (training samples × n) than the model network has weights is warned of in one line.
    iterations
        Levenberg–Marquardt iterations at most.
    gn_samples
        Samples the Gauss–Newton matrix is built from (the gradient and the loss use all of them).
    k_max
        The step k of each sample is uniform in {0, …, k_max − 1}, so F(k) sweeps its range.
    checkpoint
        A model.pt or networks.pt whose model network is loaded instead of identifying one.
    """

    net: ModelNetConfig | Mapping[str, Any] = group(ModelNetConfig, "the model network")
    samples: int = key(10000, "transitions of the true uncertain plant to identify on")
    val_fraction: float = key(0.2, "share held out for the validation error", research=True)
    iterations: int = key(50, "Levenberg–Marquardt iterations at most (the best on validation is kept)")
    gn_samples: int = key(2000, "samples the Gauss–Newton matrix is built from", research=True)
    k_max: int = key(10000, "the step k of each sample is uniform in {0, …, k_max − 1}", research=True)
    checkpoint: str | None = key(None, "a model.pt or networks.pt to reuse instead of identifying anew")

    def __post_init__(self) -> None:
        self.samples = integer(self.samples, "model.samples", minimum=10)
        self.val_fraction = number(self.val_fraction, "model.val_fraction", 0.0, strict=True)
        if self.val_fraction >= 1:
            raise ConfigError("model.val_fraction", f"must be in (0, 1), got {self.val_fraction}")
        self.iterations = integer(self.iterations, "model.iterations", minimum=1)
        self.gn_samples = integer(self.gn_samples, "model.gn_samples", minimum=1)
        self.k_max = integer(self.k_max, "model.k_max", minimum=1)

    def check_memory(self, plant: Plant, members: int = 1) -> None:
        """The samples and the fit's per-sample Jacobian pieces fit in memory."""
        per_sample = 3 * plant.n + plant.m + (2 * plant.n + plant.m + 1) * 64
        affordable(self.samples * members * per_sample, "model.samples", "the identification data")

    @classmethod
    def from_config(cls, section: Mapping) -> IdentificationSettings:
        """From a ``model:`` config (plain values); an unknown key is a :class:`ConfigError` naming it."""
        shown = ("net", "checkpoint")
        return cls(**known_keys(cls, section, "model", "the identification", shown))
