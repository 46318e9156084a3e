"""A deployed controller reads x(k−τ(k)): the evaluation against a closed loop written out by hand."""

from __future__ import annotations

import numpy as np
import torch

from dhp_torch import make_plant
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.dynamics.state import CurrentState
from dhp_torch.evaluate import evaluation
from dhp_torch.models.networks import ActionNet
from dhp_torch.runs.checkpoint import NetworkController
from tests.helpers import linear_net


def test_trained_controller_is_fed_the_delayed_state():
    """Example 1 (Ad ≠ 0, F(k) = cos k, γ² = 0.1) at τ = 2 under u = K_x x(k) + K_d x(k−2), an action
    network equal to that law: the evaluation's states and J equal a numpy loop of eq. (1) and (2).
    Feeding the controller zeros for x(k−τ) (a mutant) changes both."""
    plant = make_plant("example1")
    K = torch.tensor([[0.1, -0.6, -0.5, -0.3]], dtype=torch.float64)  # [K_x | K_d]
    controller = NetworkController(linear_net(ActionNet, K, eps=1e-6), CurrentState(2))
    metrics, traj = evaluation(plant, controller, ConstantDelay(2))

    A, Ad, B = (plant.A.numpy(), plant.Ad.numpy(), plant.B.numpy())
    H, E1, E2, Ed = (M.numpy() for M in (plant.H, plant.E1, plant.E2, plant.Ed))
    Kx, Kd = K.numpy()[:, :2], K.numpy()[:, 2:]
    x0 = np.array([1.0, -1.0])
    xs, J = [x0, x0, x0], 0.0  # φ(−2), φ(−1), φ(0) = x0
    for k in range(plant.horizon):
        x, x_del = xs[-1], xs[-3]
        u = Kx @ x + Kd @ x_del
        F = np.cos(k)
        J += x @ x + u @ u - 0.1 * x_del @ x_del
        xs.append((A + F * H @ E1) @ x + (Ad + F * H @ Ed) @ x_del + (B + F * H @ E2) @ u)
    np.testing.assert_allclose(traj.x[0].numpy(), np.array(xs[2:]), rtol=1e-8, atol=1e-8)
    assert metrics["cost"] == np.float64(J) or abs(metrics["cost"] - J) < 1e-8 * abs(J)
