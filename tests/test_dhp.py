"""DHP: the VJP target against explicit Jacobians, and the LQR known answer."""

from __future__ import annotations

import control
import numpy as np
import pytest
import torch

from dhp_torch.algorithms.dhp import DHP
from dhp_torch.algorithms.hdp import HDP
from dhp_torch.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.trainer import ADPTrainer
from tests.helpers import exact_linear_model, known_answer_plant


def _random_nets(n=3, m=1, seed=0):
    torch.manual_seed(seed)
    return ModelNet(n, m, hidden=8), CriticNet(n, n, hidden=8), ActionNet(n, m, hidden=8)


@pytest.mark.parametrize("derivative", ["partial", "total"])
def test_critic_target_vjp_equals_explicit_jacobian_product(derivative):
    plant = known_answer_plant(
        A=np.eye(3).tolist(),
        Ad=np.zeros((3, 3)).tolist(),
        B=[[1.0], [0.0], [0.0]],
        x0=[1.0, 0.0, 0.0],
        Q=np.diag([1.0, 2.0, 3.0]).tolist(),
    )
    model, critic, action = _random_nets()
    algo = DHP(plant, derivative=derivative)
    x, x_del = torch.randn(7, 3, dtype=torch.float64), torch.randn(7, 3, dtype=torch.float64)
    target = algo.critic_target(critic, model, action, x, x_del)
    for r in range(7):
        xr, xdr = x[r], x_del[r]
        u_fixed = action(xr[None], xdr[None])[0].detach()

        def step(xv, xr=xr, xdr=xdr, u_fixed=u_fixed):
            u = u_fixed if derivative == "partial" else action(xv[None], xdr[None])[0]
            return model(xv[None], xdr[None], u[None])[0]

        J = torch.autograd.functional.jacobian(step, xr)  # ∂x̂(k+1)/∂x(k), (n, n)
        lam_next = critic(step(xr)[None])[0].detach()
        expected = 2 * plant.Q @ xr + J.T @ lam_next  # eq. (26)
        if derivative == "total":
            du = torch.autograd.functional.jacobian(lambda xv, xdr=xdr: action(xv[None], xdr[None])[0], xr)
            expected = expected + 2 * du.T @ plant.R @ u_fixed
        torch.testing.assert_close(target[r], expected.detach(), rtol=1e-10, atol=1e-12)


def test_action_target_is_eq_28_with_model_jacobian():
    plant = known_answer_plant()
    model, critic, action = _random_nets(n=2)
    algo = DHP(plant)
    x, x_del = torch.randn(5, 2, dtype=torch.float64), torch.randn(5, 2, dtype=torch.float64)
    u = action(x, x_del)
    target = algo.action_target(critic, model, x, x_del, u)
    for r in range(5):
        Bhat = torch.autograd.functional.jacobian(
            lambda uv, r=r: model(x[r][None], x_del[r][None], uv[None])[0], u[r].detach()
        )  # ∂x̂/∂u, (n, m)
        lam = critic(model(x[r][None], x_del[r][None], u[r][None].detach()))[0].detach()
        torch.testing.assert_close(target[r], -0.5 * torch.linalg.inv(plant.R) @ Bhat.T @ lam)


def _train_known_answer(algo_cls, tmp_path, i_max=20, **kw):
    plant = known_answer_plant()
    A, Ad, B = plant.nominal_linear()
    model = exact_linear_model(A, Ad, B)
    torch.manual_seed(0)
    algo = algo_cls(plant)
    critic = CriticNet(2, algo.critic_dim(2), hidden=8)
    action = ActionNet(2, 1, hidden=8)
    from dhp_torch.delays import ConstantDelay

    trainer = ADPTrainer(
        algo,
        plant,
        model,
        critic,
        action,
        ConstantDelay(0),
        torch.Generator().manual_seed(0),
        tmp_path,
        i_max=i_max,
        eps=1e-4,
        states=1024,
        batch_size=1024,
        action_epochs=150,
        progress=False,
        **kw,
    )
    result = trainer.run()
    K, P, _ = control.dlqr(A.numpy(), B.numpy(), plant.Q.numpy(), plant.R.numpy())
    g = torch.linspace(-1.2, 1.2, 13, dtype=torch.float64)
    xs = torch.cartesian_prod(g, g)
    return plant, algo, critic, action, result, torch.as_tensor(P), torch.as_tensor(np.asarray(K)), xs


def _rel(err: torch.Tensor, ref: torch.Tensor) -> float:
    return (err.norm() / ref.norm()).item()


# The known-answer tolerance, and why a wrong (26) or (28) cannot meet it.
TOL = 0.01


def _value_iteration(A, B, Q, R, mutant: str = "", iters: int = 300):
    """The DHP recursion of (26)/(28) on λ = 2Px, correct or with a sign / transpose error."""
    P = np.zeros_like(A)
    for _ in range(iters):
        # (28): (R + BᵀPB) u = −BᵀPA x  (sign error: +)
        try:
            K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        except np.linalg.LinAlgError:
            return np.full_like(P, np.nan)
        if mutant == "sign28":
            K = -K
        Acl = A - B @ K
        At = A if mutant == "transpose26" else A.T
        P = Q + (-1 if mutant == "sign26" else 1) * At @ P @ Acl  # (26)
        if not np.isfinite(P).all() or np.abs(P).max() > 1e8:
            return P
    return P


def test_tolerance_discriminates_sign_and_transpose_errors():
    A, B = np.array([[0.0, 1.0], [-1.0, 1.0]]), np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    P = _value_iteration(A, B, Q, R)
    _, P_ref, _ = control.dlqr(A, B, Q, R)
    assert np.abs(P - P_ref).max() < 1e-9
    for mutant in ("sign26", "transpose26", "sign28"):
        Pm = _value_iteration(A, B, Q, R, mutant)
        assert not np.isfinite(Pm).all() or np.linalg.norm(Pm - P_ref) / np.linalg.norm(P_ref) > 5 * TOL


@pytest.mark.parametrize("algo_cls", [DHP, HDP], ids=["dhp", "hdp"])
def test_known_answer_lqr(tmp_path, algo_cls):
    """Ad = 0, F = 0, f = 0, γ² = 0: λ̂ → 2Px (DHP) or V̂ → xᵀPx (HDP) and û → −Kx."""
    plant, algo, critic, action, result, P, K, xs = _train_known_answer(algo_cls, tmp_path)
    assert not result.diverged
    with torch.no_grad():
        u_hat = action(xs, torch.randn_like(xs))  # Ad = 0: the action must ignore x(k−τ)
        assert _rel(u_hat - (-xs @ K.T), xs @ K.T) < TOL
    if algo_cls is DHP:
        with torch.no_grad():
            assert _rel(critic(xs) - 2 * xs @ P, 2 * xs @ P) < TOL
    else:
        V_ref = ((xs @ P) * xs).sum(-1)
        assert _rel(algo.value(critic, xs) - V_ref, V_ref) < TOL
        assert _rel(algo.costate(critic, xs) - 2 * xs @ P, 2 * xs @ P) < TOL
    V_lqr = (plant.x0 @ P @ plant.x0).item()
    assert abs(result.iterations[-1].V_true - V_lqr) < TOL * V_lqr
