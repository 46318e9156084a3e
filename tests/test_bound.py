"""The clairvoyant bound J*: a known answer on a linear plant, ≤ every controller, the simulator's τ(k)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dhp_torch import make_plant
from dhp_torch.algorithms.classical import AugmentedLQR, ZeroController
from dhp_torch.analysis.bound import _starts, clairvoyant_bound, rollout, stabilised
from dhp_torch.analysis.clairvoyant import Clairvoyant
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.evaluate import evaluation

# φ oldest first, φ(0) = x0 of Example 1: distinct states, so that an error in their order shows
HISTORY = [[0.4, 0.9], [-0.7, 0.2], [0.5, -0.3], [1.0, -1.0]]


def riccati_bound(plant, tau: int, phi: np.ndarray, N: int) -> float:
    """min over u(0…N−1) of eq. (2) for Example 1 (f = 0, F(k) = cos k) under a constant τ ≥ 1.

    A time-varying LQ problem on z(k) = [x(k), …, x(k−τ)]: z(k+1) = Φ(k) z(k) + Γ(k) u(k) with
    Φ(k)'s first block row [A + F(k)HE1, 0, …, 0, Ad + F(k)HEd], Γ(k) = [B + F(k)HE2; 0], stage weight
    blkdiag(Q, 0, …, 0, −γ²I) (the −γ² x(k−τ)ᵀx(k−τ) term, φ's where k−τ < 0) and R; backward
    Riccati recursion from P(N) = 0, J* = z(0)ᵀP(0)z(0). ``phi`` is φ(0), φ(−1), … newest first.
    """
    A, Ad, B, H, E1, E2, Ed = (
        M.numpy() for M in (plant.A, plant.Ad, plant.B, plant.H, plant.E1, plant.E2, plant.Ed)
    )
    Q, R, gamma2 = plant.Q.numpy(), plant.R.numpy(), plant.gamma2
    n, m = B.shape
    nz = n * (tau + 1)
    Qz = np.zeros((nz, nz))
    Qz[:n, :n] = Q
    Qz[-n:, -n:] -= gamma2 * np.eye(n)
    P = np.zeros((nz, nz))
    for k in reversed(range(N)):
        F = np.cos(k)
        Phi = np.zeros((nz, nz))
        Phi[:n, :n] = A + F * H @ E1
        Phi[:n, -n:] = Ad + F * H @ Ed
        Phi[n:, :-n] = np.eye(n * tau)
        Gamma = np.zeros((nz, m))
        Gamma[:n] = B + F * H @ E2
        K = np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)
        P = Qz + Phi.T @ P @ Phi - Phi.T @ P @ Gamma @ K
    z0 = phi[: tau + 1].reshape(-1)
    return float(z0 @ P @ z0)


AD_ASYMMETRIC = [[0.3, 0.2], [-0.1, 0.3]]  # Example 1's Ad is symmetric: this one shows a transpose


@pytest.mark.parametrize(("tau", "Ad"), [(1, None), (3, AD_ASYMMETRIC)])
def test_bound_is_the_time_varying_riccati_optimum(tau, Ad):
    """Example 1 (Ad ≠ 0, γ² = 0.1, F(k) = cos k ≠ 0) from a non-constant φ: J* is the exact optimum.

    τ = 1 takes φ from the plant's history, τ = 3 (with an asymmetric Ad) from the ``phi`` argument.
    """
    phi = np.array(HISTORY[::-1])  # newest first
    if Ad is None:
        plant = make_plant("example1", horizon=20, history=HISTORY)
        bound = clairvoyant_bound(plant, ConstantDelay(tau))
    else:
        plant = make_plant("example1", horizon=20, Ad=Ad)
        bound = clairvoyant_bound(plant, ConstantDelay(tau), phi=torch.as_tensor(phi))
    J_ref = riccati_bound(plant, tau, phi, 20)
    assert bound.converged
    assert bound.J == pytest.approx(J_ref, rel=1e-6)
    torch.testing.assert_close(bound.phi, torch.as_tensor(phi[: tau + 1]), rtol=0, atol=0)


def test_the_starts_and_the_best_of_them():
    """Starts: the LQR's closed loop and u = 0 exactly; J* is the best start's J, also when they differ."""
    plant = make_plant("example2", horizon=20)
    delay = ConstantDelay(2)
    lqr = AugmentedLQR(plant, delay)
    phi, tau = plant.initial_history(2), delay.sequence(20)
    closed = simulate(plant, lqr, delay, horizon=20)
    u0, names = _starts(closed.u[0], 4, 0)
    assert names == ["lqr", "zero", "lqr+noise1", "lqr+noise2"]
    torch.testing.assert_close(u0[1], torch.zeros(20, 1, dtype=torch.float64), rtol=0, atol=0)
    # the stabilised parametrisation plays exactly the starts' inputs
    v0 = stabilised(plant, u0, phi, tau, lqr.K)
    u, J = rollout(plant, v0, phi, tau, lqr.K)[1], rollout(plant, u0, phi, tau)[0]
    torch.testing.assert_close(u, u0, rtol=0, atol=1e-12)
    assert J[0] == pytest.approx(closed.cost(plant), rel=1e-12)
    assert J[1] == pytest.approx(
        simulate(plant, ZeroController(plant), delay, horizon=20).cost(plant), rel=1e-12
    )
    bound = clairvoyant_bound(plant, delay, horizon=20, iterations=1)
    assert np.ptp(bound.costs) > 1e-3  # one iteration: the starts have not met
    assert bound.J == pytest.approx(min(bound.costs), rel=1e-12)
    assert not bound.converged


def test_bound_is_below_lqr_and_zero_on_the_nonlinear_plant():
    """Example 2 (f ≠ 0, F(k) = sin k, τ = 2): J* ≤ J of the LQR and of u = 0; J* is the rollout's J."""
    plant = make_plant("example2", horizon=40)
    delay = ConstantDelay(2)
    bound = clairvoyant_bound(plant, delay, restarts=3)
    J_lqr = simulate(plant, AugmentedLQR(plant, delay), delay).cost(plant)
    J_zero = simulate(plant, ZeroController(plant), delay).cost(plant)
    assert bound.J < J_lqr < J_zero
    # the optimiser's differentiable rollout and the simulator agree on the cost of the optimum
    assert bound.J == pytest.approx(min(bound.costs), rel=1e-12)
    assert bound.converged and len(bound.costs) == bound.restarts == 3


def test_diverging_starts_are_dropped():
    """Example 2 from 2·x0: u = 0 diverges (its cost is inf) yet J* is found, below the LQR's J;
    from 3·x0 every start diverges and the bound says so (inf, not converged) at once."""
    plant = make_plant("example2", horizon=45, x0=[2.0, -2.0, 2.0])
    delay = ConstantDelay(2)
    bound = clairvoyant_bound(plant, delay, restarts=2)
    assert bound.costs[1] == np.inf and np.isfinite(bound.J) and bound.converged
    assert bound.J < simulate(plant, AugmentedLQR(plant, delay), delay).cost(plant)
    # the rollout stays finite past the divergence limit (clamped there) and flags the run
    phi, tau = plant.initial_history(2), delay.sequence(80)
    J, _, diverged = rollout(plant, torch.zeros(1, 80, 1, dtype=torch.float64), phi, tau)
    assert bool(diverged[0]) and bool(torch.isfinite(J).all())
    hopeless = clairvoyant_bound(make_plant("example2", horizon=45, x0=[3.0, -3.0, 3.0]), delay, restarts=2)
    assert hopeless.J == np.inf and not hopeless.converged and hopeless.iterations == 0


def test_random_schedule_is_the_simulators():
    """Rand[1,5]: the bound sees the τ(k) a closed-loop evaluation sees, and its J is the evaluation's."""
    plant = make_plant("example1", horizon=30, history=[[0.2, 0.1]] * 5 + [[1.0, -1.0]])
    delay = RandomDelay(1, 5, seed=3)
    controller = Clairvoyant(plant, delay, restarts=2)
    bound = controller.bound
    closed = simulate(plant, AugmentedLQR(plant, delay), delay)
    assert np.unique(bound.tau).size > 1
    np.testing.assert_array_equal(bound.tau, closed.tau)
    assert bound.J == pytest.approx(min(bound.costs), rel=1e-12)  # the rollout used the same τ(k)
    assert bound.J < closed.cost(plant)
    metrics, _ = evaluation(plant, controller, delay)
    assert metrics["cost"] == bound.J == metrics["controller_info"]["J_star"]


def test_clairvoyant_refuses_another_run():
    plant = make_plant("example1", horizon=20)
    delay = ConstantDelay(2)
    controller = Clairvoyant(plant, delay, restarts=1, iterations=20)
    with pytest.raises(ValueError, match="initial history"):
        simulate(plant, controller, delay, x0=[1.0, 1.0])
    with pytest.raises(ValueError, match="valid only"):
        simulate(plant, controller, RandomDelay(0, 2, seed=1))
    with pytest.raises(ValueError, match="valid only"):
        simulate(make_plant("example1", horizon=20, uncertainty={"kind": "zero"}), controller, delay)
    with pytest.raises(ValueError, match="k = 0 … 19"):
        simulate(plant, controller, delay, horizon=21)
    assert simulate(plant, controller, delay).cost(plant) == controller.bound.J


@pytest.mark.parametrize("key", ["restarts", "iterations"])
def test_settings_are_checked(key):
    with pytest.raises(ConfigError, match=rf"controller\.{key}"):
        Clairvoyant(make_plant("example1", horizon=5), ConstantDelay(1), **{key: 0})


def test_evaluate_app_reports_the_bound(compose_cfg, tmp_path):
    from dhp_torch import evaluate

    cfg = compose_cfg(
        "evaluate", ["controller=clairvoyant", "plant=example1", "delay=tau2", "plant.horizon=20"]
    )
    metrics = evaluate.run(cfg, out_dir=tmp_path)
    plant = make_plant("example1", horizon=20)
    assert metrics["controller"] == "clairvoyant"
    assert metrics["cost"] == pytest.approx(
        riccati_bound(plant, 2, plant.initial_history(2).numpy(), 20), rel=1e-6
    )
    assert (tmp_path / "metrics.json").is_file()


def test_open_loop_inputs_are_the_bounds():
    """The played u(k) is the optimum's (batch of two identical histories)."""
    plant = make_plant("example2", horizon=10)
    delay = ConstantDelay(1)
    controller = Clairvoyant(plant, delay, restarts=1)
    phi = plant.initial_history(1).expand(2, 2, 3)
    traj = simulate(plant, controller, delay, phi=phi)
    torch.testing.assert_close(traj.u[1], controller.bound.u, rtol=0, atol=0)


def _constrained_qp(plant, tau: int, phi: torch.Tensor, N: int, settle_by: int, beta: float) -> float:
    """min J s.t. |x_i(k)| ≤ β for k ≥ settle_by, as a QP (cvxpy): on a linear plant x(u) is affine,
    built here from N + 1 simulations of the plant's own step (u = 0 and each unit input)."""
    import cvxpy as cp

    L = tau + 1
    basis = torch.cat((torch.zeros(1, N), torch.eye(N)), dim=0).to(torch.float64)  # (N+1, N)
    states = list(phi.flip(0).unsqueeze(1).expand(-1, N + 1, -1))
    xd_all = []
    for k in range(N):
        x, x_del = states[k + L - 1], states[k + L - 1 - tau]
        xd_all.append(x_del)
        states.append(plant.step(x, x_del, basis[:, k : k + 1], torch.full((N + 1,), k)))
    X = torch.stack(states[L - 1 :], dim=1).numpy()  # (N+1 runs, N+1 steps, n)
    Xd = torch.stack(xd_all, dim=1).numpy()
    c, M = X[0], X[1:] - X[0]  # x(k) = c(k) + Σ_j u_j M[j, k]
    cd, Md = Xd[0], Xd[1:] - Xd[0]
    u = cp.Variable(N)
    Q, R, g2 = plant.Q.numpy(), float(plant.R.numpy()[0, 0]), plant.gamma2
    cons = [cp.abs(c[k] + M[:, k, :].T @ u) <= beta for k in range(settle_by, N + 1)]
    # J(u) = ½uᵀHu + gᵀu + J0 exactly (a quadratic), from the affine maps of x(k) and x(k−τ)
    H = np.zeros((N, N))
    g = np.zeros(N)
    J0 = 0.0
    for k in range(N):
        H += 2 * M[:, k, :] @ Q @ M[:, k, :].T - 2 * g2 * Md[:, k, :] @ Md[:, k, :].T
        g += 2 * M[:, k, :] @ Q @ c[k] - 2 * g2 * Md[:, k, :] @ cd[k]
        J0 += c[k] @ Q @ c[k] - g2 * cd[k] @ cd[k]
    H += 2 * R * np.eye(N)
    H = (H + H.T) / 2
    problem = cp.Problem(cp.Minimize(0.5 * cp.quad_form(u, cp.psd_wrap(H)) + g @ u + J0), cons)
    problem.solve(solver=cp.CLARABEL)
    return float(problem.value)


def test_settling_bound_is_the_constrained_optimum_on_a_linear_plant():
    """Example 1 (F(k) = cos k, Ad ≠ 0, γ² > 0) at τ = 2 from a history of distinct states: settling by
    k_s below the free optimum's own t_s costs J; the penalty solution equals an independent QP's."""
    from dhp_torch.analysis.clairvoyant import settling_bound
    from dhp_torch.core.metrics import SETTLING_BAND, settling_time

    plant = make_plant("example1", horizon=40, history=HISTORY)
    phi = plant.initial_history(3)
    free = clairvoyant_bound(plant, 2, phi=phi)

    t_free = settling_time(free.x.numpy())
    settle_by = t_free - 4  # the band binds
    result = settling_bound(plant, 2, settle_by, phi=phi)
    beta = 0.99 * SETTLING_BAND * float(phi[0].abs().max())
    exact = _constrained_qp(plant, 2, phi[:3], plant.horizon, settle_by, beta)
    t_s = settling_time(result.x.numpy())
    assert t_s is not None and t_s <= settle_by
    assert exact > free.J * (1 + 1e-4)  # the constraint costs something: the test can see the band
    assert result.J == pytest.approx(exact, rel=1e-4)
    assert result.lower <= exact * (1 + 1e-6) and result.lower == pytest.approx(exact, rel=1e-4)
    assert result.free == pytest.approx(free.J) and result.free_settling_time == t_free
