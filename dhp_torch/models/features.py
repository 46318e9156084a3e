"""What a network's linear part multiplies and where its tanh layer is anchored: the family :data:`FEATURES`.

A network of eq. (23) with a bias is anchored, F̂(X) = wᵀ(tanh(vᵀX + b) − tanh(vᵀX₀ + b)), so that
F̂(X₀) = 0, and a linear part Lᵀ Φ(X) may sit beside it. The paper's member, ``plain``, has X₀ = 0 and
Φ(X) = X. A research variant registers its own (the phase-aware networks' ``harmonic``, X₀ = [0, c] and
Φ = φ(θ) ⊗ X, :mod:`dhp_torch.variants.phase`); a network asks its member, never the mode itself.

A member is a class built with the network's ``phase`` (its harmonics, 0 for ``plain``) and has:

- ``linear``: whether it needs a linear part (a network then has one whatever ``linear`` says);
- ``identity``: whether Φ(X) is X itself (a fit then reads Φ off its inputs);
- ``check(net)``: refuse a network the member cannot serve (a :class:`~dhp_torch.config.ConfigError`);
- ``width(in_dim)``: the columns of Φ for ``in_dim`` inputs (per delay of a linear part per delay);
- ``features(X)``: Φ(X) ``(..., in)`` → ``(..., width)``;
- ``hidden(net, X, tau)``: the anchored tanh layer tanh(vᵀX + b) − tanh(vᵀX₀ + b) ``(..., hidden)``;
- ``anchor_inputs(net, Xt)``: X̃₀ = [X₀, 1] beside a fit's inputs X̃ = [X, 1], or ``None`` where
  X₀ = 0 (the fit then anchors at tanh(b) itself, :mod:`dhp_torch.models.lm`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from dhp_torch.core.registry import Family

if TYPE_CHECKING:
    from dhp_torch.models.networks import TanhNet

FEATURES: Family = Family("algo.phase")
"""The networks' linear-part features and anchors, by name; a network with ``phase`` = 0 takes
``plain``, one with harmonics ``phase`` ≥ 1 takes ``harmonic`` (:func:`features_of`)."""


def features_of(phase: int):
    """The member of :data:`FEATURES` built for a network of ``phase`` harmonics (0: the paper's)."""
    return FEATURES.get("harmonic" if phase else "plain")(phase)


@FEATURES.register("plain")
class PlainFeatures:
    """The paper's network: anchored at X₀ = 0, F̂(X) = wᵀ(tanh(vᵀX + b) − tanh(b)), Φ(X) = X."""

    linear = False
    identity = True

    def __init__(self, phase: int = 0) -> None:
        self.phase = phase

    def check(self, net: TanhNet) -> None:
        """Any network will do."""

    def width(self, in_dim: int) -> int:
        """Φ is X: ``in_dim`` columns."""
        return in_dim

    def features(self, X: torch.Tensor) -> torch.Tensor:
        """Φ(X) = X."""
        return X

    def hidden(self, net: TanhNet, X: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        """tanh(vᵀX_h + b) − tanh(b), X_h what the tanh layer reads (``net.hidden_features``), or
        tanh(vᵀX_h) without a bias (eq. (23) as printed)."""
        Xh = net.hidden_features(X, tau)
        if net.b is None:
            return torch.tanh(Xh @ net.v)
        return torch.tanh(Xh @ net.v + net.b) - torch.tanh(net.b)  # F̂(0) = 0 exactly

    def anchor_inputs(self, net: TanhNet, Xt: torch.Tensor) -> torch.Tensor | None:
        """``None``: X₀ = 0, whose tanh layer is tanh(b)."""
        return None
