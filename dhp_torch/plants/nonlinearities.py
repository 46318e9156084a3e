"""Named choices for the nonlinear term f(x(k), x(k−τ(k))) of eq. (1).

``plant.f`` takes one of the names in :data:`NONLINEARITIES` or a dotted path
``package.module:function`` to a user function with the same signature.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import torch

from dhp_torch.config import ConfigError

Nonlinearity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def zero(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """f = 0: the plant of eq. (1) is linear with time-varying uncertainty (Example 1's default)."""
    return torch.zeros_like(x)


def example2(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """Example 2: f = [x2(k−τ)·x3(k−τ), 0, x1(k−τ)·sin(x2(k−τ))]ᵀ, ``(batch, 3)``."""
    x1, x2, x3 = x_del.unbind(-1)
    return torch.stack((x2 * x3, torch.zeros_like(x1), x1 * torch.sin(x2)), dim=-1)


NONLINEARITIES: dict[str, Nonlinearity] = {"zero": zero, "example2": example2}


def resolve(spec: str | None) -> Nonlinearity:
    """The function named by ``plant.f``."""
    if spec is None or spec in NONLINEARITIES:
        return NONLINEARITIES[spec or "zero"]
    if isinstance(spec, str) and ":" in spec:
        module, _, attr = spec.partition(":")
        try:
            fn = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError("plant.f", f"cannot import {spec!r}: {exc}") from exc
        if not callable(fn):
            raise ConfigError("plant.f", f"{spec!r} is not callable")
        return fn
    allowed = ", ".join(NONLINEARITIES) + ", or 'package.module:function'"
    raise ConfigError("plant.f", f"unknown option {spec!r}; allowed: {allowed}")
