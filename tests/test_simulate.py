"""Closed-loop simulator and the exact-delay LQR known answer."""

from __future__ import annotations

import control
import numpy as np
import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR, OutputFeedback, ZeroController, augment
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import build_plant


def test_simulator_records_delayed_states_and_tau(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example1"]).plant)
    delay = RandomDelay(1, 5, seed=2)
    traj = simulate(plant, ZeroController(plant), delay, horizon=30)
    assert traj.x.shape == (1, 31, 2) and traj.u.shape == (1, 30, 1) and traj.tau.shape == (30,)
    np.testing.assert_array_equal(traj.tau, delay.sequence(30))
    x = traj.x[0]
    for k in range(30):
        s = k - int(traj.tau[k])
        expected = x[s] if s >= 0 else plant.x0
        torch.testing.assert_close(traj.x_del[0, k], expected)
        torch.testing.assert_close(
            x[k + 1],
            plant.step(x[k : k + 1], traj.x_del[0, k : k + 1], traj.u[0, k : k + 1], torch.tensor([k]))[0],
        )


def test_simulator_batched_histories_match_single_runs(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example2"]).plant)
    lqr = AugmentedLQR(plant, tau=2)
    phi = torch.randn(5, 3, 3, dtype=torch.float64) * 0.5
    batched = simulate(plant, lqr, ConstantDelay(2), horizon=40, phi=phi)
    for i in range(5):
        single = simulate(plant, lqr, ConstantDelay(2), horizon=40, phi=phi[i : i + 1])
        torch.testing.assert_close(batched.x[i], single.x[0], rtol=0, atol=1e-14)


def test_simulator_flags_divergence(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example1"]).plant)
    traj = simulate(plant, OutputFeedback(plant, F=-50.0, outputs=[1]), ConstantDelay(1), horizon=60)
    assert bool(traj.diverged[0])
    assert torch.isnan(traj.x[0, -1]).all()
    stable = simulate(plant, AugmentedLQR(plant, tau=1), ConstantDelay(1), horizon=60)
    assert not bool(stable.diverged[0])


def test_the_divergence_limit_is_relative_to_the_start(compose_cfg):
    """From x0 of scale 1e-3 a run has diverged once a state is 1e6 times its start (1e3), not only at
    the absolute 1e6; from the paper's x0 (scale 1) the limit is 1e6 as before. Open loop u = 0 on
    x(k+1) = 2 x(k): 1e-3 · 2^k passes 1e3 at k = 20 and 1e6 only at k = 30."""
    overrides = ["plant=example1", "plant.A=[[2.0, 0.0], [0.0, 2.0]]", "plant.Ad=[[0.0, 0.0], [0.0, 0.0]]"]
    cfg = compose_cfg("evaluate", [*overrides, "plant.uncertainty.kind=zero", "plant.x0=[0.001, 0.001]"])
    plant = build_plant(cfg.plant)
    traj = simulate(plant, ZeroController(plant), ConstantDelay(1), horizon=25)
    assert bool(traj.diverged[0])
    assert not torch.isnan(traj.x[0, 19]).any() and torch.isnan(traj.x[0, 20]).all()
    big = build_plant(compose_cfg("evaluate", [*overrides, "plant.uncertainty.kind=zero"]).plant)
    assert not bool(
        simulate(big, ZeroController(big), ConstantDelay(1), horizon=19).diverged[0]
    )  # 2^19 < 1e6
    assert bool(simulate(big, ZeroController(big), ConstantDelay(1), horizon=20).diverged[0])  # 2^20 > 1e6


def test_augment_shapes_and_tau_zero():
    A, Ad, B = np.eye(2), 0.5 * np.eye(2), np.ones((2, 1))
    Phi, Gamma = augment(A, Ad, B, 3)
    assert Phi.shape == (8, 8) and Gamma.shape == (8, 1)
    np.testing.assert_array_equal(Phi[2:4, 0:2], np.eye(2))
    np.testing.assert_array_equal(augment(A, Ad, B, 0)[0], A + Ad)


@pytest.mark.parametrize("plant_name", ["example1", "example2", "reactor"])
@pytest.mark.parametrize("tau", [0, 1, 3])
def test_lqr_cost_equals_value_on_nominal_linear_plant(compose_cfg, plant_name, tau):
    """Known answer: J(simulated, long horizon) = z0ᵀPz0 − γ² Σ_{s=−τ}^{−1} φ(s)ᵀφ(s)."""
    overrides = [f"plant={plant_name}"]
    overrides += (
        ["plant.rho=0"] if plant_name == "reactor" else ["plant.uncertainty.kind=zero", "plant.f=zero"]
    )
    overrides += (
        ["plant.history=[[0.3,-0.2],[0.5,0.1],[-0.4,0.2],[1.0,-1.0]]"] if plant_name != "example2" else []
    )
    plant = build_plant(compose_cfg("evaluate", overrides).plant)
    lqr = AugmentedLQR(plant, tau=tau)
    N = 1500 if plant_name == "reactor" else 400
    traj = simulate(plant, lqr, ConstantDelay(tau), horizon=N)
    J = traj.cost(plant)
    predicted = lqr.value(plant.initial_history(tau).unsqueeze(0)).item()
    assert abs(J - predicted) <= 1e-6 * max(1.0, abs(predicted))


def test_lqr_matches_python_control_riccati(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example1"]).plant)
    lqr = AugmentedLQR(plant, tau=2)
    Phi, Gamma, R, P = lqr.Phi, lqr.Gamma, plant.R.numpy(), lqr.P.numpy()
    residual = (
        Phi.T @ P @ Phi
        - P
        - Phi.T @ P @ Gamma @ np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)
        + lqr.Qz
    )
    assert np.abs(residual).max() < 1e-9
    K, _, _ = control.dlqr(Phi, Gamma, lqr.Qz, R)
    np.testing.assert_allclose(lqr.K.numpy(), K, atol=1e-12)
