"""``verify.*``: the settings of the verification stage (:mod:`dhp_torch.training.verify`), checked when
built."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from dhp_torch.config.settings.keys import key, known_keys
from dhp_torch.config.values import boolean, integer, number, one_of
from dhp_torch.core.errors import ConfigError

KEEP = ("best", "last")
"""Which iterate a member ends with."""
REQUIRE = ("reference", "all")
"""Which rollouts must settle."""


@dataclass
class VerifySettings:
    """``verify``: each iterate's controller checked on the identified model.

    Attributes
    ----------
    enabled
        Verify every iterate; ``false``: a critic that stops changing is ``unverified``, not converged.
    histories
        Constant initial histories drawn in the operating box, besides the plant's φ.
    min_settled
        The share of the required rollouts that must settle and stay inside the box.
    box_scale
        A rollout must stay within this many times the operating box.
    u_margin
        max |u| may exceed the input box the model was identified on by this share.
    keep
        Which iterate a member ends with: ``best``, its verified iterate of least mean model cost over
        the verification set; ``last``, its last iterate if verified, else ``best``.
    require
        Which rollouts must settle (and keep |u| in its bound): ``reference``, φ's and those the
        reference design settles without leaving the training region (:mod:`dhp_torch.training.verify`);
        ``all``, every one.
    """

    enabled: bool = key(True, "verify every iterate; false: a critic that stops changing is 'unverified'")
    histories: int = key(32, "constant initial histories in the box, besides the plant's φ")
    min_settled: float = key(1.0, "share of the required rollouts that must settle in box_scale × the box")
    box_scale: float = key(5.0, "a rollout must stay within this many times the box", research=True)
    u_margin: float = key(1.0, "max |u| may exceed plant.box.u by this share", research=True)
    keep: str = key("best", "the iterate kept: best (least model cost) | last (the last verified)")
    require: str = key(
        "reference",
        "the rollouts that must settle: reference (φ and those the sizing model's LQR settles inside "
        "the training region) | all",
        research=True,
    )

    def __post_init__(self) -> None:
        k = "verify."
        self.enabled = boolean(self.enabled, k + "enabled")
        self.histories = integer(self.histories, k + "histories", minimum=0)
        self.min_settled = number(self.min_settled, k + "min_settled", 0.0)
        if self.min_settled > 1:
            raise ConfigError(k + "min_settled", f"must be a share in [0, 1], got {self.min_settled}")
        self.box_scale = number(self.box_scale, k + "box_scale", 1.0)
        self.u_margin = number(self.u_margin, k + "u_margin", 0.0)
        self.keep = one_of(self.keep, k + "keep", KEEP)
        self.require = one_of(self.require, k + "require", REQUIRE)

    @classmethod
    def from_config(cls, cfg: Mapping | None) -> VerifySettings:
        """From a ``verify:`` config; an unknown key is a :class:`ConfigError` naming it."""
        return cls(**known_keys(cls, cfg or {}, "verify", "the verification"))
