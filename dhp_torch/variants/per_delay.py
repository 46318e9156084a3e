"""One controller for a delay range with a linear part per delay: ``algo.critic.per_delay``,
``algo.action.per_delay``.

A network with ``per_delay`` holds one linear part L_τ per delay of the training schedule, the tanh layer
shared: F̂(X, τ) = L_τᵀ Φ(X) + (eq. (23) anchored), L stored as ``(members, len(delays)·width, out)``, the
block of τ's position in ``delays`` (a τ not in the list takes the nearest listed one).
:class:`PerDelayParts` is the member ``per_delay`` of :data:`~dhp_torch.models.parts.LINEAR_PARTS`: the
block vector L multiplies, the checks of the list and of the setting, the stored spec and its reading,
the pipeline's wiring (the schedule's delays, DHP only), that the network reads τ(k) (``reads_delay``:
an action with a gain per delay has eq. (28) weighed at each state's own τ(k),
:func:`~dhp_torch.algorithms.adp.knows_delay`), the exported file's τ(k) input and the report's
note. An action scheduled on τ(k) reads the measured τ(k) at run time.

A critic with a linear part per delay of the training schedule gives λ̂_i(z; τ), the costate of a plant
whose delay stays τ. An action that does not know τ(k) at run time then minimises the mean over the
delays of U + V̂_i(z(k+1); τ): each state is weighed under every one of the T delays (state-major),
its u(k) repeated for each, and λ̂ at the next states scaled by 1/T, so that one vector-Jacobian
product gives the mean. An action that knows τ(k) (``algo.action_delayed``, ``algo.action.per_delay``)
is weighed at each state's own τ(k), as the core does: :class:`OverDelays`, a member of
:data:`dhp_torch.algorithms.adp.WEIGHINGS`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from dhp_torch.algorithms.adp import WEIGHINGS, Weighing
from dhp_torch.config import ConfigError, integer
from dhp_torch.models.parts import LINEAR_PARTS

ROLES = {"critic": "DHP's critic (λ̂)", "action": "DHP's action"}
"""What a linear part per delay is for, by the network it sits in (``algo.critic``, ``algo.action``)."""


@LINEAR_PARTS.register("per_delay")
class PerDelayParts:
    """One linear part per delay of ``delays``, checked: distinct, increasing, ≥ 0, with ``linear``.

    Parameters
    ----------
    delays
        The training schedule's distinct delays (given by the pipeline).
    linear
        Whether the network has a linear part (``.linear=true``, or a phase-aware network's).
    """

    reads_delay = True
    action_note = ", algo.action.per_delay=true"  # … and τ(k) at run time

    def __init__(self, delays: Sequence[int], linear: bool) -> None:
        if not linear:
            raise ConfigError(".per_delay", "a linear part per delay needs .linear=true")
        if isinstance(delays, str) or not hasattr(delays, "__len__") or len(delays) == 0:
            raise ConfigError(".per_delay", f"expected a non-empty list of delays, got {delays!r}")
        listed = tuple(integer(t, ".per_delay", minimum=0) for t in delays)
        if len(set(listed)) != len(listed) or list(listed) != sorted(listed):
            problem = f"expected distinct delays in increasing order, got {list(listed)}"
            raise ConfigError(".per_delay", problem)
        self.delays = listed
        self.blocks = len(listed)

    @staticmethod
    def from_per_delay(delays: Sequence[int] | None) -> Sequence[int]:
        """The schedule's delays a ``per_delay=true`` network is built with."""
        if delays is None:
            raise ConfigError(".per_delay", "needs the training schedule's delays (built by the pipeline)")
        return delays

    @staticmethod
    def spec_args(spec: dict) -> dict:
        """A stored spec's setting and delays (checked when the network is built)."""
        return {"per_delay": True, "delays": spec.get("delays")}

    @staticmethod
    def network_args(algorithm, role: str) -> dict:
        """The schedule's delays for the critic or the action (``role``) of DHP."""
        if algorithm.name != "dhp":
            raise ConfigError(f"algo.{role}.per_delay", f"is for {ROLES[role]}, not {algorithm.name}'s")
        return {"delays": algorithm.delays}

    def features(self, Phi: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        """The block vector that holds Φ(X) in τ(k)'s block and zeros elsewhere (``(..., width)``,
        ``(...)`` → ``(..., len(delays)·width)``)."""
        if tau is None:
            raise ValueError("a critic with a linear part per delay needs each state's tau(k)")
        listed = torch.as_tensor(self.delays, dtype=torch.long)
        slot = (tau.to(torch.long).unsqueeze(-1) - listed).abs().argmin(-1)  # nearest listed delay
        if slot.ndim < Phi.ndim - 1:  # one τ per row of every member
            slot = slot.expand(Phi.shape[:-1])
        onehot = (slot.unsqueeze(-1) == torch.arange(len(self.delays))).to(Phi.dtype)  # (ONNX-exportable)
        return (onehot.unsqueeze(-1) * Phi.unsqueeze(-2)).flatten(-2)

    def spec(self) -> dict:
        return {"delays": list(self.delays), "per_delay": True}

    def metadata(self) -> dict:
        """The delays an exported file's action is scheduled on; its observations end with τ(k)."""
        return {"delays": ",".join(map(str, self.delays))}

    def check_taus(self, count: int) -> np.ndarray:
        """The listed delays in turn."""
        return np.resize(np.asarray(self.delays), count)

    @staticmethod
    def check_obs(obs: np.ndarray, taus: np.ndarray) -> np.ndarray:
        """τ(k) appended last."""
        return np.concatenate((obs, taus[:, None].astype(np.float64)), axis=1)

    def weighing(self, knows: bool) -> Weighing:
        """Each state at its own τ(k) beside an action that knows it, else under every delay."""
        return Weighing() if knows else WEIGHINGS.get("over_delays")(self.delays)


@WEIGHINGS.register("over_delays")
class OverDelays(Weighing):
    """Each state under every one of ``delays`` (state-major), the mean over them.

    Parameters
    ----------
    delays
        The critic's delays, the training schedule's distinct values.
    """

    def __init__(self, delays: Sequence[int]) -> None:
        self.delays = list(delays)

    def states(self, window: torch.Tensor, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        T, B = len(self.delays), tau.shape[1]
        listed = torch.as_tensor(self.delays, dtype=tau.dtype).repeat(B).expand(tau.shape[0], -1)
        return window.repeat_interleave(T, dim=1), listed

    def spread(self, u: torch.Tensor) -> torch.Tensor:
        T = len(self.delays)
        return u if T == 1 else u.repeat_interleave(T, dim=1)

    def mean(self, lam: torch.Tensor) -> torch.Tensor:
        T = len(self.delays)
        return lam if T == 1 else lam / T
