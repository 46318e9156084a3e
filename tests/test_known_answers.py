"""Whole trainings that reach a known answer, with every feature on: Ad ≠ 0, γ² > 0, τ > 0.

The plant is Example 1's nominal linear part (F = 0, f = 0) with an exact linear model, so that the
answers are those of linear-quadratic theory (see tests/test_dhp.py for the formulas):

- window view: λ̂ → 2P_z z − 2γ²S z, V̂ → zᵀP_z z − γ²Σ_{j=1}^{τ} x(k−j)ᵀx(k−j), û → −K z (the
  augmented LQR); its J from x0 is the LQR's;
- paper view, box states (x(k−τ) independent of x(k)): λ̂ → 2P_free x, the delay-free DARE of
  (A, B, Q): the delay does not reach what is learned;
- paper view, trajectory states: the fixed point of the regression on the policy's own states
  (no closed form); a controller trained at τ = 1 is the better one at τ = 1, trained at τ = 3 at τ = 3.
"""

from __future__ import annotations

import control
import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.dhp import DHP
from dhp_torch.algorithms.hdp import HDP
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.models.networks import ActionNet, CriticNet
from dhp_torch.runs.checkpoint import NetworkController
from dhp_torch.training.trainer import ADPTrainer, TrainerSettings
from tests.helpers import FIXED_POINT, box_batch, exact_linear_model, known_answer_plant

TOL = 0.01


def _train(algo_cls, tau, state="current", hidden=8, plant=None, algo_kw=None, seed=0, **settings):
    plant = plant or known_answer_plant()
    delay = ConstantDelay(tau)
    torch.manual_seed(seed)
    algo = algo_cls(plant, delay, state=state, **(algo_kw or {}))
    critic = CriticNet(algo.view.critic_in, algo.critic_dim, hidden=hidden)
    action = ActionNet(algo.view.action_in, plant.m, hidden=hidden)
    model = exact_linear_model(*plant.nominal_linear())
    # the fits to full precision (an exact Gauss–Newton matrix, 30 iterations): the claims are about
    # the fixed point of the iteration, not about a cheap solver
    exact = {"fit_iterations": 30, "gn_states": 10**9}
    # box states unless a test asks for others: for the window view they cover z-space independently,
    # for the paper's view they are what makes it learn the delay-free solution (a claim tested below)
    # true_rollout=True where a claim compares J on the plant (V_true, a diagnostic off by default that
    # no decision of the loop reads: the same iterates without it, tests/test_trust2_oracle.py)
    base = {"i_max": 30, "eps": 1e-4, "progress": False, "sampling": "box"}
    s = TrainerSettings(**{**base, **exact, **settings})
    trainer = ADPTrainer(
        algo, plant, model, critic, action, delay, torch.Generator().manual_seed(seed), s, verify=FIXED_POINT
    )
    return plant, delay, algo, critic, action, trainer.run()


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a - b).norm() / b.norm()).item()


@pytest.mark.parametrize(
    ("algo_cls", "tau", "hidden", "relaxed"),
    [(DHP, 2, 8, {}), (DHP, 4, 16, {}), (HDP, 2, 24, {}), (DHP, 2, 8, {"relaxation": 0.7, "i_max": 60})],
    ids=["DHP-2-8", "DHP-4-16", "HDP-2-24", "DHP-2-8-relaxed"],
)
def test_window_training_reaches_the_augmented_lqr(algo_cls, tau, hidden, relaxed):
    """λ̂ (or V̂) within 1 % of the exact window value, û within 1 % of −Kz, J within 1 % of the LQR's.

    The critic needs as many hidden units as the rank of the map it must represent: n(b+1) = 10 at
    τ = 4, hence 16 there; HDP's quadratic value in 6 inputs needs 24. The relaxed iteration
    (``trainer.relaxation`` β = 0.7: critic_{i+1} fitted to β·T(λ̂_i) + (1 − β)·λ̂_i) has the same
    fixed point, reached in more iterations.
    """
    plant, delay, algo, critic, action, result = _train(
        algo_cls, tau, "window", hidden, true_rollout=True, **relaxed
    )
    assert result.status == "converged"
    lqr = AugmentedLQR(plant, delay)
    batch = box_batch(plant, delay, algo.window_len, count=512, seed=5)
    z = algo.view.critic_input(batch.window)
    S = torch.zeros_like(lqr.P)
    S[plant.n :, plant.n :] = torch.eye(plant.n * tau, dtype=torch.float64)
    N = lqr.P - plant.gamma2 * S
    with torch.no_grad():
        assert _rel(action(z), -z @ lqr.K.T) < TOL
    lam = critic(z).detach() if algo_cls is DHP else algo.costate(critic, z)
    assert _rel(lam, 2 * z @ N) < TOL
    assert _rel(lam, 2 * z @ lqr.P) > 0.05  # the −2γ²S z shift is part of the answer
    if algo_cls is HDP:
        assert _rel(algo.value(critic, z), ((z @ N) * z).sum(-1)) < TOL
    J_lqr = lqr.value(plant.initial_history(tau).unsqueeze(0)).item()
    assert abs(result.iterations[-1].V_true - J_lqr) < TOL * J_lqr


def _free_riccati(plant) -> torch.Tensor:
    A, _, B = plant.nominal_linear()
    return torch.as_tensor(control.dlqr(A.numpy(), B.numpy(), plant.Q.numpy(), plant.R.numpy())[1])


def test_paper_view_on_box_states_learns_the_delay_free_riccati():
    """x(k−τ) independent of x(k): the paper's critic regresses the delay away, λ̂ → 2 P_free x."""
    plant, delay, algo, critic, _, result = _train(DHP, 2, states=16384)
    assert result.status == "converged"
    x = box_batch(plant, delay, algo.window_len, count=512, seed=5).x[0]
    lam = critic(x).detach()
    assert _rel(lam, 2 * x @ _free_riccati(plant)) < TOL  # measured 0.9 %
    lqr = AugmentedLQR(plant, delay)
    assert _rel(lam, 2 * x @ lqr.P[: plant.n, : plant.n]) > 0.05  # not the delay-aware x-block


def test_hdp_offset_removes_the_constant_the_anchored_critic_cannot_hold():
    """The paper's HDP on box states: its target holds a constant per step (−γ²E‖x(k−τ)‖² and the
    x(k−τ)-variance of the rest) that V̂(0) = 0 cannot represent; the free fit offset (relative value
    iteration) takes it, and V̂ approaches xᵀP_free x; without it V̂ is distorted and does not settle."""
    plant = known_answer_plant(gamma2=0.5)  # a large constant: γ² E‖x(k−τ)‖² = 0.75 per step
    errors = {}
    for offset in (True, False):
        _, delay, algo, critic, _, result = _train(
            HDP, 2, plant=plant, algo_kw={"offset": offset}, states=4096
        )
        x = box_batch(plant, delay, algo.window_len, count=512, seed=5).x[0]
        errors[offset] = (_rel(algo.costate(critic, x), 2 * x @ _free_riccati(plant)), result.status)
    assert errors[True][0] < 0.15 and errors[True][1] == "converged"  # measured 10.6 %: sampling noise
    assert errors[False][0] > 0.25  # measured 31 %, still moving at i_max


def _mean_cost(plant, controller, tau: int) -> float:
    """J averaged over constant histories φ = x0, x0 on a grid of the box."""
    g = torch.linspace(-1.2, 1.2, 7, dtype=torch.float64)
    x0 = torch.cartesian_prod(g, g)
    x0 = x0[x0.abs().sum(-1) > 0]
    traj = simulate(plant, controller, ConstantDelay(tau), phi=x0[:, None, :].expand(-1, tau + 1, 2))
    return sum(traj.cost(plant, j) for j in range(len(x0))) / len(x0)


def test_paper_view_on_trajectory_states_learns_its_training_delay():
    """Algorithm 1's states: the controller trained at τ = 3 is the better one at τ = 3, and the one
    trained at τ = 1 at least as good at τ = 1 (on box states both learn the same delay-free answer).

    The paper's critic is not Markov in x(k): its fixed point depends on the states its own policy
    visits, and at τ = 3 the iteration does not settle within 30 iterations (the relative change
    stays near 1 %); the margins are measured, not guaranteed by theory.
    """
    trained = {}
    for tau in (1, 3):
        plant, _, algo, _, action, _ = _train(DHP, tau, sampling="trajectory", states=4096)
        trained[tau] = NetworkController(action, algo.view)
    J = {(t, e): _mean_cost(plant, trained[t], e) for t in (1, 3) for e in (1, 3)}
    assert J[3, 3] < 0.97 * J[1, 3]  # measured 3.46 against 3.64
    assert J[1, 1] < J[3, 1]  # measured 3.25 against 3.29


@pytest.mark.parametrize("criterion", ["relative", "absolute"])
def test_converged_is_reported_when_the_change_falls_below_eps(criterion):
    eps = 1e-3 if criterion == "relative" else 1e-2
    *_, result = _train(DHP, 2, "window", criterion=criterion, eps=eps, i_max=40)
    changes = [r.relative_change if criterion == "relative" else r.change for r in result.iterations]
    assert result.status == "converged"
    assert changes[-1] < eps and all(c >= eps for c in changes[:-1])  # stopped at the first one below
    *_, result = _train(DHP, 2, "window", criterion=criterion, eps=eps, i_max=3)
    assert result.status == "stopped_at_i_max" and len(result.iterations) == 3
