"""``algo.uncertainty=ensemble``: the probabilistic model ensemble against closed forms and a known answer.

- The sigma points of member k have its mean μ_k and covariance Σ_k exactly.
- With a linear critic λ̂ = 2N z (DHP) or V̂ = zᵀN z (HDP), the targets averaged over the sigma points
  equal the mixture expectation in closed form, for any mean and covariance heads: with
  ẑ_k(k+1) = the window shifted with μ_k and N₁₁ the block of x(k+1),

      E_k E[z(k+1)ᵀ N z(k+1)] = (1/K) Σ_k ẑ_kᵀ N ẑ_k + tr(N₁₁ Σ_k),

  so DHP's critic target is ∂/∂z(k) of U + that (u held fixed), its action target
  −½R⁻¹ ∂/∂u of it, and HDP's critic target U + it. Every feature is on: Ad ≠ 0, γ² > 0, τ = 2,
  random nonlinear heads, two seed members of three models each.
- Known answer through the identification: x(k+1) = a x + (b + sF(k)) u with F(k) uniform in
  [−1, 1] (random per step, invisible to the model), s = √3σ: the identified ensemble must carry
  Var = σ²u², and DHP/HDP reach the stochastic Riccati P = 2.3725 (certainty equivalence: 1.952).
"""

from __future__ import annotations

import json
import math

import pytest
import torch

from dhp_torch.algorithms.dhp import DHP
from dhp_torch.algorithms.hdp import HDP
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.dynamics.state import delayed, shift
from dhp_torch.models.ensemble import FLOOR, ModelEnsemble, cholesky, lowest_eigenvalue
from dhp_torch.models.identification import IdentificationSettings, identify_model
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import DelayedLinearPlant
from dhp_torch.training.trainer import ADPTrainer, TrainerSettings
from tests.helpers import FIXED_POINT, Quadratic, box_batch, known_answer_plant, linear_net
from tests.test_uncertainty import (
    A,
    B,
    _one_thread,  # noqa: F401  (one torch thread, autouse)
    riccati,
    scalar_plant,
)

E, K, TAU = 2, 3, 2


def random_ensemble(n: int, m: int, seed: int = 0) -> ModelEnsemble:
    """Random nonlinear mean heads and covariance heads that stay positive definite on the box:
    Σ_k(z) = 0.05 (head(z) + c_k I) with small head weights, c_k ∈ [0.5, 1]."""
    torch.manual_seed(seed)
    ens = ModelEnsemble.around(ModelNet(n, m, hidden=6, members=E), K)
    with torch.no_grad():
        for p in ens.covariance.parameters():
            p.mul_(0.3)
        rows, cols = torch.tril_indices(n, n)
        diagonal = (rows == cols).to(torch.float64)
        ens.offset.copy_((0.5 + 0.5 * torch.rand(E * K, 1, 1, dtype=torch.float64)) * diagonal)
        ens.scale.fill_(0.05)
    return ens.requires_grad_(False)


def _setting():
    plant, delay = known_answer_plant(), ConstantDelay(TAU)
    ens = random_ensemble(plant.n, plant.m)
    batch = box_batch(plant, delay, TAU + 1, count=24, seed=4)
    window = batch.window.expand(E, *batch.window.shape[1:]).clone()
    tau = batch.tau.expand(E, *batch.tau.shape[1:]).clone()
    return plant, delay, ens, window, tau


def test_sigma_points_have_each_members_mean_and_covariance():
    plant, _, ens, window, tau = _setting()
    x, x_del = window[..., 0, :], delayed(window, tau)
    u = 0.7 * torch.randn(E, x.shape[1], plant.m, dtype=torch.float64)
    points = ens.draws(x, x_del, u)  # (E, B, K·2n, n)
    assert points.shape == (E, x.shape[1], K * 2 * plant.n, plant.n)
    Z = ens.head_inputs(x, x_del, u)
    mu, S = ens.mean(Z), ens.covariance_matrix(Z)
    assert torch.linalg.eigvalsh(S)[..., 0].min() > 100 * FLOOR  # the shift is not what is tested here
    per_model = points.unflatten(2, (K, 2 * plant.n)).transpose(1, 2).flatten(0, 1)  # (E·K, B, 2n, n)
    torch.testing.assert_close(per_model.mean(-2), mu, rtol=0, atol=1e-12)
    centred = per_model - mu.unsqueeze(-2)
    floor = FLOOR * 0.05 * torch.eye(plant.n, dtype=torch.float64)  # δ of the positive-definite shift
    covariance = centred.transpose(-1, -2) @ centred / (2 * plant.n)
    torch.testing.assert_close(covariance, S + floor, rtol=1e-10, atol=1e-14)
    assert ens.weights().sum().item() == pytest.approx(1.0)


def _closed_form(view, ens, window, tau, u, N):
    """(1/K) Σ_k ẑ_kᵀ N ẑ_k + tr(N₁₁ Σ_k) per state, ``(E, B)``, differentiable in window and u."""
    n = ens.n
    x, x_del = window[..., 0, :], delayed(window, tau)
    Z = ens.head_inputs(x, x_del, u)
    mu, S = ens.mean(Z), ens.covariance_matrix(Z)  # (E·K, B, ·)
    windows = window.repeat_interleave(K, dim=0)
    z_hat = view.critic_input(shift(windows, mu))
    quad = ((z_hat @ N) * z_hat).sum(-1) + torch.einsum("ij,kbji->kb", N[:n, :n], S)
    return quad.unflatten(0, (E, K)).mean(1)


@pytest.mark.parametrize("state", ["current", "window"])
def test_dhp_targets_are_the_mixture_expectation(state):
    plant, delay, ens, window, tau = _setting()
    algo = DHP(plant, delay, state=state, uncertainty="ensemble", models=K)
    d = algo.view.critic_in
    torch.manual_seed(1)
    N = torch.randn(d, d, dtype=torch.float64)
    N = N @ N.T / d
    G = 0.3 * torch.randn(plant.m, algo.view.action_in, dtype=torch.float64)
    critic, action = linear_net(CriticNet, 2 * N), linear_net(ActionNet, -G)
    batch = type("Batch", (), {"window": window, "tau": tau})()
    target = algo.critic_target(critic, ens, action, batch)

    w = window.clone().requires_grad_(True)
    x_del = delayed(w, tau)
    u = action(algo.view.action_input(w, x_del)).detach()
    total = algo.stage_cost(w[..., 0, :], u, x_del).sum() + _closed_form(algo.view, ens, w, tau, u, N).sum()
    (grad,) = torch.autograd.grad(total, w)
    torch.testing.assert_close(target, algo.view.critic_input(grad), rtol=1e-7, atol=1e-9)

    u0 = (0.5 * torch.randn(E, window.shape[1], plant.m, dtype=torch.float64)).requires_grad_(True)
    (du,) = torch.autograd.grad(_closed_form(algo.view, ens, window, tau, u0, N).sum(), u0)
    expected_u = -0.5 * du @ torch.linalg.inv(plant.R).T
    u_target = algo.action_target(critic, ens, batch, u0.detach())
    torch.testing.assert_close(u_target, expected_u, rtol=1e-7, atol=1e-9)


def test_hdp_critic_target_is_the_mixture_expectation():
    plant, delay, ens, window, tau = _setting()
    algo = HDP(plant, delay, state="window", uncertainty="ensemble", models=K)
    d = algo.view.critic_in
    torch.manual_seed(2)
    N = torch.randn(d, d, dtype=torch.float64)
    N = N @ N.T / d
    G = 0.3 * torch.randn(plant.m, algo.view.action_in, dtype=torch.float64)
    action = linear_net(ActionNet, -G)
    batch = type("Batch", (), {"window": window, "tau": tau})()
    target = algo.critic_target(Quadratic(N), ens, action, batch)
    x_del = delayed(window, tau)
    u = action(algo.view.action_input(window, x_del))
    expected = algo.stage_cost(window[..., 0, :], u, x_del) + _closed_form(algo.view, ens, window, tau, u, N)
    torch.testing.assert_close(target, expected.unsqueeze(-1), rtol=1e-9, atol=1e-12)


def test_an_indefinite_fitted_covariance_is_shifted_to_positive_definite():
    """A fit can dip below zero where the true Σ is singular: the factor is still real and
    L Lᵀ = Σ + (−λ_min + δ) I."""
    ens = random_ensemble(2, 1)
    with torch.no_grad():
        ens.offset.copy_(torch.tensor([0.2, 0.5, -0.4], dtype=torch.float64).expand_as(ens.offset))
        ens.covariance.w.zero_()
    Z = torch.zeros(E * K, 4, 5, dtype=torch.float64)
    S = ens.covariance_matrix(Z)
    lowest = torch.linalg.eigvalsh(S)[..., 0]
    assert (lowest < 0).all()
    L = ens.factor(Z)
    shifted = S + (-lowest + FLOOR * 0.05)[..., None, None] * torch.eye(2, dtype=torch.float64)
    torch.testing.assert_close(L @ L.transpose(-1, -2), shifted, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_batched_cholesky_and_lowest_eigenvalue_agree_with_lapack(n):
    torch.manual_seed(n)
    M = torch.randn(200, n, n, dtype=torch.float64)
    S = M @ M.mT - 0.3 * torch.eye(n, dtype=torch.float64)  # some indefinite
    torch.testing.assert_close(lowest_eigenvalue(S), torch.linalg.eigvalsh(S)[..., 0], rtol=1e-10, atol=1e-12)
    L, ok = cholesky(S)
    torch.testing.assert_close(ok, torch.linalg.cholesky_ex(S).info == 0)
    assert 0 < int(ok.sum()) < 200
    torch.testing.assert_close(L[ok], torch.linalg.cholesky(S[ok]), rtol=1e-10, atol=1e-12)


def test_select_stack_and_member_keep_the_models_of_a_seed_member():
    ens = random_ensemble(2, 1)
    x = torch.randn(E, 5, 2, dtype=torch.float64)
    u = torch.randn(E, 5, 1, dtype=torch.float64)
    points = ens.draws(x, x, u)
    one = ens.member(1)
    assert one.members == 1 and one.K == K
    torch.testing.assert_close(one.draws(x[1:], x[1:], u[1:]), points[1:], rtol=0, atol=0)
    again = ModelEnsemble.stack([ens.member(0), ens.member(1)])
    torch.testing.assert_close(again.draws(x, x, u), points, rtol=0, atol=0)


# ------------------------------------------------------------------ known answer, identified from data
SIGMA = 0.5


def noisy_gain_plant(seed: int = 3) -> DelayedLinearPlant:
    """x(k+1) = a x + (b + √3σ F(k)) u, F(k) uniform in [−1, 1] drawn per step (Var(√3σF) = σ²); the
    box covers the inputs the optimal policy uses (|u| ≤ 1.5), where the variance must be learnt."""
    return scalar_plant(math.sqrt(3.0) * SIGMA, {"kind": "random", "seed": seed}, box_u=1.5)


@pytest.fixture(scope="module")
def identified():
    plant = noisy_gain_plant()
    torch.manual_seed(0)
    ens = ModelEnsemble.around(ModelNet(1, 1, hidden=8), 5)
    found = identify_model(plant, ens, [torch.Generator().manual_seed(3)], IdentificationSettings())
    return plant, ens, found[0]


def test_the_identified_ensemble_carries_the_input_gain_variance(identified):
    """Σ(z) ≈ σ²u² and μ(z) ≈ a x + b u where the policy acts; the members differ (bootstrap)."""
    _, ens, found = identified
    assert found.ensemble["models"] == 5 and len(set(found.ensemble["mean_val_mse"])) == 5
    u = torch.linspace(0.5, 1.5, 5, dtype=torch.float64)
    z = torch.stack((0.3 * torch.ones_like(u), torch.zeros_like(u), u), -1)[None]
    Z = ens.head_inputs(z[..., :1], z[..., 1:2], z[..., 2:])
    variance = ens.covariance_matrix(Z)[..., 0, 0].mean(0)
    mean = ens.mean(Z)[..., 0].mean(0)
    assert ((variance / (SIGMA**2 * u**2) - 1).abs() < 0.2).all()  # measured within 9 %
    assert ((mean - (A * 0.3 + B * u)).abs() < 0.05).all()  # measured within 0.02


@pytest.mark.parametrize("algo_cls", [DHP, HDP])
def test_ensemble_learns_the_stochastic_riccati_from_data(identified, algo_cls):
    """P̂, K̂ within 5 % of the stochastic Riccati solution: the tolerance is the identification's
    statistical error (10 000 noisy samples; over six data seeds P̂ fell within −4.3 … +0.7 % and K̂
    within 2 %), while certainty equivalence is 17.7 % below P."""
    plant, ens, _ = identified
    P, gain = riccati(B * B, SIGMA**2)
    P_ce, _ = riccati(B * B)
    assert P - P_ce > 0.15 * P
    delay = ConstantDelay(1)
    torch.manual_seed(0)
    algo = algo_cls(plant, delay, uncertainty="ensemble", models=5)
    critic = CriticNet(algo.view.critic_in, algo.critic_dim, hidden=8)
    action = ActionNet(algo.view.action_in, plant.m, hidden=8)
    s = TrainerSettings(
        i_max=30, eps=1e-4, progress=False, sampling="box", states=512, fit_iterations=20, gn_states=10**9
    )
    gen = torch.Generator().manual_seed(0)
    result = ADPTrainer(algo, plant, ens, critic, action, delay, gen, s, verify=FIXED_POINT).run()
    assert result.status == "converged"
    batch = box_batch(plant, delay, algo.window_len, count=256, seed=5)
    x = algo.view.critic_input(batch.window)
    with torch.no_grad():
        lam = algo.costate(critic, x) if algo_cls is HDP else critic(x)
        u = action(algo.view.action_input(batch.window, batch.x_del))
    xk = batch.x
    P_hat = ((lam * xk).sum() / (2 * (xk * xk).sum())).item()
    K_hat = -((u * xk).sum() / (xk * xk).sum()).item()
    assert abs(P_hat - P) < 0.05 * P
    assert abs(K_hat - gain) < 0.05 * gain


# ------------------------------------------------------------------ the pipeline: CLI, API, checkpoints
ENSEMBLE = ["algo.uncertainty=ensemble", "algo.models=2"]


def test_a_run_identifies_saves_and_reuses_the_ensemble(compose_cfg, tmp_path):
    from dhp_torch import train
    from dhp_torch.config import ConfigError
    from dhp_torch.runs.checkpoint import load_model, load_networks
    from tests.test_train import FAST

    train.run(compose_cfg("train", [*FAST, *ENSEMBLE]), out_dir=tmp_path / "a")
    record = json.loads((tmp_path / "a" / "training.json").read_text())["identification"]
    assert record["ensemble"]["models"] == 2 and len(record["ensemble"]["mean_val_mse"]) == 2
    model = load_networks(tmp_path / "a" / "networks.pt")[0]["model"]
    assert isinstance(model, ModelEnsemble) and model.K == 2
    saved = load_model(tmp_path / "a" / "model.pt", known_answer_plant())
    x, u = torch.randn(1, 7, 2, dtype=torch.float64), torch.randn(1, 7, 1, dtype=torch.float64)
    torch.testing.assert_close(saved.draws(x, x, u), model.draws(x, x, u), rtol=0, atol=0)
    reuse = [*FAST, *ENSEMBLE, f"model.checkpoint={tmp_path / 'a' / 'model.pt'}"]
    train.run(compose_cfg("train", reuse), out_dir=tmp_path / "b")
    again = load_networks(tmp_path / "b" / "networks.pt")[0]["model"]
    torch.testing.assert_close(again.draws(x, x, u), model.draws(x, x, u), rtol=0, atol=0)
    train.run(compose_cfg("train", FAST), out_dir=tmp_path / "plain")
    plain = load_networks(tmp_path / "plain" / "networks.pt")[0]["model"]
    torch.testing.assert_close(model(x, x, u), plain(x, x, u), rtol=0, atol=0)  # the nominal is none's model
    with pytest.raises(ConfigError) as info:  # a plain model network cannot stand for the ensemble
        wrong = [*reuse[:-1], f"model.checkpoint={tmp_path / 'plain' / 'model.pt'}"]
        train.run(compose_cfg("train", wrong), out_dir=tmp_path / "wrong")
    assert info.value.key == "model.checkpoint" and "a plain model network" in str(info.value)
    train.run(compose_cfg("train", [*FAST, reuse[-1]]), out_dir=tmp_path / "c")  # none takes the nominal
    nominal = load_networks(tmp_path / "c" / "networks.pt")[0]["model"]
    assert not isinstance(nominal, ModelEnsemble)
    torch.testing.assert_close(nominal(x, x, u), plain(x, x, u), rtol=0, atol=0)


@pytest.mark.parametrize(
    ("override", "key"),
    [("algo.models=0", "algo.models"), ("algo.uncertainty=ensembles", "algo.uncertainty")],
)
def test_a_bad_ensemble_setting_names_its_key(compose_cfg, tmp_path, override, key):
    from dhp_torch import train
    from dhp_torch.config import ConfigError
    from tests.test_train import FAST

    with pytest.raises(ConfigError) as info:
        train.run(compose_cfg("train", [*FAST, "algo.uncertainty=ensemble", override]), out_dir=tmp_path)
    assert info.value.key == key and "\n" not in str(info.value)
    assert not list(tmp_path.iterdir())


def test_ensemble_members_are_the_runs_with_their_seeds(compose_cfg, tmp_path):
    from dhp_torch import train
    from tests.test_ensemble import SMALL

    ens = train.run(compose_cfg("train", [*SMALL, *ENSEMBLE, "ensemble=2"]), out_dir=tmp_path / "ens")
    single = train.run(compose_cfg("train", [*SMALL, *ENSEMBLE, "seed=1"]), out_dir=tmp_path / "s1")
    assert ens["members"][1]["cost"] == pytest.approx(single["cost"], rel=1e-6)
    assert ens["training"]["members"][1]["iterations"] == single["training"]["iterations"]


def test_a_plant_without_structure_learns_with_the_ensemble(tmp_path):
    """No H, E: ``expected`` is refused, ``ensemble`` trains; save and load give the same actions."""
    import numpy as np

    from dhp_torch import DHP, ConfigError, linear_plant, load
    from tests.test_api import TINY

    plant = linear_plant([[0.0, 1.0], [-1.0, 1.0]], [[0.3, 0.2], [0.2, 0.3]], [[0.0], [1.0]], x0=[1.0, -1.0])
    with pytest.raises(ConfigError, match=r"algo\.uncertainty=ensemble"):
        DHP(plant, 2, **{**TINY, "uncertainty": "expected"})
    agent = DHP(plant, 2, models=2, **{**TINY, "uncertainty": "ensemble"}).learn()
    assert isinstance(agent.model, ModelEnsemble)
    x, x_del = np.array([[1.0, -1.0]]), np.array([[0.5, 0.2]])
    loaded = load(agent.save(tmp_path / "run"), plant=plant)
    np.testing.assert_array_equal(loaded.predict(x, x_del), agent.predict(x, x_del))
    assert isinstance(loaded.model, ModelEnsemble) and loaded.model.K == 2
