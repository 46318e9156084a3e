"""A window action that also reads x(k−τ(k)) (``algo.action_delayed``): one controller for several delays.

The action sees [z(k), x(k−τ(k))], so it knows the delay at run time as the paper's action does, and a
linear action is u = K z + M x(k−τ): its gain on the window is K + M in block τ. The claims: the input
is the window and the delayed state of each row's own τ; the linearisation at a constant τ puts M in
block τ; eq. (28) is solved at each state's own τ (also beside a per-delay critic); the setting
survives a save, a load, the predict API and an export (a wrong setting: tests/test_per_delay.py).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.dhp import DHP
from dhp_torch.analysis.closed_loop import closed_loop, linearize, spectral_radius
from dhp_torch.dynamics.delays import ConstantDelays
from dhp_torch.dynamics.state import WindowState, build_state, delayed, from_info
from dhp_torch.models.networks import ActionNet, ModelNet
from tests.helpers import box_batch, known_answer_plant, linear_net
from tests.test_analysis import _radius_by_hand
from tests.test_per_delay import DELAYS, _critic, _plain, _under


def test_the_action_reads_the_window_and_each_rows_delayed_state():
    view = build_state("window", 2, 3, delayed=True)
    assert (view.critic_in, view.action_in) == (8, 10) and view.history_len == 3
    window = torch.randn(2, 5, 4, 2, dtype=torch.float64)
    tau = torch.tensor([[1, 3, 0, 2, 3], [2, 2, 1, 0, 3]])
    inputs = view.action_input(window, delayed(window, tau))
    torch.testing.assert_close(inputs[..., :8], view.critic_input(window), rtol=0, atol=0)
    for e in range(2):
        for i in range(5):
            torch.testing.assert_close(inputs[e, i, 8:], window[e, i, tau[e, i]], rtol=0, atol=0)
    plain = build_state("window", 2, 3)
    assert plain.action_in == 8
    assert torch.equal(plain.action_input(window, window[..., 0, :]), inputs[..., :8])
    assert from_info(view.info(), 2) == view and from_info(plain.info(), 2) == plain
    assert "delayed" not in plain.info()  # an older run's record reads as before


@pytest.mark.parametrize("tau", [1, 2, 3])
def test_linearisation_puts_the_delayed_gain_in_block_tau(tau):
    """u = K_0 x(k) + M x(k−τ): at a constant τ the window gain is [K_0, 0, …, M at block τ, …], and the
    loop's spectral radius is the paper's [K_x, K_d] loop computed by hand (Example 1's Ad ≠ 0)."""
    plant = known_answer_plant()
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    Kx, M = np.array([[0.2, -0.7]]), np.array([[-0.1, -0.25]])
    K = torch.tensor(np.hstack((Kx, np.zeros((1, 6)), M)), dtype=torch.float64)  # on [z(k), x(k−τ)]
    view = WindowState(n=2, b=3, delayed=True)
    gains = linearize(linear_net(ActionNet, K, eps=1e-6), view, 2, tau)
    want = np.zeros((1, 8))
    want[:, :2] = Kx
    want[:, 2 * tau : 2 * tau + 2] += M
    np.testing.assert_allclose(gains[0], want, rtol=1e-6, atol=1e-9)
    got = spectral_radius(closed_loop(A, Ad, B, gains[0], tau, window=True))
    assert got == pytest.approx(_radius_by_hand(A, Ad, B, Kx, M, tau), rel=1e-8)


def _setting(count: int, seed: int, per_delay: bool):
    plant = known_answer_plant()
    schedule = ConstantDelays(list(DELAYS), block=8)
    algo = DHP(plant, schedule, state="window", action_delayed=True)
    batch = box_batch(plant, schedule, algo.window_len, count=count, seed=seed, scale=0.3)
    torch.manual_seed(1)
    model = ModelNet(plant.n, plant.m, hidden=6)
    critic = _critic(algo.view.critic_in, hidden=5, seed=2)
    if not per_delay:
        critic = _plain(critic, 0)
    with torch.no_grad():
        critic.w.mul_(0.1)  # a near-quadratic V̂: the Newton iteration converges
        critic.l.mul_(0.3)
    return plant, algo, batch, model, critic


def test_an_action_that_knows_the_delay_is_solved_at_each_states_own_delay():
    """Beside a per-delay critic, (28) at a state of delay τ is the target of τ's own block alone (not the
    mean over the delays, which an action blind to τ must take)."""
    plant, algo, batch, model, critic = _setting(count=40, seed=5, per_delay=True)
    assert algo.view.delayed and set(batch.tau.unique().tolist()) == set(DELAYS)
    u = torch.randn(1, 40, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 0.3
    target = algo.action_target(critic, model, batch, u)
    solution = algo.action_solution(critic, model, batch, u, steps=8)
    assert (solution.abs() < plant.box_u).all()
    for slot, tau in enumerate(DELAYS):
        rows = batch.tau == tau
        own = _plain(critic, slot)
        torch.testing.assert_close(target[rows], algo.action_target(own, model, batch, u)[rows])
        torch.testing.assert_close(solution[rows], algo.action_target(own, model, batch, solution)[rows])
    blind = DHP(plant, ConstantDelays(list(DELAYS), block=8), state="window")  # the mean over the delays
    parts = [blind.action_target(_plain(critic, j), model, _under(batch, t), u) for j, t in enumerate(DELAYS)]
    assert not torch.allclose(target, sum(parts) / len(parts), atol=1e-4)


def test_a_range_training_with_the_delayed_action_saves_loads_predicts_and_exports(compose_cfg, tmp_path):
    """End to end (tiny, taus1_4): the loaded controller reads [z(k), x(k−τ(k))], predict() takes x_del or
    the appended flat state, the exported file computes the same u, and a tampered view is refused."""
    from dhp_torch import train
    from dhp_torch.api import load
    from dhp_torch.config import ConfigError
    from dhp_torch.plants import build_plant
    from dhp_torch.runs.checkpoint import NETWORKS_FILE, trained_controller
    from tests.test_train import TINY

    cfg = compose_cfg(
        "train", [*TINY, "algo=dhp_window", "delay=taus1_4", "algo.action_delayed=true", "verify.histories=2"]
    )
    train.run(cfg, out_dir=tmp_path / "run")
    agent = load(tmp_path / "run")
    assert agent.view == WindowState(n=2, b=4, delayed=True) and agent.action.in_dim == 12
    rng = np.random.default_rng(0)
    z, x_del = rng.uniform(-1, 1, (6, 5, 2)), rng.uniform(-1, 1, (6, 2))
    u = agent.predict(z, x_del, unverified=True)
    with torch.no_grad():
        want = agent.action(torch.as_tensor(np.hstack((z.reshape(6, 10), x_del)))).numpy()
    np.testing.assert_allclose(u, want, rtol=0, atol=1e-14)
    np.testing.assert_allclose(
        agent.predict(np.hstack((z.reshape(6, 10), x_del)), unverified=True), u, rtol=0, atol=0
    )
    assert not np.allclose(agent.predict(z, np.zeros((6, 2)), unverified=True), u)  # x(k−τ) is read
    with pytest.raises(ValueError, match="delayed state"):
        agent.predict(z.reshape(6, 10), unverified=True)
    A, Ad, B = (M.numpy() for M in agent.plant.nominal_linear())
    analysis = agent.analyze(histories=1, F_values=2, F_sequences=1, schedules=1, restarts=1, iterations=5)
    for tau in (1, 4):  # the loop at τ has the gain of x(k−τ) in block τ
        K = linearize(agent.action, agent.view, 2, tau)[0]
        radius = spectral_radius(closed_loop(A, Ad, B, K, tau, window=True))
        assert float(np.abs(agent.linearize(on="nominal", tau=tau).poles()).max()) == pytest.approx(radius)
        assert analysis["spectral_radius"]["nominal"][str(tau)][0] == pytest.approx(radius, rel=1e-9)
        np.testing.assert_allclose(analysis["linearization"]["gains"][str(tau)][0], K)
    K1, K4 = (np.array(analysis["linearization"]["gains"][t][0]) for t in ("1", "4"))
    assert not np.allclose(K1, K4)  # the gains differ with the delay: the test can tell
    record = agent.export(tmp_path / "policy.onnx", dtype="float64", unverified=True)
    assert record["input"]["shape"] == ["batch", 12] and record["max_abs_error"] < 1e-9
    path = tmp_path / "run" / NETWORKS_FILE
    payload = torch.load(path, weights_only=False)
    payload["meta"]["state"]["delayed"] = "yes"
    torch.save(payload, path)
    with pytest.raises(ConfigError) as info:
        trained_controller(build_plant(cfg.plant), None, str(tmp_path / "run"))
    assert info.value.key == "controller.run_dir" and "damaged" in str(info.value)
