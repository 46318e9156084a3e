"""One controller for a delay range whose critic has a linear part per delay (``algo.critic.per_delay``):
eq. (28) weighed over the delays.

A critic with a linear part per delay of the training schedule gives λ̂_i(z; τ), the costate of a plant
whose delay stays τ. An action that does not know τ(k) at run time then minimises the mean over the
delays of U + V̂_i(z(k+1); τ): each state is weighed under every one of the T delays (state-major),
its u(k) repeated for each, and λ̂ at the next states scaled by 1/T, so that one vector-Jacobian
product gives the mean. An action that knows τ(k) (``algo.action_delayed``, ``algo.action.per_delay``)
is weighed at each state's own τ(k), as the core does. A member of
:data:`dhp_torch.algorithms.adp.WEIGHINGS`; the per-delay linear parts themselves are the networks'
(:class:`~dhp_torch.models.networks.TanhNet`, ``delays``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from dhp_torch.algorithms.adp import WEIGHINGS, Weighing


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
