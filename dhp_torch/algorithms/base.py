"""The interface every controller implements, and its config builder."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import torch
from omegaconf import DictConfig

from dhp_torch.config import instantiate_checked
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.plants import Plant


class Controller(ABC):
    """A state-feedback law u(k) for a plant with state delay.

    Required
    --------
    ``__call__(k, x_del, window)`` → u(k) ``(batch, m)``, where ``x_del`` ``(batch, n)`` is
    x(k−τ(k)) and ``window`` ``(batch, L, n)`` holds x(k−j) at index j (newest first).

    Optional
    --------
    ``name``: the label in tables and metrics.json. ``history_len``: how many past states beyond
    x(k) the law reads (the augmented LQR reads τ); the simulator keeps at least that many.
    ``reads_delay``: ``True`` for a law scheduled on the delay itself; the simulator then calls
    ``__call__(k, x_del, window, tau=τ(k))`` with the step's delay as an int.
    ``info()``: gains and bounds for metrics.json.
    """

    name: str = "controller"
    history_len: int = 0
    reads_delay: bool = False

    @abstractmethod
    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        """u(k), ``(batch, m)``."""

    def info(self) -> dict:
        """JSON-ready facts about the law (gain, bound, …) for metrics.json."""
        return {}


def control(
    controller: Controller, k: int, x_del: torch.Tensor, window: torch.Tensor, tau: int
) -> torch.Tensor:
    """u(k) of ``controller``: ``controller(k, x_del, window)``, with ``tau=τ(k)`` for a law that
    ``reads_delay`` (every caller that runs a loop goes through here, so none withholds τ(k))."""
    if getattr(controller, "reads_delay", False):
        return controller(k, x_del, window, tau=int(tau))
    return controller(k, x_del, window)


Policy = Callable[[int, torch.Tensor, torch.Tensor], object]
"""A plain control law ``u = policy(k, x, x_del)``: x(k) and x(k−τ(k)) as ``(batch, n)`` tensors."""


class PolicyFunction(Controller):
    """A plain function ``u = policy(k, x, x_del)`` as a :class:`Controller`.

    The function gets the step k, x(k) and x(k−τ(k)) as ``(batch, n)`` float64 tensors (batch 1 for a
    single closed loop) and returns u(k) as anything :func:`torch.as_tensor` takes that has shape
    ``(batch, m)``, ``(m,)`` or is a scalar (m = 1): a tensor, a numpy array, a float. It reads no
    state older than x(k−τ(k)) (``history_len`` = 0), like the paper's action network, eq. (27).
    """

    def __init__(self, policy: Policy, m: int, name: str | None = None) -> None:
        if not callable(policy):
            raise TypeError(f"a policy must be callable as policy(k, x, x_del), got {policy!r}")
        self.policy, self.m = policy, m
        self.name = name or getattr(policy, "__name__", type(policy).__name__)

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        x = window[:, 0]
        u = torch.as_tensor(self.policy(k, x, x_del), dtype=x.dtype)
        batch = x.shape[0]
        if u.numel() == self.m:
            return u.reshape(1, self.m).expand(batch, self.m)
        if tuple(u.shape) != (batch, self.m):
            raise ValueError(
                f"policy {self.name} returned u of shape {tuple(u.shape)}; expected ({batch}, {self.m}) "
                f"or ({self.m},) for x of shape {tuple(x.shape)}"
            )
        return u


def as_controller(controller: Controller | Policy, m: int) -> Controller:
    """``controller`` itself if it is a :class:`Controller`, else a plain ``policy(k, x, x_del)``
    wrapped as :class:`PolicyFunction` (for a plant with m inputs)."""
    if isinstance(controller, Controller):
        return controller
    return PolicyFunction(controller, m)


def build_controller(cfg: DictConfig, plant: Plant, delay: DelaySchedule) -> Controller:
    """Instantiate a ``controller/`` config; plant and evaluation delay are passed at the call site."""
    return instantiate_checked(cfg, "controller", plant=plant, delay=delay)
