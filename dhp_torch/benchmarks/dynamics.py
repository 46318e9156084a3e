"""The nonlinear terms f(x(k), x(k−τ(k))) of the suite's plants (eq. (1)), at module level.

Each maps x, x_del of shape ``(batch, n)`` to ``(batch, n)``. They live here, not in lambdas, so
that a saved run records them as ``dhp_torch.benchmarks.dynamics:<name>`` and ``load()`` rebuilds
the plant (``trust=["dhp_torch.benchmarks.dynamics:<name>"]``).
"""

from __future__ import annotations

import torch


def pendulum_sin(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """Gravity beyond its linear part: [0, 0.1 (sin x1 − x1)], ``(batch, 2)``."""
    x1 = x[:, 0]
    return torch.stack((torch.zeros_like(x1), 0.1 * (torch.sin(x1) - x1)), dim=1)


def bilinear_cubic(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """A strong bilinear and cubic term: [0.6 x1 x2(k−τ), −0.5 x2³ + 0.8 x1 x2], ``(batch, 2)``."""
    x1, x2 = x.unbind(-1)
    return torch.stack((0.6 * x1 * x_del[:, 1], -0.5 * x2**3 + 0.8 * x1 * x2), dim=1)


def tanh_saturation(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """A restoring force that saturates: [0, −0.2 (tanh x1 − x1)]; x2 feels −0.2 tanh x1, ``(batch, 2)``."""
    x1 = x[:, 0]
    return torch.stack((torch.zeros_like(x1), -0.2 * (torch.tanh(x1) - x1)), dim=1)


def cubic_hardening(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """A hardening cubic on the first state: [−0.3 x1³, 0, …], ``(batch, n)``."""
    out = torch.zeros_like(x)
    out[:, 0] = -0.3 * x[:, 0] ** 3
    return out


def bilinear_delayed(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """Bilinear in the current and delayed states: [0.2 x2 x3(k−τ), 0, 0.2 x1 x2(k−τ)], ``(batch, 3)``."""
    x1, x2, _ = x.unbind(-1)
    zero = torch.zeros_like(x1)
    return torch.stack((0.2 * x2 * x_del[:, 2], zero, 0.2 * x1 * x_del[:, 1]), dim=1)


def tanh_chain(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """Saturating coupling along a chain: 0.1 tanh(x_{i+1}) into x_i, ``(batch, n)``."""
    out = torch.zeros_like(x)
    out[:, :-1] = 0.1 * (torch.tanh(x[:, 1:]) - x[:, 1:])
    return out
