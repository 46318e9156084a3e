"""What DHP's critic learns (``algo.costate``): ∂V/∂z(k), or ∂V/∂x(k) with or without x(k)'s later use.

``current`` in the window view: the critic reads z(k) and learns ∂V/∂x(k) towards eq. (26) as printed.
``lookahead``: ∂V/∂x(k) with x(k)'s later use as a delayed state.

Eq. (26) as printed leaves out that x(k) is the delayed state x(m−τ) of step m = k + τ(k): it enters
U(m) as −γ² x(k)ᵀx(k) and x(m+1) through the model's delayed input. The look-ahead target adds both,
read from a τ(k)-step rollout of u_i on the model. The claims: the target is that formula, state by
state under several delays at once (checked by hand on a linear plant, every feature on: Ad ≠ 0,
γ² > 0, τ ≥ 1 and τ = 0); in the window view its fixed point is block 0 of the augmented LQR's
costate, which a training reaches; a state whose look-ahead leaves the training region does not
count; wrong settings are refused in one line before any work; a run saves and loads.
"""

from __future__ import annotations

import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.dhp import DHP
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.models.networks import ActionNet, CriticNet
from tests.helpers import (
    assert_refused_before_work,
    box_batch,
    exact_linear_model,
    known_answer_plant,
    linear_net,
    train_and_load,
)
from tests.test_known_answers import _rel, _train


def _window_costate_block0(plant, tau: int) -> tuple[AugmentedLQR, torch.Tensor]:
    """The augmented LQR and M with ∂V/∂x(k) = M z: block 0 of λ = 2(P − γ²S) z, whose older blocks
    are zero in the first n columns (S holds only the older states), so M = 2 P[:, :n]ᵀ."""
    lqr = AugmentedLQR(plant, ConstantDelay(tau))
    return lqr, 2 * lqr.P[:, : plant.n].T


def _by_hand(plant, batch, M: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """2Qx + (A + [τ=0]Ad)ᵀ M x(k+1) + [τ ≥ 1](−2γ² x(k) + Adᵀ M x(m+1)), m = k + τ(k), on the linear
    plant with λ̂(x) = M x and u = K [x, x(k−τ)], each state rolled out under its own τ(k)."""
    A, Ad, B = plant.nominal_linear()
    Q, g2 = plant.Q, plant.gamma2
    out = []
    for w, tau in zip(batch.window[0], batch.tau[0].tolist(), strict=True):
        hist = list(w)  # hist[j] = x(k−j)
        x = hist[0]

        def step(h, tau=tau):  # x(j+1) from the window h of step j
            u = K @ torch.cat((h[0], h[tau]))
            return A @ h[0] + Ad @ h[tau] + B @ u

        x1 = step(hist)
        if tau == 0:
            out.append(2 * Q @ x + (A + Ad).T @ (M @ x1) - 2 * g2 * x)
            continue
        h = hist
        for _ in range(tau):
            h = [step(h), *h[:-1]]
        assert torch.equal(h[tau], x)  # x(k) is the delayed state of step m
        out.append(2 * Q @ x + A.T @ (M @ x1) - 2 * g2 * x + Ad.T @ (M @ step(h)))
    return torch.stack(out)


def test_the_target_is_the_formula_state_by_state_under_several_delays():
    plant = known_answer_plant()
    delay = RandomDelay(0, 3, seed=1)
    algo = DHP(plant, delay, costate="lookahead")  # the paper's view: λ̂(x(k)), û(x(k), x(k−τ(k)))
    g = torch.Generator().manual_seed(3)
    M = torch.rand(2, 2, generator=g, dtype=torch.float64) - 0.5
    K = torch.rand(1, 4, generator=g, dtype=torch.float64) - 0.5
    critic, action = linear_net(CriticNet, M), linear_net(ActionNet, K)
    batch = box_batch(plant, delay, algo.window_len, count=64, seed=2)
    assert set(batch.tau[0].tolist()) == {0, 1, 2, 3}
    model = exact_linear_model(*plant.nominal_linear())
    T = algo.critic_target(critic, model, action, batch)[0]
    want = _by_hand(plant, batch, M, K)
    assert _rel(T, want) < 1e-6
    # the later use is a real part of the answer, not a rounding of eq. (26)
    printed = DHP(plant, delay).critic_target(critic, model, action, batch)
    assert _rel(printed[0], want) > 0.05


@pytest.mark.parametrize("tau", [1, 2, 3])
def test_block0_of_the_augmented_lqr_is_its_fixed_point_in_the_window_view(tau):
    plant = known_answer_plant()
    lqr, M = _window_costate_block0(plant, tau)
    algo = DHP(plant, ConstantDelay(tau), state="window", costate="lookahead")
    assert algo.critic_dim == plant.n  # n outputs, not n(τ+1)
    critic, action = linear_net(CriticNet, M), linear_net(ActionNet, -lqr.K)
    batch = box_batch(plant, ConstantDelay(tau), algo.window_len, count=256, seed=1)
    z = algo.view.critic_input(batch.window)
    T = algo.critic_target(critic, exact_linear_model(*plant.nominal_linear()), action, batch)
    assert _rel(T, z @ M.T) < 1e-6


def test_a_window_training_reaches_block0_of_the_augmented_lqr():
    """λ̂ within 1 % of ∂V/∂x(k) of the exact window value, û within 1 % of −Kz, J within 1 %."""
    lookahead = {"costate": "lookahead"}  # V_true below: J on the plant
    *nets, result = _train(DHP, 2, "window", algo_kw=lookahead, true_rollout=True)
    plant, delay, algo, critic, action = nets
    assert result.status == "converged"
    lqr, M = _window_costate_block0(plant, 2)
    z = algo.view.critic_input(box_batch(plant, delay, algo.window_len, count=512, seed=5).window)
    with torch.no_grad():
        assert _rel(critic(z), z @ M.T) < 0.01
        assert _rel(action(z), -z @ lqr.K.T) < 0.01
    J_lqr = lqr.value(plant.initial_history(2).unsqueeze(0)).item()
    assert abs(result.iterations[-1].V_true - J_lqr) < 0.01 * J_lqr


def test_a_state_whose_look_ahead_leaves_the_region_does_not_count():
    """On an unstable plant (A = 1.6 I, u = 0 at i = 0) the look-ahead of τ = 3 steps leaves twice the box
    for states whose x̂(k+1) stays inside: the critic fit counts the states whose every look-ahead
    state is inside, and reach() is the largest |x| of x̂(k+1) … x̂(m+1)."""
    from dhp_torch.training.fit_step import FitStep
    from dhp_torch.training.members import MemberBook
    from dhp_torch.training.trainer import TrainerSettings
    from dhp_torch.training.verify import VerifySettings

    plant = known_answer_plant(A=[[1.6, 0.0], [0.0, 1.6]], Ad=[[0.1, 0.0], [0.0, 0.1]])
    delay = ConstantDelay(3)
    algo = DHP(plant, delay, costate="lookahead")
    model = exact_linear_model(*plant.nominal_linear())
    batch = box_batch(plant, delay, algo.window_len, count=256, seed=4, scale=1.0)
    A, Ad, _ = plant.nominal_linear()
    xs, w = [], list(batch.window[0].unbind(1))  # u_0 = 0: x(j+1) = A x(j) + Ad x(j−3)
    for _ in range(4):
        xs.append(w[0] @ A.T + w[3] @ Ad.T)
        w = [xs[-1], *w[:-1]]
    peak = torch.stack(xs).abs().amax(0)
    assert torch.allclose(algo.reach(model, None, batch)[0], peak)
    settings = TrainerSettings(progress=False, states=256, fit_iterations=1)
    critic, action = CriticNet(2, 2), ActionNet(4, 1)
    book = MemberBook(action, critic, [0], VerifySettings())
    fit = FitStep(algo, plant.box_x, settings, book)
    _, _, used = fit(0, torch.tensor([0]), batch, (model, critic, action), None)
    half = settings.successor_scale * plant.box_x
    inside = (peak <= half).all(-1)
    assert 0 < inside.sum() < (xs[0].abs() <= half).all(-1).sum()  # the look-ahead matters here
    assert used.item() == inside.sum().item()


def test_current_in_the_window_view_is_block0_of_26_by_hand():
    """λ̂ = M z(k) of the whole window, u = K z(k), several delays at once: the target is
    2Qx + (A + [τ=0]Ad)ᵀ M z(k+1) − [τ=0] 2γ² x, block 0 of the window target with λ̂ zero on the older
    states; a critic that reads x(k) alone gets the paper's target."""
    plant = known_answer_plant()
    delay = RandomDelay(0, 3, seed=1)
    algo = DHP(plant, delay, state="window", costate="current")
    assert algo.critic_dim == plant.n
    g = torch.Generator().manual_seed(7)
    M = torch.rand(2, 8, generator=g, dtype=torch.float64) - 0.5
    K = torch.rand(1, 8, generator=g, dtype=torch.float64) - 0.5
    model = exact_linear_model(*plant.nominal_linear())
    batch = box_batch(plant, delay, algo.window_len, count=64, seed=2)
    T = algo.critic_target(linear_net(CriticNet, M), model, linear_net(ActionNet, K), batch)[0]
    A, Ad, B = plant.nominal_linear()
    want = []
    for w, tau in zip(batch.window[0], batch.tau[0].tolist(), strict=True):
        z = w[:4].flatten()
        x_next = A @ w[0] + Ad @ w[tau] + B @ (K @ z)
        lam = M @ torch.cat((x_next, z[:-2]))
        t = 2 * plant.Q @ w[0] + A.T @ lam
        want.append(t + (Ad.T @ lam - 2 * plant.gamma2 * w[0] if tau == 0 else 0))
    assert _rel(T, torch.stack(want)) < 1e-6
    M0 = torch.cat((M[:, :2], torch.zeros(2, 6, dtype=torch.float64)), dim=1)  # reads x(k) only
    K0 = torch.cat((K[:, :2], torch.zeros(1, 6, dtype=torch.float64)), dim=1)
    on_window = algo.critic_target(linear_net(CriticNet, M0), model, linear_net(ActionNet, K0), batch)
    paper = DHP(plant, delay)
    K_paper = torch.cat((K[:, :2], torch.zeros(1, 2, dtype=torch.float64)), dim=1)
    printed = paper.critic_target(
        linear_net(CriticNet, M[:, :2]), model, linear_net(ActionNet, K_paper), batch
    )
    assert _rel(on_window, printed) < 1e-9


def test_the_defaults_are_the_paper_s_and_the_window_s_own():
    """null: the paper's view learns ∂V/∂x(k) by eq. (26) as printed, the window view ∂V/∂z(k)."""
    plant, delay = known_answer_plant(), ConstantDelay(2)
    paper, window = DHP(plant, delay), DHP(plant, delay, state="window")
    assert (paper.costate_of, paper.critic_dim) == ("current", 2)
    assert (window.costate_of, window.critic_dim) == ("window", 6)


@pytest.mark.parametrize(
    ("overrides", "problem"),
    [
        (["algo.costate=lookahead", "algo.uncertainty=expected"], "uncertainty=none"),
        (["algo.costate=lookahead", "algo.derivative=total"], "derivative=partial"),
        (["algo.costate=lookahead", "algo.phase=1"], "algo.phase=0"),
        (["algo=dhp_window", "algo.costate=current", "algo.phase=1"], "algo.phase=0"),
        (["algo.costate=window"], "window view"),
        (["algo.costate=sometimes"], "allowed: window, current, lookahead"),
    ],
)
def test_bad_settings_name_their_key(compose_cfg, tmp_path, overrides, problem):
    cfg = compose_cfg("train", [*overrides, "trainer.progress=false"])
    assert_refused_before_work(cfg, tmp_path, "algo.costate", problem)


@pytest.mark.parametrize(
    ("costate", "more"), [("current", []), ("current", ["algo.uncertainty=expected"]), ("lookahead", [])]
)
def test_a_window_training_with_it_runs_saves_and_loads(compose_cfg, tmp_path, costate, more):
    """``current`` plans under uncertainty as the window target does (here E_F over the plant's H, E)."""
    from tests.test_train import FAST

    overrides = [*FAST, "algo=dhp_window", "delay=tau2", f"algo.costate={costate}", "verify.histories=2"]
    cfg = compose_cfg("train", [*overrides, *more])
    critic, agent = train_and_load(cfg, tmp_path)
    assert critic.in_dim == 6 and critic.out_dim == 2  # Example 1: z(k) of 3 states in, ∂V/∂x(k) out
    assert agent.algorithm.costate_of == costate
