"""Test helpers: plants and networks with known answers."""

from __future__ import annotations

import torch
from torch import nn

from dhp_torch.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import DelayedLinearPlant
from dhp_torch.sampling import BoxStates, StateBatch
from dhp_torch.verify import VerifySettings

A_KA = [[0.0, 1.0], [-1.0, 1.0]]  # Example 1's A: not symmetric, so a transpose error shows
AD_KA = [[0.3, 0.2], [0.2, 0.3]]  # Example 1's Ad
B_KA = [[0.0], [1.0]]


def known_answer_plant(**overrides) -> DelayedLinearPlant:
    """Example 1's nominal linear part: Ad ≠ 0, γ² = 0.1, F = 0, f = 0 (the augmented LQR is exact)."""
    kw = dict(
        A=A_KA,
        Ad=AD_KA,
        B=B_KA,
        uncertainty={"kind": "zero"},
        f="zero",
        x0=[1.0, -1.0],
        Q=[[1.0, 0.0], [0.0, 1.0]],
        R=[[1.0]],
        gamma2=0.1,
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
        net.v.copy_(eps * torch.eye(2 * n + m, dtype=torch.float64))
        net.w.copy_((torch.cat((A, Ad, B), dim=1) / eps).T)
    net.requires_grad_(False)
    return net


def linear_net(cls: type, M: torch.Tensor, eps: float = 1e-4):
    """A CriticNet or ActionNet equal to f ↦ M f up to O(eps²) (bias-free, v = eps·I, w = Mᵀ/eps)."""
    out_dim, in_dim = M.shape
    net = cls(in_dim, out_dim, hidden=in_dim, bias=False)
    with torch.no_grad():
        net.v.copy_(eps * torch.eye(in_dim, dtype=torch.float64))
        net.w.copy_(M.T / eps)
    return net.requires_grad_(False)


class Quadratic(nn.Module):
    """V(f) = fᵀ N f as a critic ``(..., d)`` → ``(..., 1)`` (HDP's exact value on a linear plant)."""

    def __init__(self, N: torch.Tensor) -> None:
        super().__init__()
        self.N = N

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return ((f @ self.N) * f).sum(-1, keepdim=True)


def box_batch(plant, delay, L: int, count: int = 64, seed: int = 0, scale: float = 0.8) -> StateBatch:
    """Windows with independent entries in the box (members = 1)."""
    return BoxStates(plant.box_x, L, delay, count, [torch.Generator().manual_seed(seed)], scale).draw()


__all__ = ["ActionNet", "CriticNet", "Quadratic", "box_batch", "exact_linear_model", "linear_net"]


def nan_nonlinearity(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """A user's f that returns NaN where x1 > 1 (a faulty plant, for the divergence path)."""
    return torch.where(x[..., :1] > 1.0, torch.nan, 0.0).expand_as(x)


FIXED_POINT = VerifySettings(keep="last")
"""Tests whose claim is the iteration's fixed point keep the last (verified) iterate, not the one of
least model cost over the verification set (the training default, ``verify.keep=best``)."""
