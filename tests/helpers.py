"""Test helpers: plants and networks with known answers."""

from __future__ import annotations

import torch

from dhp_torch.networks import ModelNet
from dhp_torch.plants import DelayedLinearPlant

A_KA = [[0.0, 1.0], [-1.0, 1.0]]  # Example 1's A: not symmetric, so a transpose error shows
B_KA = [[0.0], [1.0]]


def known_answer_plant(**overrides) -> DelayedLinearPlant:
    """Ad = 0, F = 0, f = 0, γ² = 0 on a 2-state linear plant: DHP/HDP must reach the LQR."""
    kw = dict(
        A=A_KA,
        Ad=[[0.0, 0.0], [0.0, 0.0]],
        B=B_KA,
        uncertainty={"kind": "zero"},
        f="zero",
        x0=[1.0, -1.0],
        Q=[[1.0, 0.0], [0.0, 1.0]],
        R=[[1.0]],
        gamma2=0.0,
        horizon=100,
        box={"x": 1.5, "u": 3.0},
        name="known_answer",
    )
    kw.update(overrides)
    return DelayedLinearPlant(**kw)


def exact_linear_model(A: torch.Tensor, Ad: torch.Tensor, B: torch.Tensor, eps: float = 1e-4) -> ModelNet:
    """A ModelNet equal to x̂(k+1) = A x + Ad x_del + B u up to O(eps²): w = W/eps, v = eps·I, no bias."""
    n, m = B.shape
    net = ModelNet(n, m, hidden=2 * n + m, bias=False)
    with torch.no_grad():
        net.v.weight.copy_(eps * torch.eye(2 * n + m, dtype=torch.float64))
        net.w.weight.copy_(torch.cat((A, Ad, B), dim=1) / eps)
    net.requires_grad_(False)
    return net


def nan_nonlinearity(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """A user's f that returns NaN where x1 > 1 (a faulty plant, for the divergence path)."""
    return torch.where(x[:, :1] > 1.0, torch.nan, 0.0).expand_as(x)
