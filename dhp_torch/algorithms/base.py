"""The interface every controller implements, and its config builder."""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch
from omegaconf import DictConfig

from dhp_torch.config import instantiate_checked
from dhp_torch.delays import DelaySchedule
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
    ``info()``: gains and bounds for metrics.json.
    """

    name: str = "controller"
    history_len: int = 0

    @abstractmethod
    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        """u(k), ``(batch, m)``."""

    def info(self) -> dict:
        """JSON-ready facts about the law (gain, bound, …) for metrics.json."""
        return {}


def build_controller(cfg: DictConfig, plant: Plant, delay: DelaySchedule) -> Controller:
    """Instantiate a ``controller/`` config; plant and evaluation delay are passed at the call site."""
    return instantiate_checked(cfg, "controller", plant=plant, delay=delay)
