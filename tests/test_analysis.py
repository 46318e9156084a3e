"""The analysis stage (dhp_torch/analysis.py): gains at the origin, the closed loop's spectral radius."""

from __future__ import annotations

import numpy as np
import numpy.polynomial.polynomial as P
import pytest
import torch

from dhp_torch import make_plant
from dhp_torch.analysis import closed_loop, linearize, spectral_radius
from dhp_torch.networks import ActionNet
from dhp_torch.state import CurrentState, WindowState
from tests.helpers import linear_net


def _radius_by_hand(A, Ad, B, Kx, Kd, tau) -> float:
    """max |λ| over the roots of det(λ^τ (λI − A − B K_x) − (Ad + B K_d)) = 0 (n = 2), the characteristic
    equation of x(k+1) = (A + B K_x) x(k) + (Ad + B K_d) x(k−τ), expanded as polynomials in λ."""
    M1, M0 = A + B @ Kx, Ad + B @ Kd

    def entry(i, j):  # λ^{τ+1} δ_ij − λ^τ M1_ij − M0_ij, coefficients lowest first
        c = np.zeros(tau + 2)
        c[tau + 1] += float(i == j)
        c[tau] -= M1[i, j]
        c[0] -= M0[i, j]
        return c

    det = P.polysub(P.polymul(entry(0, 0), entry(1, 1)), P.polymul(entry(0, 1), entry(1, 0)))
    return float(np.abs(P.polyroots(det)).max())


@pytest.mark.parametrize("tau", [1, 2, 3])
def test_spectral_radius_against_the_characteristic_equation(tau):
    """Example 1's nominal A, Ad (≠ 0), B; gains on x(k) and x(k−τ) read off an action network."""
    plant = make_plant("example1")
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    K = torch.tensor([[0.2, -0.7, -0.1, -0.25]], dtype=torch.float64)
    gains = linearize(linear_net(ActionNet, K, eps=1e-6), CurrentState(2), 2)
    np.testing.assert_allclose(gains[0], K.numpy(), rtol=1e-6, atol=1e-9)
    Kx, Kd = gains[0][:, :2], gains[0][:, 2:]
    got = spectral_radius(closed_loop(A, Ad, B, gains[0], tau, window=False))
    assert got == pytest.approx(_radius_by_hand(A, Ad, B, Kx, Kd, tau), rel=1e-9)


def test_window_gains_act_on_their_lags():
    """The window view's gains K_j act on x(k−j): [K_0, 0, K_2] at τ = 2 is the paper's [K_x, K_d]."""
    plant = make_plant("example1")
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    Kx, Kd = np.array([[0.2, -0.7]]), np.array([[-0.1, -0.25]])
    K = torch.tensor(np.hstack((Kx, np.zeros((1, 2)), Kd)), dtype=torch.float64)
    gains = linearize(linear_net(ActionNet, K, eps=1e-6), WindowState(n=2, b=2), 2)
    np.testing.assert_allclose(gains[0], K.numpy(), rtol=1e-6, atol=1e-9)
    got = spectral_radius(closed_loop(A, Ad, B, gains[0], 2, window=True))
    assert got == pytest.approx(_radius_by_hand(A, Ad, B, Kx, Kd, 2), rel=1e-9)
