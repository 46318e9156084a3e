"""Test helpers: plants and networks with known answers."""

from __future__ import annotations

import torch
from torch import nn

from dhp_torch.dynamics.sampling import BoxStates, StateBatch
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import DelayedLinearPlant
from dhp_torch.training.verify import VerifySettings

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


def assert_gauss_newton_is_jt_omega_j(net, X, T, omega, tau) -> None:
    """The LM's normal equations of a critic with a linear part (member 0, no offset) at (X, τ(k)): A =
    JᵀΩJ and the gradient JᵀΩr, J autograd's Jacobian of the LM's own forward pass, which must also be
    the network's forward pass."""
    from dhp_torch.models.lm import _features, _forward, _inputs, gauss_newton

    d = T.shape[-1]
    V = torch.cat((net.v, net.b), dim=1).detach()
    W = torch.cat((net.w, net.l), dim=1).detach()
    A, grad, _ = gauss_newton(net, X, T, omega, V, W, None, tau=tau)
    Xt, Phi = _inputs(net, X, tau), _features(net, X, tau)
    sizes = [V[0].numel(), W[0].numel()]

    def f(theta):
        v, w = torch.split(theta, sizes)
        return _forward(net, Xt, v.reshape(V.shape), w.reshape(W.shape), None, Phi)[2].reshape(-1)

    theta = torch.cat((V.reshape(-1), W.reshape(-1)))
    J, y = torch.autograd.functional.jacobian(f, theta), f(theta)
    torch.testing.assert_close(y.reshape(T.shape), net(X, tau), rtol=0, atol=1e-13)
    om = omega[0].repeat_interleave(d)  # one weight per output entry of a state
    torch.testing.assert_close(A[0], J.T @ (om[:, None] * J), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(grad[0], J.T @ (om * (y - T.reshape(-1))), rtol=1e-10, atol=1e-12)


__all__ = [
    "ActionNet",
    "CriticNet",
    "Quadratic",
    "assert_gauss_newton_is_jt_omega_j",
    "box_batch",
    "exact_linear_model",
    "linear_net",
]


def nan_nonlinearity(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """A user's f that returns NaN where x1 > 1 (a faulty plant, for the divergence path)."""
    return torch.where(x[..., :1] > 1.0, torch.nan, 0.0).expand_as(x)


FIXED_POINT = VerifySettings(keep="last")
"""Tests whose claim is the iteration's fixed point keep the last (verified) iterate, not the one of
least model cost over the verification set (the training default, ``verify.keep=best``)."""


def assert_refused_before_work(cfg, out_dir, key: str, problem: str) -> None:
    """``train.run(cfg)`` raises a ConfigError naming ``key`` with ``problem`` in its line, and writes
    nothing to ``out_dir`` (refused before identification)."""
    import pytest

    from dhp_torch import train
    from dhp_torch.config import ConfigError

    with pytest.raises(ConfigError) as info:
        train.run(cfg, out_dir=out_dir)
    assert info.value.key == key and problem in str(info.value)
    assert not list(out_dir.iterdir())


def train_and_load(cfg, out_dir):
    """``train.run(cfg)`` into ``out_dir``: the saved critic (member 0's networks.pt entry) and the run
    loaded back by the API, evaluated to a finite J (a tiny training may pass no verification)."""
    from dhp_torch import train
    from dhp_torch.api import load
    from dhp_torch.runs.checkpoint import load_networks

    train.run(cfg, out_dir=out_dir)
    critic = load_networks(out_dir / "networks.pt")[0]["critic"]
    agent = load(out_dir)
    assert torch.isfinite(
        torch.as_tensor(agent.evaluate(unverified=True).metrics["cost"])
    )  # tiny: unverified
    return critic, agent
