"""An action scheduled on the delay (``algo.action.per_delay``): one controller for measured delays.

û(X, τ) = (tanh layer)(X) + K_τᵀ X, the tanh layer shared and one gain K_τ per delay of the training
schedule (for a phase-aware action one scheduled gain K_τ(θ) per delay). The controller reads τ(k) at run
time: the simulator, the env rollout and ``predict(..., tau=…)`` hand it over. The claims: each row uses
its own τ's gain (also beside the clock), the Levenberg–Marquardt normal matrix of that form is JᵀΩJ,
eq. (28) is solved at each state's own τ, the simulator's τ(k) reaches the law, the linearisation at τ
is K_τ, and a run saves, loads, predicts (only with τ) and exports a file that reads τ(k) last.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.adp import knows_delay
from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.dhp import DHP
from dhp_torch.analysis.closed_loop import linearize
from dhp_torch.dynamics.delays import ConstantDelay, ConstantDelays
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.dynamics.state import build_state
from dhp_torch.models.networks import ActionNet, ModelNet
from dhp_torch.runs.checkpoint import NetworkController
from dhp_torch.variants.phase import harmonics
from tests.helpers import box_batch, known_answer_plant
from tests.test_per_delay import DELAYS, _critic, _plain

CLOCK = 2


def _action(in_dim: int, phase: int = 0, members: int = 1, seed: int = 0) -> ActionNet:
    torch.manual_seed(seed)
    net = ActionNet(
        in_dim, 1, hidden=3, members=members, linear=True, per_delay=True, delays=DELAYS, phase=phase
    )
    with torch.no_grad():
        net.l.uniform_(-0.5, 0.5)  # K = 0 would hide a wrong block
    return net


def test_each_row_uses_its_own_delays_gain_and_a_phase_aware_one_its_scheduled_gain():
    """û(X, τ) − tanh part = K_τᵀ X; with the clock, K_τ(θ)ᵀ X_x = Σ_j φ_j(θ) K_{τ,j}ᵀ X_x in τ's block."""
    net = _action(6, members=2)
    X = torch.randn(2, 7, 6, dtype=torch.float64)
    tau = torch.tensor([[1, 3, 3, 1, 1, 3, 3], [3, 1, 1, 3, 1, 1, 3]])
    tanh_part = net(X, tau) - net.linear_features(X, tau) @ net.l
    for slot, t in enumerate(DELAYS):
        rows = tau == t
        gain = net.l[:, slot * 6 : (slot + 1) * 6]  # (members, in, m)
        want = tanh_part + X @ gain
        torch.testing.assert_close(net(X, tau)[rows], want[rows], rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="tau"):
        net(X)
    phased = _action(6 + CLOCK, phase=2, seed=1)
    assert phased.l.shape == (1, len(DELAYS) * 5 * 6, 1)
    theta = torch.rand(9, dtype=torch.float64) * 6.28
    Xc = torch.cat((torch.randn(9, 6, dtype=torch.float64), torch.stack((theta.cos(), theta.sin()), -1)), -1)
    taus = torch.tensor([1, 3, 1, 3, 3, 1, 1, 3, 1])
    lin = phased.linear_features(Xc, taus) @ phased.l[0]
    phi = harmonics(Xc[:, -CLOCK:], 2)  # (9, 5)
    blocks = phased.l[0].reshape(len(DELAYS), 5, 6, 1)
    for i in range(9):
        K = blocks[DELAYS.index(int(taus[i]))]  # (5, 6, 1): the scheduled gain of row i's delay
        want = torch.einsum("j,jxm,x->m", phi[i], K, Xc[i, :-CLOCK])
        torch.testing.assert_close(lin[i], want, rtol=0, atol=1e-14)
    zero = torch.cat((torch.zeros(9, 6, dtype=torch.float64), Xc[:, -CLOCK:]), -1)
    assert torch.equal(phased(zero, taus), torch.zeros(9, 1, dtype=torch.float64))  # û(0, θ, τ) = 0


def test_phase_aware_per_delay_gauss_newton_matrix_is_jt_omega_j():
    from dhp_torch.models.lm import _anchor_inputs, _forward, _inputs, gauss_newton

    net = _action(4 + CLOCK, phase=1, seed=2)
    g = torch.Generator().manual_seed(3)
    theta = torch.rand(1, 30, 1, generator=g, dtype=torch.float64) * 6.28
    X = torch.cat(
        (torch.rand(1, 30, 4, generator=g, dtype=torch.float64) * 2 - 1, theta.cos(), theta.sin()), -1
    )
    tau = torch.tensor(DELAYS).repeat(15).unsqueeze(0)
    T = torch.randn(1, 30, 1, generator=g, dtype=torch.float64)
    omega = torch.rand(1, 30, generator=g, dtype=torch.float64)
    omega = omega / omega.sum()
    V = torch.cat((net.v, net.b), dim=1).detach()
    W = torch.cat((net.w, net.l), dim=1).detach()
    A, grad, _ = gauss_newton(net, X, T, omega, V, W, None, tau=tau)
    Xt, Phi = _inputs(net, X), net.linear_features(X, tau)
    X0t = _anchor_inputs(net, Xt)
    sizes = [V[0].numel(), W[0].numel()]

    def f(theta):
        v, w = torch.split(theta, sizes)
        return _forward(net, Xt, v.reshape(V.shape), w.reshape(W.shape), None, Phi, X0t)[2].reshape(-1)

    flat = torch.cat((V.reshape(-1), W.reshape(-1)))
    J = torch.autograd.functional.jacobian(f, flat)
    torch.testing.assert_close(A[0], J.T @ (omega[0][:, None] * J), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(grad[0], J.T @ (omega[0] * (f(flat) - T.reshape(-1))), rtol=1e-10, atol=1e-12)


def test_an_action_scheduled_on_the_delay_is_solved_at_each_states_own_delay():
    """Beside a per-delay critic, eq. (28) at a state of delay τ is τ's own block's target alone: the
    action knows τ (as one that reads x(k−τ(k)) does), not the mean over the delays."""
    plant = known_answer_plant()
    schedule = ConstantDelays(list(DELAYS), block=8)
    algo = DHP(plant, schedule, state="window")
    scheduled = ActionNet(algo.view.action_in, 1, hidden=2, linear=True, per_delay=True, delays=DELAYS)
    assert not knows_delay(algo) and not knows_delay(algo, ActionNet(algo.view.action_in, 1, hidden=2))
    assert knows_delay(algo, scheduled)  # its linear parts' member reads τ(k)
    batch = box_batch(plant, schedule, algo.window_len, count=40, seed=5, scale=0.3)
    torch.manual_seed(1)
    model = ModelNet(plant.n, plant.m, hidden=6)
    critic = _critic(algo.view.critic_in, hidden=5, seed=2)
    with torch.no_grad():
        critic.w.mul_(0.1)
        critic.l.mul_(0.3)
    u = torch.randn(1, 40, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 0.3
    target = algo.action_target(critic, model, batch, u, knows_delay(algo, scheduled))
    for slot, tau in enumerate(DELAYS):
        rows = batch.tau == tau
        torch.testing.assert_close(
            target[rows], algo.action_target(_plain(critic, slot), model, batch, u)[rows]
        )


@pytest.mark.parametrize("tau", DELAYS)
def test_the_simulator_hands_the_controller_its_delay(tau):
    """A linear per-delay action in the window view: the closed loop under a constant τ is the loop of
    u = K_τ z(k) (a simulator that withheld τ(k), or a law that read another block, differs)."""
    plant = known_answer_plant()
    view = build_state("window", plant.n, max(DELAYS))
    net = ActionNet(view.action_in, 1, hidden=2, bias=False, linear=True, per_delay=True, delays=DELAYS)
    with torch.no_grad():
        net.v.zero_()  # tanh(0) = 0: û is the linear part alone
        net.l.copy_(torch.tensor([[0.1, -0.3, 0.0, 0.05, 0.0, 0.0, 0.02, 0.1]] * 2).reshape(1, 16, 1))
        net.l[:, 8:] *= -2.0  # τ = 3's gain differs from τ = 1's
    controller = NetworkController(net, view)
    assert controller.reads_delay
    run = simulate(plant, controller, ConstantDelay(tau))
    K = net.l[0, DELAYS.index(tau) * 8 : (DELAYS.index(tau) + 1) * 8, 0].detach()

    class Linear(Controller):
        history_len = view.history_len

        def __call__(self, k, x_del, window):
            return (window.flatten(1) @ K).unsqueeze(-1)

    want = simulate(plant, Linear(), ConstantDelay(tau))
    torch.testing.assert_close(run.u, want.u, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="τ"):
        controller(0, run.x[:, 0], run.x[:, :1].expand(-1, 4, -1))
    gains = linearize(net, view, plant.n, tau)[0]
    np.testing.assert_allclose(gains[0], K.numpy(), rtol=0, atol=1e-14)


def test_a_range_training_with_a_delay_scheduled_action_saves_loads_predicts_and_exports(
    compose_cfg, tmp_path, monkeypatch
):
    """End to end (tiny, taus1_4, phase-aware): the loop hands eq. (28) its action, which knows τ(k); the
    loaded action holds a gain per delay, predict() needs τ(k) and gives each delay its own u, an
    evaluation and an env rollout pass τ(k), and the exported file reads τ(k) after the clock."""
    from dhp_torch import train
    from dhp_torch.api import load
    from dhp_torch.config import ConfigError
    from dhp_torch.envs import ControllerPolicy, DelayedPlantEnv, rollout
    from tests.test_train import FAST

    overrides = ["algo=dhp_window", "delay=taus1_4", "algo.action.per_delay=true", "verify.histories=2"]
    cfg = compose_cfg("train", [*FAST, *overrides, "algo.phase=1"])
    known, solution = [], DHP.action_solution

    def spy(self, critic, model, batch, u, steps=5, knows=False):
        known.append(knows)
        return solution(self, critic, model, batch, u, steps, knows)

    monkeypatch.setattr(DHP, "action_solution", spy)
    train.run(cfg, out_dir=tmp_path / "run")
    assert known and all(known)  # eq. (28) solved knowing τ(k): the action's linear parts read it
    agent = load(tmp_path / "run")
    assert agent.action.delays == (1, 2, 3, 4)
    blocks = agent.action.l[0].reshape(4, -1)  # from K = 0: the fit read each state's own τ(k)
    assert (blocks.abs().amax(-1) > 0).all() and not torch.allclose(blocks[0], blocks[3])
    z = np.random.default_rng(0).uniform(-1, 1, (6, 5, 2))
    with pytest.raises(ConfigError) as info:
        agent.predict(z, k=3, unverified=True)
    assert info.value.key == "tau"
    u1, u4 = agent.predict(z, k=3, tau=1, unverified=True), agent.predict(z, k=3, tau=4, unverified=True)
    assert not np.allclose(u1, u4)  # each delay its own gain
    metrics, trajectory = agent.evaluate(delay=4, unverified=True)
    assert metrics["cost"] is not None and trajectory.u.shape[1] == agent.plant.horizon
    env = DelayedPlantEnv(agent.plant, ConstantDelay(4), obs="window", window=4)
    u_sim = trajectory.u[0].numpy()
    clipped = np.flatnonzero(np.abs(u_sim).max(-1) > env.action_space.high.min())  # the env clips u there
    until = int(clipped[0]) if clipped.size else len(u_sim)
    assert until > 20
    episode = rollout(env, agent.controller)  # the env's τ(k) reaches the law: the simulator's run
    np.testing.assert_allclose(episode.u[:until], u_sim[:until], rtol=0, atol=1e-12)
    policy = ControllerPolicy(agent.controller, env)  # through the SB3-like adapter: float32 obs
    np.testing.assert_allclose(rollout(env, policy).u[:until], u_sim[:until], rtol=1e-4, atol=1e-5)
    assert agent.networks.action.delays == (1, 2, 3, 4)
    record = agent.export(
        tmp_path / "policy.onnx", dtype="float64", unverified=True
    )  # obs ends with the clock, then τ(k)
    assert record["input"]["shape"] == ["batch", agent.view.action_in + 1] and record["max_abs_error"] < 1e-10
    assert record["input"]["layout"].endswith("then the clock [cos(omega k), sin(omega k)], then tau(k)")
    import onnxruntime

    session = onnxruntime.InferenceSession(str(tmp_path / "policy.onnx"), providers=["CPUExecutionProvider"])
    flat = z.reshape(6, 10)
    omega = agent.view.omega[0]
    for tau in (1, 4):
        obs = np.hstack(
            (
                flat,
                np.full((6, 1), np.cos(3 * omega)),
                np.full((6, 1), np.sin(3 * omega)),
                np.full((6, 1), tau),
            )
        )
        u = session.run(["u"], {"obs": obs})[0]
        np.testing.assert_allclose(u, agent.predict(z, k=3, tau=tau, unverified=True), rtol=0, atol=1e-10)


def test_the_pipeline_builds_a_gain_per_delay_that_knows_the_delay():
    """algo.action.per_delay=true: one gain per delay of the schedule, and eq. (28) at each state's τ."""
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    from dhp_torch.pipeline.identify import build_networks

    plant = known_answer_plant()
    algo = DHP(plant, ConstantDelays(list(DELAYS), block=8), state="window")
    spec = {"_target_": "dhp_torch.models.networks.ActionNet", "linear": True, "per_delay": True}
    specs = SimpleNamespace(
        critic=OmegaConf.create({"_target_": "dhp_torch.models.networks.CriticNet", "linear": True}),
        action=OmegaConf.create(spec),
        model=OmegaConf.create({"_target_": "dhp_torch.models.networks.ModelNet"}),
    )
    nets = build_networks(specs, plant, algo, [0, 1])
    assert nets.action.delays == DELAYS and nets.action.l.shape == (2, len(DELAYS) * algo.view.action_in, 1)
    assert nets.critic.delays is None and knows_delay(algo, nets.action)
