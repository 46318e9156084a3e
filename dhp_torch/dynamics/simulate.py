"""Closed-loop simulation: plant × controller × delay schedule × horizon, batched over histories."""

from __future__ import annotations

import sys
import types
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller, Policy, as_controller, control
from dhp_torch.config import affordable, integer, vector
from dhp_torch.core.divergence import DIVERGENCE_LIMIT  # re-exported: the plants' checks share it
from dhp_torch.core.metrics import costs, summarize
from dhp_torch.dynamics.builders import make_delay
from dhp_torch.dynamics.delays import DelaySchedule, HistoryBuffer
from dhp_torch.plants import Plant


@dataclass
class Trajectory:
    """One closed-loop run per batch member.

    Attributes
    ----------
    x : (batch, N+1, n)
        x(0) … x(N); after divergence the remaining states are NaN.
    u : (batch, N, m)
        u(0) … u(N−1).
    x_del : (batch, N, n)
        x(k−τ(k)) as the plant saw it, from φ where k−τ < 0.
    tau : (N,)
        τ(0) … τ(N−1), shared by the batch.
    diverged : (batch,)
        True where a state became non-finite or exceeded the divergence limit (:func:`divergence_limit`).
    """

    x: torch.Tensor
    u: torch.Tensor
    x_del: torch.Tensor
    tau: np.ndarray
    diverged: torch.Tensor

    def metrics(self, plant: Plant, member: int = 0) -> dict:
        """Settling time, e_ss, J, diverged, horizon of one batch member (:func:`metrics.summarize`)."""
        return summarize(
            self.x[member].cpu().numpy(),
            self.u[member].cpu().numpy(),
            self.x_del[member].cpu().numpy(),
            plant.Q.cpu().numpy(),
            plant.R.cpu().numpy(),
            plant.gamma2,
            bool(self.diverged[member]),
        )

    def cost(self, plant: Plant, member: int = 0) -> float | None:
        """J of eq. (2) over the horizon for one batch member; ``None`` if it diverged."""
        return self.metrics(plant, member)["cost"]

    def costs(self, plant: Plant) -> list[float | None]:
        """:meth:`cost` of every batch member at once (the same numbers)."""
        J = costs(
            self.x.cpu().numpy(),
            self.u.cpu().numpy(),
            self.x_del.cpu().numpy(),
            plant.Q.cpu().numpy(),
            plant.R.cpu().numpy(),
            plant.gamma2,
        )
        ok = np.isfinite(J) & ~self.diverged.cpu().numpy()
        return [float(v) if good else None for v, good in zip(J, ok, strict=True)]


def simulate(
    plant: Plant,
    controller: Controller | Policy,
    delay: DelaySchedule | int,
    horizon: int | None = None,
    phi: torch.Tensor | None = None,
    *,
    x0: Sequence[float] | torch.Tensor | None = None,
    history: Sequence | torch.Tensor | None = None,
) -> Trajectory:
    """Run the closed loop of eq. (1) under u(k) = controller(k, x(k−τ(k)), window) for ``horizon`` steps.

    x(k+1) = plant.step(x(k), x(k−τ(k)), u(k), k) for k = 0 … N−1, from the initial history φ(s),
    −b ≤ s ≤ 0 (Section 2); a state that becomes non-finite or exceeds the divergence limit
    (:func:`divergence_limit`: 1e6 × ‖φ‖∞, at most 1e6) ends its trajectory (NaN from there, ``diverged``).

    Parameters
    ----------
    plant
        The plant (:func:`dhp_torch.make_plant`, :func:`dhp_torch.linear_plant`).
    controller
        A :class:`Controller` (e.g. ``agent.controller``) or a plain function ``u = policy(k, x, x_del)``
        of x(k), x(k−τ(k)) ``(batch, n)`` returning ``(batch, m)``, ``(m,)`` or a scalar
        (:class:`~dhp_torch.algorithms.base.PolicyFunction`).
    delay
        τ(k): a :class:`DelaySchedule` or an int τ (constant).
    horizon
        N; default the plant's horizon.
    phi
        ``(batch, L, n)`` initial histories, newest first, L ≥ max(b, controller.history_len) + 1;
        default the plant's own φ (batch 1).
    x0
        Instead of ``phi``: start from φ(s) = x0 for every s (batch 1).
    history
        Instead of ``phi``: the states φ(−L+1) … φ(0), oldest first, as ``plant.history`` takes them.

    Returns
    -------
    Trajectory
        x ``(batch, N+1, n)``, u ``(batch, N, m)``, x(k−τ(k)), τ(k) and the divergence flags;
        :meth:`Trajectory.metrics` gives t_s, e_ss and J of eq. (2).
    """
    controller = as_controller(controller, plant.m)
    if not isinstance(delay, DelaySchedule):
        delay = make_delay(delay, plant)
    N = plant.horizon if horizon is None else integer(horizon, "horizon", minimum=0)
    if horizon is not None:
        affordable((N + 1) * (2 * plant.n + plant.m), "horizon", f"a trajectory of {N} steps")
    L = max(delay.bound, controller.history_len) + 1
    if sum(v is not None for v in (phi, x0, history)) > 1:
        raise ValueError("give at most one of phi, x0 and history")
    if x0 is not None:
        x0 = vector(x0, "x0", plant.n).reshape(1, 1, plant.n)
        phi = x0.expand(1, L, plant.n).clone()
    if history is not None:
        h = torch.as_tensor(history, dtype=torch.float64)
        if h.ndim != 2 or h.shape[0] < L or h.shape[1] != plant.n:
            shape = tuple(h.shape)
            raise ValueError(f"history must hold ≥ {L} states of n={plant.n} (oldest first), got {shape}")
        phi = h.flip(0)[:L].unsqueeze(0)
    if phi is None:
        phi = plant.initial_history(L - 1).unsqueeze(0)
    if phi.ndim != 3 or phi.shape[1] < L or phi.shape[2] != plant.n:
        raise ValueError(f"phi must be (batch, ≥{L}, {plant.n}), got {tuple(phi.shape)}")
    buf = HistoryBuffer(phi[:, :L])
    batch = phi.shape[0]
    xs = torch.full((batch, N + 1, plant.n), float("nan"), dtype=phi.dtype)
    us = torch.full((batch, N, plant.m), float("nan"), dtype=phi.dtype)
    xds = torch.full((batch, N, plant.n), float("nan"), dtype=phi.dtype)
    taus = delay.sequence(N)
    xs[:, 0] = buf.current()
    limit = divergence_limit(phi[:, :L])
    diverged = ~_bounded(buf.current(), limit)
    with torch.no_grad():
        for k in range(N):
            if bool(diverged.all()):
                break
            x_del = buf.delayed(int(taus[k]))
            u = _action(controller, k, x_del, buf.window, plant.m, int(taus[k]))
            x_next = plant.step(buf.current(), x_del, u, torch.full((batch,), k))
            diverged |= ~_bounded(x_next, limit)
            x_next = torch.where(diverged.unsqueeze(-1), torch.nan, x_next)
            us[:, k], xds[:, k], xs[:, k + 1] = u, x_del, x_next
            buf.push(x_next)
    return Trajectory(x=xs, u=us, x_del=xds, tau=taus, diverged=diverged)


def _action(
    controller: Controller, k: int, x_del: torch.Tensor, window: torch.Tensor, m: int, tau: int
) -> torch.Tensor:
    """u(k) of ``controller``, checked to be a ``(batch, m)`` tensor (a policy returning None is named);
    a controller that ``reads_delay`` is given τ(k) too."""
    name = getattr(controller, "name", type(controller).__name__)
    try:
        u = control(controller, k, x_del, window, tau)
    except (RuntimeError, TypeError) as exc:  # torch.as_tensor of what a plain policy returned
        if not any(words in str(exc) for words in ("Could not infer dtype", "must be real number")):
            raise
        raise ValueError(f"controller {name} returned no numbers at k={k} ({exc})") from None
    batch = window.shape[0]
    if not isinstance(u, torch.Tensor) or tuple(u.shape) != (batch, m):
        got = type(u).__name__ if not isinstance(u, torch.Tensor) else f"shape {tuple(u.shape)}"
        raise ValueError(f"controller {name} must return u(k) of shape ({batch}, {m}) at k={k}, got {got}")
    return u


def divergence_limit(phi: torch.Tensor) -> torch.Tensor:
    """Per initial history ``(batch, L, n)``: the magnitude beyond which its run has diverged,
    :data:`DIVERGENCE_LIMIT` × ‖φ‖∞ relative to the start's scale, at most :data:`DIVERGENCE_LIMIT` itself
    (a start of scale 1e-3 diverges at 1e3; for ‖φ‖∞ ≥ 1, as the paper's examples, the limit is 1e6).
    A zero history keeps the absolute limit."""
    scale = phi.abs().flatten(1).amax(-1)
    return DIVERGENCE_LIMIT * torch.where(scale > 0, scale.clamp(max=1.0), torch.ones_like(scale))


def _bounded(x: torch.Tensor, limit: torch.Tensor) -> torch.Tensor:
    return torch.isfinite(x).all(-1) & (x.abs() <= limit.unsqueeze(-1)).all(-1)


class _CallableModule(types.ModuleType):
    """Once imported, ``dhp_torch.dynamics.simulate`` (the package's attribute) is this module, not its
    function:
    calling the module calls :func:`simulate`, so that ``from dhp_torch import simulate`` always runs."""

    def __call__(self, *args, **kwargs) -> Trajectory:
        return simulate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
