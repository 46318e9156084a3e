"""``algo.uncertainty=expected|worst_case``: the targets against closed forms, and known answers.

The scalar plant x(k+1) = a x(k) + (b + s F) u(k) (H = s, E2 = 1), a = 1.2, b = q = r = 1, with an
exact model of the mean plant (a x + b u). Its known answers:

- ``expected`` with F uniform in [−1, 1] (``distribution=scalar``): E[F] = 0, E[F²] = 1/3, so
  s = √3 σ makes the input gain b + sF of mean b and variance σ² (σ = 0.5 here). V = P x² with the
  stochastic Riccati equation P = q + a²P − a²b²P² / (r + (b² + σ²)P), u = −K x,
  K = abP / (r + (b² + σ²)P). Only E[F] and E[F²] enter (the targets are polynomials of degree 2
  in F for a quadratic V), so the claim holds for any zero-mean F of variance 1/3 under this
  scaling; the default 8-point Gauss–Legendre rule is exact.
- ``worst_case`` (s = 0.3) with |F| ≤ 1 and V = P x²:
  max_F r u² + P(ax + (b + sF)u)² = r u² + P(|ax + bu| + s|u|)², the maximiser
  F = sign((ax + bu) s u) being an end point. With 0 < s < b, the minimising u has the sign of −ax,
  and |bu| ≤ |ax| when P(b − s)s < r: then |ax + bu| + s|u| = |ax + (b − s)u|, the adversary holds
  F = −1, and the minimax problem is the LQR of the plant with input gain b − s:
  P = q + a²P − a²(b − s)²P² / (r + (b − s)²P), K = a(b − s)P / (r + (b − s)²P).
"""

from __future__ import annotations

import inspect
import math

import pytest
import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.algorithms.dhp import DHP
from dhp_torch.algorithms.hdp import HDP
from dhp_torch.algorithms.uncertainty import PlanningUncertainty
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.models.networks import ActionNet, CriticNet
from dhp_torch.plants import DelayedLinearPlant, ReactorPlant
from dhp_torch.training.trainer import ADPTrainer, TrainerSettings
from tests.helpers import (
    FIXED_POINT,
    Quadratic,
    box_batch,
    exact_linear_model,
    known_answer_plant,
    linear_net,
)

TOL = 0.01


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread: these small problems run 10× slower with two threads on a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


A, B, Q, R = 1.2, 1.0, 1.0, 1.0


def scalar_plant(s: float, uncertainty: dict | None = None, box_u: float = 5.0) -> DelayedLinearPlant:
    """x(k+1) = a x + (b + s F) u: H = s, E2 = 1, E1 = Ed = 0; Ad = 0 and γ² = 0; F(k) = 0 unless
    ``uncertainty`` says otherwise (the exact-model tests here need no F in the data)."""
    return DelayedLinearPlant(
        A=[[A]],
        Ad=[[0.0]],
        B=[[B]],
        H=[[s]],
        E1=0,
        E2=[[1.0]],
        Ed=0,
        uncertainty=uncertainty or {"kind": "zero"},
        x0=[1.0],
        Q=[[Q]],
        R=[[R]],
        gamma2=0.0,
        horizon=100,
        box={"x": 1.5, "u": box_u},
        name="scalar",
    )


def riccati(b_sq: float, variance: float = 0.0) -> tuple[float, float]:
    """(P, K) of P = q + a²P − a²b²P²/(r + (b² + variance)P) by fixed-point iteration (b_sq = b²)."""
    P = Q
    for _ in range(5000):
        P = Q + A * A * P - A * A * b_sq * P * P / (R + (b_sq + variance) * P)
    return P, A * math.sqrt(b_sq) * P / (R + (b_sq + variance) * P)


def _train(algo_cls, plant, mode, hidden=8, **algo_kw):
    delay = ConstantDelay(1)
    torch.manual_seed(0)
    algo = algo_cls(plant, delay, uncertainty=mode, **algo_kw)
    critic = CriticNet(algo.view.critic_in, algo.critic_dim, hidden=hidden)
    action = ActionNet(algo.view.action_in, plant.m, hidden=hidden)
    model = exact_linear_model(*plant.nominal_linear())
    s = TrainerSettings(
        i_max=30, eps=1e-4, progress=False, sampling="box", states=512, fit_iterations=20, gn_states=10**9
    )
    gen = torch.Generator().manual_seed(0)
    trainer = ADPTrainer(algo, plant, model, critic, action, delay, gen, s, verify=FIXED_POINT)
    result = trainer.run()
    batch = box_batch(plant, delay, algo.window_len, count=256, seed=5)
    x = algo.view.critic_input(batch.window)
    with torch.no_grad():
        lam = algo.costate(critic, x) if algo_cls is HDP else critic(x)
        u = action(algo.view.action_input(batch.window, batch.x_del))
    xk = batch.x  # the window's other block (x(k−1)) has no weight in V: Ad = 0, γ² = 0
    P = ((lam[..., :1] * xk).sum() / (2 * (xk * xk).sum())).item()  # λ̂ = 2P̂x(k) in least squares
    K = -((u * xk).sum() / (xk * xk).sum()).item()
    exact = torch.cat((2 * P * xk, torch.zeros_like(x[..., 1:])), dim=-1)
    fit = ((lam - exact).norm() / lam.norm()).item()
    return result, P, K, fit


# ------------------------------------------------------------------ known answers (trainings)
@pytest.mark.parametrize(("algo_cls", "state"), [(DHP, "current"), (DHP, "window"), (HDP, "current")])
def test_expected_matches_the_stochastic_riccati(algo_cls, state):
    """σ = 0.5: P = 2.372 (certainty equivalence: 1.952); P̂ and K̂ within 1 %."""
    sigma = 0.5
    P, K = riccati(B * B, sigma**2)
    P_ce, _ = riccati(B * B)
    assert abs(P - P_ce) > 0.15 * P  # the claim is about the variance term
    result, P_hat, K_hat, fit = _train(
        algo_cls, scalar_plant(math.sqrt(3.0) * sigma), "expected", state=state
    )
    assert result.status == "converged"
    assert fit < TOL  # λ̂ is linear in x
    assert abs(P_hat - P) < TOL * P
    assert abs(K_hat - K) < TOL * K


def test_expected_with_the_arcsine_law_matches_the_stochastic_riccati():
    """``distribution=arcsine``: E f² = 1/2, so s = √2 σ gives the same variance σ² and the same
    P = 2.372; the Gauss–Chebyshev rule is exact (a uniform rule on these nodes would not be)."""
    sigma = 0.5
    P, K = riccati(B * B, sigma**2)
    result, P_hat, K_hat, fit = _train(
        DHP, scalar_plant(math.sqrt(2.0) * sigma), "expected", distribution="arcsine"
    )
    assert result.status == "converged" and fit < TOL
    assert abs(P_hat - P) < TOL * P
    assert abs(K_hat - K) < TOL * K


@pytest.mark.parametrize("M", [3, 4])
def test_arcsine_rule_has_the_moments_of_cos_theta(M):
    """E cos^{2j} θ = C(2j, j)/4^j (1/2, 3/8, 5/16) for every degree the M-point rule covers (≤ 2M − 1),
    odd moments 0; F stays in the admissible set |f| ≤ 1."""
    F, w = PlanningUncertainty(scalar_plant(0.5), "expected", M, "arcsine").sample(1, 1)
    f = F[:, 0, 0]
    assert w.sum().item() == pytest.approx(1.0) and bool((f.abs() <= 1).all())
    for j in range(1, M):
        assert (w * f ** (2 * j)).sum().item() == pytest.approx(math.comb(2 * j, j) / 4**j, abs=1e-12)
        assert (w * f ** (2 * j - 1)).sum().item() == pytest.approx(0.0, abs=1e-12)


def test_worst_case_matches_the_minimax_riccati():
    """s = 0.3: the game is the LQR of gain b − s, P = 2.664 (nominal 1.952); P(b − s)s = 0.56 < r,
    the condition of the derivation, with a margin (K = 0.971 against the kink's a/b = 1.2)."""
    s = 0.3
    P, K = riccati((B - s) ** 2)
    assert P * (B - s) * s < R
    result, P_hat, K_hat, fit = _train(DHP, scalar_plant(s), "worst_case")
    assert result.status == "converged"
    assert fit < TOL
    assert abs(P_hat - P) < TOL * P
    assert abs(K_hat - K) < TOL * K


# ------------------------------------------------------------------ the targets as formulas
@pytest.mark.parametrize("algo_cls", [DHP, HDP])
def test_minimax_action_solves_the_game_from_a_neutral_start(algo_cls):
    """With the exact V̂ = P x² of the game, eq. (28)'s Newton steps from u = 0 reach the minimax
    u = −a(b − s)P x / (r + (b − s)²P): at u = 0 every F is as bad (F = 0), the next steps must choose
    F again at their u (Danskin), where F = −1 is the worst."""
    P, K = riccati((B - 0.3) ** 2)
    plant, delay = scalar_plant(0.3), ConstantDelay(1)
    algo = algo_cls(plant, delay, uncertainty="worst_case")
    critic = Quadratic(torch.tensor([[P]], dtype=torch.float64)) if algo_cls is HDP else None
    critic = critic or linear_net(CriticNet, torch.tensor([[2 * P]], dtype=torch.float64))
    model = exact_linear_model(*plant.nominal_linear())
    batch = box_batch(plant, delay, algo.window_len, count=64, seed=2)
    u = algo.action_solution(critic, model, batch, torch.zeros(1, 64, 1, dtype=torch.float64), steps=3)
    torch.testing.assert_close(u, -K * batch.x, rtol=1e-6, atol=1e-8)
    K_certain = A * B * P / (R + B * B * P)  # F = 0 at the same V̂: where a stale F ends
    assert abs(K - K_certain) > 0.1 * K


def _example1_structure(tau: int):
    """Example 1's nominal part with its H, E1, E2, Ed (Ad ≠ 0, γ² = 0.1): every term of g is on."""
    return known_answer_plant(
        H=[[0.1, 0.0, 0.1], [0.0, 1.0, 0.0]],
        E1=[[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]],
        E2=[[0.0], [1.0], [0.0]],
        Ed=[[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]],
    )


def _augmented(plant, tau: int):
    """The window's z(k+1) = (Az + Gz F Ez) z + (Bz + Gz F E2) u with Gz = [H; 0]."""
    n, b = plant.n, tau
    d = n * (b + 1)
    Az = torch.zeros(d, d, dtype=torch.float64)
    Az[:n, :n], Az[:n, n * b :] = plant.A, plant.Ad
    Az[n:, :-n] = torch.eye(n * b, dtype=torch.float64)
    Bz = torch.zeros(d, plant.m, dtype=torch.float64)
    Bz[:n] = plant.B
    Gz = torch.zeros(d, plant.H.shape[1], dtype=torch.float64)
    Gz[:n] = plant.H
    Ez = torch.zeros(plant.H.shape[1], d, dtype=torch.float64)
    Ez[:, :n], Ez[:, n * b :] = plant.E1, plant.Ed
    return Az, Bz, Gz, Ez


@pytest.mark.parametrize("draws", [2, 5])
def test_expected_critic_and_action_targets_equal_the_moments(draws):
    """Window view, τ = 2, linear critic λ̂ = 2Nz and action u = −Kz: with F = fI, E f = 0, E f² = 1/3,

        λ_{i+1} = ∂U/∂z + E[(Az + f Gz Ez)ᵀ 2N z(k+1)],  u_{i+1} = −½R⁻¹ E[(Bz + f Gz E2)ᵀ 2N z(k+1)],

    in closed form from the two moments; the Gauss–Legendre rule with M ≥ 2 is exact for it."""
    tau = 2
    plant, delay = _example1_structure(tau), ConstantDelay(tau)
    algo = DHP(plant, delay, state="window", uncertainty="expected", draws=draws)
    Az, Bz, Gz, Ez = _augmented(plant, tau)
    d = Az.shape[0]
    torch.manual_seed(1)
    N = torch.randn(d, d, dtype=torch.float64)
    N = N @ N.T / d
    K = 0.3 * torch.randn(1, d, dtype=torch.float64)
    critic, action = linear_net(CriticNet, 2 * N), linear_net(ActionNet, -K)
    model = exact_linear_model(*plant.nominal_linear())
    batch = box_batch(plant, delay, algo.window_len, count=16, seed=3)
    z = algo.view.critic_input(batch.window)[0]
    u = -z @ K.T
    E2z = plant.E2
    dU = 2 * z @ torch.block_diag(plant.Q, torch.zeros(n := plant.n, n), -plant.gamma2 * torch.eye(n))
    mean_next = z @ Az.T + u @ Bz.T
    G, h = Gz @ Ez, Gz @ E2z
    expected_lam = dU + 2 * mean_next @ N @ Az + (2 / 3) * (z @ G.T + u @ h.T) @ N @ G
    expected_u = (
        -0.5 * (2 * mean_next @ N @ Bz + (2 / 3) * (z @ G.T + u @ h.T) @ N @ h) @ torch.linalg.inv(plant.R).T
    )
    lam = algo.critic_target(critic, model, action, batch)[0]
    u_target = algo.action_target(critic, model, batch, u[None])[0]
    torch.testing.assert_close(lam, expected_lam, rtol=1e-6, atol=1e-8)  # O(eps²) of the linear nets
    torch.testing.assert_close(u_target, expected_u, rtol=1e-6, atol=1e-8)
    none = DHP(plant, delay, state="window").critic_target(critic, model, action, batch)[0]
    assert ((none - expected_lam).norm() / expected_lam.norm()) > 1e-3  # the variance term is visible


@pytest.mark.parametrize("distribution", ["scalar", "diagonal", "ball"])
def test_adversary_maximises_the_next_value(distribution):
    """For a convex quadratic V̂ = xᵀNx the adversary's F is admissible and ascends from F = 0; for
    ``scalar`` and ``ball`` it is at least as bad as every one of 1000 admissible draws at every state
    (Example 1's H, E: p = 3). For ``diagonal`` the set of H F g is a box and conditional-gradient
    ascent ends at a vertex that may be a local maximum only (measured: within 1 % of the best draw)."""
    plant, delay = _example1_structure(2), ConstantDelay(2)
    algo = DHP(plant, delay, uncertainty="worst_case", distribution=distribution, adversary_steps=5)
    torch.manual_seed(2)
    N = torch.randn(2, 2, dtype=torch.float64)
    N = N @ N.T + 0.1 * torch.eye(2, dtype=torch.float64)
    critic = linear_net(CriticNet, 2 * N)
    model = exact_linear_model(*plant.nominal_linear())
    batch = box_batch(plant, delay, algo.window_len, count=32, seed=4)
    u = 0.5 * torch.randn(1, 32, 1, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    F, _ = algo.plan(critic, model, batch.window, batch.tau, u)
    assert (torch.linalg.matrix_norm(F, ord=2) <= 1 + 1e-9).all()

    def value(F):
        s = algo.step(model, None, batch.window, batch.tau, u=u, F=F, weights=torch.ones(F.shape[-3]))
        x_next = s.next_input.reshape(1, 32, -1, 2)
        return ((x_next @ N) * x_next).sum(-1)

    V_star = value(F)[..., 0]
    assert (V_star >= value(torch.zeros_like(F))[..., 0] - 1e-12).all()
    assert (value(-F)[..., 0] < V_star).any()  # the sign matters
    draws, _ = PlanningUncertainty(plant, "expected", 1000, distribution, seed=7).sample(1, 32)
    if draws.ndim == 3:  # the scalar rule: the same nodes at every state
        draws = draws.expand(1, 32, *draws.shape)
    best = value(draws).max(-1).values
    if distribution == "diagonal":
        assert (best <= 1.01 * V_star).all()
    else:
        assert (best <= V_star + 1e-9).all()


@pytest.mark.parametrize("distribution", ["diagonal", "ball"])
def test_monte_carlo_draws_are_admissible_antithetic_and_have_the_moments(distribution):
    """FᵀF ≤ I for every draw; draws come in pairs (F, −F); p = 1: E[F²] = 1/3 (uniform in [−1, 1])."""
    plant = _example1_structure(2)
    F, w = PlanningUncertainty(plant, "expected", 8, distribution, seed=1).sample(2, 512)
    assert F.shape == (2, 512, 8, 3, 3) and torch.allclose(w.sum(), torch.tensor(1.0, dtype=w.dtype))
    assert (torch.linalg.matrix_norm(F, ord=2) <= 1 + 1e-9).all()
    torch.testing.assert_close(F[:, :, 4:], -F[:, :, :4])
    F1, _ = PlanningUncertainty(scalar_plant(0.5), "expected", 8, distribution, seed=1).sample(1, 20000)
    assert abs((F1**2).mean().item() - 1 / 3) < 0.01


# ------------------------------------------------------------------ configuration
def test_bad_settings_are_config_errors():
    plant, delay = _example1_structure(2), ConstantDelay(2)
    for kw, key in [
        ({"uncertainty": "robust"}, "algo.uncertainty"),
        ({"draws": 0}, "algo.draws"),
        ({"distribution": "gaussian"}, "algo.distribution"),
        ({"adversary_steps": 0}, "algo.adversary_steps"),
        ({"draw_seed": -1}, "algo.draw_seed"),
    ]:
        with pytest.raises(ConfigError, match=f"'{key}'"):
            DHP(plant, delay, **{"uncertainty": "expected", **kw})
    bare = known_answer_plant()  # no H: no declared structure
    with pytest.raises(ConfigError, match="declares none"):
        HDP(bare, delay, uncertainty="worst_case")
    DHP(bare, delay)  # none needs no structure


def test_reactor_structure_is_its_uncertain_terms():
    """H F g with F = sin(t) I and g = [x_d2², x_d1²] reproduces the reactor's ρ sin(t) x_d² terms."""
    plant = ReactorPlant(
        x0=[1.0, -1.0], Q=[[1.0, 0.0], [0.0, 1.0]], R=[[1.0]], gamma2=0.1, horizon=10, rho=0.3
    )
    structure = plant.uncertainty_structure()
    x = torch.randn(5, 2, dtype=torch.float64)
    x_del = torch.randn(5, 2, dtype=torch.float64)
    u = torch.randn(5, 1, dtype=torch.float64)
    k = torch.arange(5) + 3
    A, Ad, Bm = plant.nominal_linear()
    nominal = x @ A.T + x_del @ Ad.T + u @ Bm.T
    f = torch.sin(k * plant.dt).to(torch.float64)[:, None]
    torch.testing.assert_close(
        plant.step(x, x_del, u, k), nominal + f * structure.term(x, x_del, u) @ structure.H.T
    )


@pytest.mark.parametrize(
    ("overrides", "key", "words"),
    [
        (["algo.uncertainty=robust"], "algo.uncertainty", "allowed: none, expected, worst_case"),
        (["algo=hdp_window", "algo.uncertainty=expected", "algo.draws=0"], "algo.draws", "≥ 1"),
        (
            ["algo.uncertainty=worst_case", "algo.distribution=box"],
            "algo.distribution",
            "scalar, arcsine, diagonal",
        ),
        (
            ["algo.uncertainty=expected", *(f"plant.{k}=null" for k in ("H", "E1", "E2", "Ed"))],
            "algo.uncertainty",
            "declares none",
        ),
    ],
)
def test_train_refuses_bad_uncertainty_settings_in_one_line(compose_cfg, tmp_path, overrides, key, words):
    """Through the CLI's config path, before identification starts (nothing written)."""
    from dhp_torch import train

    tiny = ["model.samples=300", "model.iterations=2", "trainer.i_max=1", "trainer.progress=false"]
    with pytest.raises(ConfigError) as info:
        train.run(compose_cfg("train", [*overrides, *tiny]), out_dir=tmp_path)
    assert info.value.key == key and words in str(info.value) and "\n" not in str(info.value)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("algo", ["dhp", "dhp_window", "hdp", "hdp_window"])
def test_every_adp_config_defaults_to_the_paper(compose_cfg, algo):
    """HDP plans as the paper does; DHP leaves the mode to the data (null, :mod:`dhp_torch.dynamics.spread`:
    ``none`` unless the spread is large, and ``none`` under sizing=paper)."""
    cfg = compose_cfg("train", [f"algo={algo}"])
    assert cfg.algo.uncertainty == ("none" if algo.startswith("hdp") else None)
    # research keys the YAML leaves out: the algorithm's own defaults apply (tests/test_config_schema.py)
    assert not {"draws", "distribution", "adversary_steps"} & set(cfg.algo)
    defaults = inspect.signature(ADPAlgorithm.__init__).parameters
    planning = tuple(defaults[k].default for k in ("draws", "distribution", "adversary_steps"))
    assert planning == (8, "scalar", 3)
