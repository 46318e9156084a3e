"""The multiplicative-noise LQR (controller=stochastic_lqr) against closed forms, the nominal LQR and
Monte Carlo on the true plant with i.i.d. f(k); every known answer has Ad ≠ 0, γ² > 0 and noise on."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.stochastic_lqr import StochasticLQR, noisy_system, solve, stochastic_lqr_exists
from dhp_torch.config import ConfigError
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.plants import DelayedLinearPlant
from dhp_torch.plants.base import Plant
from tests.helpers import known_answer_plant

SIGMA2 = {"uniform": 1 / 3, "arcsine": 1 / 2}
"""E f² of the two laws, written down independently of the package."""


def _scalar_plant(A, Ad, B, H, E1, Ed, E2, q=1.0, gamma2=0.1, r=1.0) -> DelayedLinearPlant:
    return DelayedLinearPlant(
        A=[[A]], Ad=[[Ad]], B=[[B]], H=[[H]], E1=[[E1]], Ed=[[Ed]], E2=[[E2]],
        uncertainty={"kind": "zero"}, x0=[1.0], Q=[[q]], R=[[r]], gamma2=gamma2, horizon=100,
    )  # fmt: skip


def _scalar_root(a, b, c, d, q, r, s2):
    """The positive root p of p = q + αp − μ²p²/(r + βp), α = a² + σ²c², β = b² + σ²d², μ = ab + σ²cd,
    i.e. c2 p² + c1 p + c0 = 0 with c2 = β(1 − α) + μ², c1 = r(1 − α) − qβ, c0 = −qr < 0, and the gain
    κ = μp/(r + βp); None where there is none: c2 ≤ 0 needs α > 1, then c1 < 0 and no root is > 0."""
    alpha, beta, mu = a * a + s2 * c * c, b * b + s2 * d * d, a * b + s2 * c * d
    c2, c1, c0 = beta * (1 - alpha) + mu * mu, r * (1 - alpha) - q * beta, -q * r
    if c2 <= 0:
        return None
    p = (-c1 + math.sqrt(c1 * c1 - 4 * c2 * c0)) / (2 * c2)
    return p, mu * p / (r + beta * p)


@pytest.mark.parametrize("law", ["uniform", "arcsine"])
def test_scalar_tau0_closed_form(law):
    """n = m = 1, τ = 0: a = A + Ad = 1.2, h(e1 + ed) = 0.5, h e2 = 0.3, q − γ² = 0.9: P and K by hand."""
    plant = _scalar_plant(A=0.9, Ad=0.3, B=1.0, H=2.0, E1=0.15, Ed=0.1, E2=0.15)
    ctrl = StochasticLQR(plant, tau=0, distribution=law)
    p, kappa = _scalar_root(1.2, 1.0, 0.5, 0.3, 0.9, 1.0, SIGMA2[law])
    assert ctrl.P.item() == pytest.approx(p, rel=1e-9)
    assert ctrl.K.item() == pytest.approx(kappa, rel=1e-9)
    assert ctrl.info()["sigma2"] == SIGMA2[law] and 0 < ctrl.ms_radius < 1


@pytest.mark.parametrize("law", ["uniform", "arcsine"])
def test_scalar_tau1_closed_form(law):
    """τ = 1, A = 0, E1 = 0: x(k+1) = ad x(k−1) + b u + f(h ed x(k−1) + h e2 u). The value is
    V = p1 x(k)² + (p1 − q) x(k−1)² with p1 the scalar root for (ad, h ed), and u = −κ x(k−1)."""
    plant = _scalar_plant(A=0.0, Ad=1.1, B=0.8, H=0.5, E1=0.0, Ed=1.2, E2=0.8)
    ctrl = StochasticLQR(plant, delay=ConstantDelay(1), distribution=law)
    q = 0.9
    p1, kappa = _scalar_root(1.1, 0.8, 0.6, 0.4, q, 1.0, SIGMA2[law])
    expected_P = torch.tensor([[p1, 0.0], [0.0, p1 - q]], dtype=DTYPE)
    assert ctrl.tau == 1
    torch.testing.assert_close(ctrl.P, expected_P, rtol=1e-9, atol=1e-9 * p1)
    torch.testing.assert_close(ctrl.K, torch.tensor([[0.0, kappa]], dtype=DTYPE), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    ("tau", "B", "R"), [(2, [[0.0], [1.0]], [[1.0]]), (0, [[1.0, 0.5], [0.0, 1.0]], [[1.0, 0.2], [0.2, 2.0]])]
)
def test_no_noise_is_the_nominal_lqr(tau, B, R):
    """H = 0, or σ² = 0 with Example 1's H, E's, gives python-control's LQR of the augmented plant (Ad ≠ 0,
    γ² > 0); the square B (m = N = 2) makes a transposed K visible."""
    E = {"E1": [[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]], "Ed": [[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]}
    E2 = [[0.0] * len(B[0]), [1.0] * len(B[0]), [0.0] * len(B[0])]
    lqr = AugmentedLQR(known_answer_plant(B=B, R=R), tau=tau)
    zero_h = known_answer_plant(B=B, R=R, H=[[0.0] * 3] * 2, E2=E2, **E)
    ctrl = StochasticLQR(zero_h, tau=tau)
    torch.testing.assert_close(ctrl.P, lqr.P, rtol=1e-9, atol=1e-12)
    torch.testing.assert_close(ctrl.K, lqr.K, rtol=1e-9, atol=1e-12)
    example1_h = known_answer_plant(B=B, R=R, H=[[0.1, 0.0, 0.1], [0.0, 1.0, 0.0]], E2=E2, **E)
    system = noisy_system(example1_h, tau, "uniform")
    assert np.any(system.Phi1) and np.any(system.Gamma1)
    sol = solve(dataclasses.replace(system, sigma2=0.0))
    np.testing.assert_allclose(sol.P, lqr.P.numpy(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sol.K, lqr.K.numpy(), rtol=1e-9, atol=1e-12)


def _draws(law: str, shape: tuple[int, ...], gen: torch.Generator) -> torch.Tensor:
    u = torch.rand(shape, generator=gen, dtype=DTYPE)
    return 2 * u - 1 if law == "uniform" else torch.cos(2 * math.pi * u)


@pytest.mark.parametrize("law", ["uniform", "arcsine"])
def test_monte_carlo_mean_cost(compose_cfg, law):
    """Example 1 at τ = 2 with F(k) = f(k) I, f i.i.d. from the law per path: the mean J of eq. (2) over
    4000 paths of 200 steps of the true plant's own step matches the predicted value within 3 standard
    errors (the truncated tail is below 1e-12 at ρ_ms ≈ 0.5)."""
    from dhp_torch.plants import build_plant

    plant = build_plant(compose_cfg("evaluate", ["plant=example1"]).plant)
    tau, paths, steps = 2, 4000, 200
    ctrl = StochasticLQR(plant, delay=ConstantDelay(tau), distribution=law)
    window = plant.initial_history(tau).expand(paths, tau + 1, plant.n).clone()  # newest first
    predicted = ctrl.value(window[:1]).item()
    f = _draws(law, (steps, paths), torch.Generator().manual_seed(0))
    J = torch.zeros(paths, dtype=DTYPE)
    Q, R = plant.Q, plant.R
    for k in range(steps):
        x, x_del = window[:, 0], window[:, tau]
        u = ctrl(k, x_del, window)
        J += ((x @ Q) * x).sum(-1) + ((u @ R) * u).sum(-1) - plant.gamma2 * (x_del * x_del).sum(-1)
        plant.F = lambda _k, fk=f[k]: fk  # one independent draw per path and step
        x_next = plant.step(x, x_del, u, torch.full((paths,), k))
        window = torch.cat((x_next[:, None], window[:, :-1]), dim=1)
    mean, se = J.mean().item(), J.std().item() / math.sqrt(paths)
    assert abs(mean - predicted) < 3 * se, (mean, se, predicted)


def test_no_mean_square_stabilising_gain():
    """x(k+1) = 1.2 x(k−1) + u + f·1.5·x(k−1): no gain touches the noise, so E x² grows by at least
    σ²·1.5² per step, 0.75 < 1 under the uniform law (exists), 1.125 > 1 under arcsine (does not)."""
    plant = _scalar_plant(A=0.0, Ad=1.2, B=1.0, H=1.0, E1=0.0, Ed=1.5, E2=0.0)
    assert _scalar_root(1.2, 1.0, 1.5, 0.0, 0.9, 1.0, SIGMA2["arcsine"]) is None
    assert stochastic_lqr_exists(plant, 1, "uniform") == (True, "")
    ok, reason = stochastic_lqr_exists(plant, 1, "arcsine")
    assert not ok and "diverges" in reason
    with pytest.raises(ConfigError, match=r"controller\.distribution.*arcsine.*τ = 1 \(delay\.tau\)") as err:
        StochasticLQR(plant, delay=ConstantDelay(1), distribution="arcsine")
    assert "\n" not in str(err.value)
    assert StochasticLQR(plant, tau=1, distribution="uniform").ms_radius < 1


def test_refusals():
    """No uncertainty structure → 'controller'; an unknown law → 'controller.distribution'; a delay
    whose augmented state does not fit in memory → the delay's key."""
    plant = known_answer_plant()
    assert plant.uncertainty_structure() is None
    with pytest.raises(ConfigError, match=r"'controller'.*uncertainty structure"):
        StochasticLQR(plant, tau=2)
    with pytest.raises(ConfigError, match=r"controller\.distribution.*uniform, arcsine"):
        StochasticLQR(plant, tau=2, distribution="gaussian")
    with pytest.raises(ConfigError, match=r"controller\.tau"):
        StochasticLQR(plant)
    declared = known_answer_plant(H=[[0.1], [0.0]], E1=[[1.0, 1.0]], E2=[[0.5]], Ed=[[0.0, 1.0]])
    with pytest.raises(ConfigError, match=r"controller\.tau.*n\(τ\+1\) = 20002 states.*memory"):
        StochasticLQR(declared, tau=10_000)  # N⁴ numbers of ρ_ms and the Lyapunov solve: refused at once


def test_scalar_is_uniform_and_info(compose_cfg):
    """``scalar`` (algo.distribution's name) is the uniform law; info() reports K, σ², the law, ρ_ms."""
    from dhp_torch.plants import build_plant

    plant: Plant = build_plant(compose_cfg("evaluate", ["plant=example1"]).plant)
    a = StochasticLQR(plant, tau=2, distribution="scalar")
    b = StochasticLQR(plant, tau=2, distribution="uniform")
    torch.testing.assert_close(a.K, b.K, rtol=0, atol=0)
    info = a.info()
    assert info["distribution"] == "uniform" and info["sigma2"] == SIGMA2["uniform"]
    assert info["K"] == a.K.tolist() and info["ms_radius"] == a.ms_radius < 1
