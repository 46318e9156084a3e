"""DHP and HDP targets: VJPs against explicit Jacobians, and the delay-augmented LQR as a fixed point.

Every known answer here has the features on that the claim is about: Example 1's nominal linear part
with Ad ≠ 0, γ² = 0.1 and τ > 0. On it the exact value of the window view is

    V(z) = zᵀP_z z − γ² Σ_{j=1}^{τ} x(k−j)ᵀx(k−j),   λ = ∂V/∂z = 2P_z z − 2γ² S z,

with P_z the augmented LQR's Riccati solution (its stage weight Q − γ²I telescopes the −γ² term of
eq. (2)) and S the selector of the history blocks 1 … τ; the optimal action is the LQR's u = −K z.
"""

from __future__ import annotations

import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.dhp import DHP
from dhp_torch.algorithms.hdp import HDP
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.dynamics.sampling import StateBatch
from dhp_torch.dynamics.state import delayed
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet
from tests.helpers import Quadratic, box_batch, exact_linear_model, known_answer_plant, linear_net


def _random_nets(view, critic_dim, m=1, n=2, seed=0):
    torch.manual_seed(seed)
    return (
        ModelNet(n, m, hidden=8),
        CriticNet(view.critic_in, critic_dim, hidden=8),
        ActionNet(view.action_in, m),
    )


def _augmented_answer(tau: int):
    """(plant, delay, model, LQR, N) with N = P_z − γ²S: V(z) = zᵀNz, λ = 2Nz."""
    plant = known_answer_plant()
    delay = ConstantDelay(tau)
    lqr = AugmentedLQR(plant, delay)
    n = plant.n
    S = torch.zeros_like(lqr.P)
    S[n:, n:] = torch.eye(n * tau, dtype=torch.float64)
    return plant, delay, exact_linear_model(*plant.nominal_linear()), lqr, lqr.P - plant.gamma2 * S


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a - b).norm() / b.norm()).item()


# ------------------------------------------------------------------ the targets as formulas
@pytest.mark.parametrize("state", ["current", "window"])
@pytest.mark.parametrize("derivative", ["partial", "total"])
def test_critic_target_vjp_equals_explicit_jacobian_product(state, derivative):
    """λ_{i+1} = ∂U/∂f + (∂f(k+1)/∂f(k))ᵀ λ̂_i(f(k+1)) per state, with explicit Jacobians (eq. (26))."""
    plant = known_answer_plant(Q=[[1.0, 0.2], [0.2, 2.0]])
    delay = RandomDelay(0, 2, seed=1)  # τ(k) = 0 too: then x(k−τ) is x(k)
    algo = DHP(plant, delay, state=state, derivative=derivative)
    model, critic, action = _random_nets(algo.view, algo.critic_dim)
    batch = box_batch(plant, delay, algo.window_len, count=9, seed=3)
    target = algo.critic_target(critic, model, action, batch)[0]
    view = algo.view
    for r in range(batch.count):
        window, tau = batch.window[0, r], batch.tau[0, r]
        u_fixed = action(view.action_input(window, delayed(window, tau))).detach()

        def U_and_next(w, window=window, tau=tau, u_fixed=u_fixed):
            x, x_del = w[0], delayed(w, tau)
            u = u_fixed if derivative == "partial" else action(view.action_input(w, x_del))
            x_next = model(x, x_del, u)
            return plant.cost_terms(x, u, x_del), view.critic_input(torch.cat((x_next[None], w[:-1])))

        dU = torch.autograd.functional.jacobian(lambda w: U_and_next(w)[0], window)  # (L, n)
        J = torch.autograd.functional.jacobian(lambda w: U_and_next(w)[1], window)  # (f, L, n)
        lam_next = critic(U_and_next(window)[1]).detach()
        expected = view.critic_input(dU + torch.einsum("f,fln->ln", lam_next, J))
        torch.testing.assert_close(target[r], expected.detach(), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("state", ["current", "window"])
def test_action_target_is_eq_28_with_model_jacobian(state):
    plant = known_answer_plant()
    delay = ConstantDelay(2)
    algo = DHP(plant, delay, state=state)
    model, critic, action = _random_nets(algo.view, algo.critic_dim)
    batch = box_batch(plant, delay, algo.window_len, count=5)
    u = action(algo.view.action_input(batch.window, batch.x_del))
    target = algo.action_target(critic, model, batch, u)[0]
    for r in range(5):
        x, x_del, ur = batch.x[0, r], batch.x_del[0, r], u[0, r].detach()
        Bhat = torch.autograd.functional.jacobian(
            lambda uv, x=x, x_del=x_del: model(x, x_del, uv), ur
        )  # (n, m)
        window_next = torch.cat((model(x, x_del, ur)[None], batch.window[0, r, :-1]))
        lam = critic(algo.view.critic_input(window_next)).detach()[: plant.n]  # the block of x(k+1)
        torch.testing.assert_close(target[r], -0.5 * torch.linalg.inv(plant.R) @ Bhat.T @ lam)


# ------------------------------------------------------------------ the LQR as their fixed point
def _fixed_point_residuals(algo_cls, tau: int) -> tuple[float, float]:
    """‖target(λ*, u*) − λ*‖ and ‖u_target − u*‖ (relative) at the exact augmented-LQR answer."""
    plant, delay, model, lqr, N = _augmented_answer(tau)
    algo = algo_cls(plant, delay, state="window")
    critic = linear_net(CriticNet, 2 * N) if algo_cls is DHP else Quadratic(N)
    action = linear_net(ActionNet, -lqr.K)
    batch = box_batch(plant, delay, algo.window_len, count=64)
    z = algo.view.critic_input(batch.window)
    exact = z @ (2 * N).T if algo_cls is DHP else ((z @ N) * z).sum(-1, keepdim=True)
    target = algo.critic_target(critic, model, action, batch)
    u = action(algo.view.action_input(batch.window, batch.x_del))
    u_target = algo.action_target(critic, model, batch, u)
    return _rel(target, exact), _rel(u_target, -z @ lqr.K.T)


@pytest.mark.parametrize("algo_cls", [DHP, HDP], ids=["dhp", "hdp"])
@pytest.mark.parametrize("tau", [2, 4])
def test_augmented_lqr_is_the_fixed_point_of_the_window_targets(algo_cls, tau):
    """(26)/(12) and (28) in the window view map the exact answer onto itself."""
    critic_residual, action_residual = _fixed_point_residuals(algo_cls, tau)
    assert critic_residual < 1e-6 and action_residual < 1e-6


MUTANTS = {
    "sign of U": lambda monkeypatch, algo, plant: monkeypatch.setattr(
        algo, "stage_cost", lambda x, u, xd: -plant.cost_terms(x, u, xd)
    ),
    "dropped −γ² block": lambda monkeypatch, algo, plant: monkeypatch.setattr(
        algo, "stage_cost", lambda x, u, xd: plant.cost_terms(x, u, xd) + plant.gamma2 * (xd * xd).sum(-1)
    ),
    "x(k−τ) from block τ−1": lambda monkeypatch, algo, plant: monkeypatch.setattr(
        "dhp_torch.algorithms.adp.delayed", lambda w, tau: delayed(w, tau - 1)
    ),
    "window not shifted": lambda monkeypatch, algo, plant: monkeypatch.setattr(
        "dhp_torch.algorithms.adp.shift", lambda w, x: torch.cat((x.unsqueeze(-2), w[..., 1:, :]), dim=-2)
    ),
    "sign of (28)": lambda monkeypatch, algo, plant: monkeypatch.setattr(algo, "R_inv", -algo.R_inv),
}


@pytest.mark.parametrize("mutant", MUTANTS)
@pytest.mark.parametrize("algo_cls", [DHP, HDP], ids=["dhp", "hdp"])
def test_mutants_of_the_targets_break_the_fixed_point(monkeypatch, algo_cls, mutant):
    """The known answer above fails for every mutant patched into the package's own target code."""
    real_init = algo_cls.__init__

    def patched_init(self, plant, *args, **kw):
        real_init(self, plant, *args, **kw)
        MUTANTS[mutant](monkeypatch, self, plant)

    monkeypatch.setattr(algo_cls, "__init__", patched_init)
    critic_residual, action_residual = _fixed_point_residuals(algo_cls, 2)
    assert max(critic_residual, action_residual) > 1e-2


# ------------------------------------------------------------------ deployment reads x(k−τ) and the window
@pytest.mark.parametrize("state", ["current", "window"])
def test_deployed_network_controller_is_the_lqr_it_represents(state, monkeypatch):
    """An action network holding the LQR's gain, deployed through NetworkController and the simulator,
    costs exactly the LQR's J; fed zeros instead of x(k−τ) (or the window's history) it does not."""
    from dhp_torch.dynamics.simulate import simulate
    from dhp_torch.dynamics.state import CurrentState, WindowState
    from dhp_torch.runs.checkpoint import NetworkController

    tau = 1 if state == "current" else 3  # τ = 1: z = [x(k), x(k−1)] is the paper's action input
    plant, delay, _, lqr, _ = _augmented_answer(tau)
    view = CurrentState(2) if state == "current" else WindowState(2, tau)
    controller = NetworkController(linear_net(ActionNet, -lqr.K), view)
    phi = plant.initial_history(tau).unsqueeze(0)
    J_lqr = lqr.value(phi).item()
    assert simulate(plant, controller, delay).cost(plant) == pytest.approx(J_lqr, rel=1e-6)
    real = type(view).action_input
    monkeypatch.setattr(
        type(view), "action_input", lambda self, w, x_del: real(self, _keep_current(w), 0 * x_del)
    )
    assert simulate(plant, controller, delay).cost(plant) != pytest.approx(J_lqr, rel=1e-2)


def _keep_current(window: torch.Tensor) -> torch.Tensor:
    """The window with its history zeroed (x(k) kept): a controller blind to the delay."""
    out = torch.zeros_like(window)
    out[..., 0, :] = window[..., 0, :]
    return out


def test_state_batch_gathers_the_delayed_state():
    window = torch.arange(2 * 3 * 4 * 2, dtype=torch.float64).reshape(2, 3, 4, 2)
    tau = torch.tensor([[0, 1, 3], [2, 2, 0]])
    batch = StateBatch(window, tau, torch.ones(2, 3, dtype=torch.float64))
    for e in range(2):
        for r in range(3):
            assert torch.equal(batch.x_del[e, r], window[e, r, tau[e, r]])
            assert torch.equal(batch.x[e, r], window[e, r, 0])
