"""A critic with a linear part per delay (``algo.critic.per_delay``): one controller for a delay range.

λ̂(z, τ) = (eq. (23) anchored)(z) + L_τᵀ z, the tanh layer shared and one L_τ per delay of the training
schedule. The claims: the LM solves its least squares exactly (A = JᵀΩJ), it can hold a different
costate 2P_τ z per delay where one linear part cannot, the targets (26) and (28) of a state continue
under that state's own τ (each delay's block, not another's), and a damaged spec is refused.
"""

from __future__ import annotations

import pytest
import torch

from dhp_torch.algorithms.dhp import DHP
from dhp_torch.dynamics.delays import ConstantDelay, ConstantDelays
from dhp_torch.dynamics.sampling import StateBatch
from dhp_torch.models.ensemble import ModelEnsemble
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet
from tests.helpers import assert_gauss_newton_is_jt_omega_j, box_batch, known_answer_plant

DELAYS = (1, 3)


def _critic(in_dim: int, hidden: int = 3, members: int = 1, seed: int = 0) -> CriticNet:
    torch.manual_seed(seed)
    spec = {"linear": True, "per_delay": True, "delays": DELAYS}
    net = CriticNet(in_dim, in_dim, hidden=hidden, members=members, **spec)
    with torch.no_grad():
        net.l.uniform_(-0.5, 0.5)  # L = 0 would hide a wrong block
    return net


def _plain(critic: CriticNet, slot: int) -> CriticNet:
    """The critic whose single linear part is block ``slot`` of ``critic``'s (same tanh layer)."""
    plain = CriticNet(critic.in_dim, critic.out_dim, critic.hidden, members=critic.members, linear=True)
    d = critic.in_dim
    with torch.no_grad():
        for name in ("v", "b", "w"):
            getattr(plain, name).copy_(getattr(critic, name))
        plain.l.copy_(critic.l[:, slot * d : (slot + 1) * d])
    return plain


def test_forward_uses_each_rows_own_block_and_needs_tau():
    critic = _critic(4, members=2)
    X = torch.randn(2, 6, 4, dtype=torch.float64)
    tau = torch.tensor([[1, 3, 3, 1, 2, 9], [3, 3, 1, 0, 1, 1]])  # 2 → 1 or 3 (nearest: 1), 9 → 3, 0 → 1
    out = critic(X, tau)
    nearest = torch.where(tau >= 3, 1, 0)
    for slot in range(2):
        expect = _plain(critic, slot)(X)
        rows = nearest == slot
        torch.testing.assert_close(out[rows], expect[rows], rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="tau"):
        critic(X)
    assert torch.equal(critic(torch.zeros(2, 6, 4, dtype=torch.float64), tau), torch.zeros(2, 6, 4))


def test_per_delay_gauss_newton_matrix_is_jt_omega_j():
    critic = _critic(4)
    X = torch.rand(1, 30, 4, dtype=torch.float64) * 2 - 1
    tau = torch.tensor(DELAYS).repeat(15).unsqueeze(0)
    T = torch.randn(1, 30, 4, dtype=torch.float64)
    omega = torch.rand(1, 30, dtype=torch.float64)
    assert_gauss_newton_is_jt_omega_j(critic, X, T, omega / omega.sum(), tau)


def test_per_delay_critic_holds_a_different_costate_per_delay():
    """λ = 2P_τ z with P_1 ≠ P_3 (rank 6 > hidden 4 each): per delay fits both, one linear part cannot."""
    from dhp_torch.models.lm import fit_least_squares

    g = torch.Generator().manual_seed(0)
    P = []
    for _ in DELAYS:
        M = torch.randn(6, 6, generator=g, dtype=torch.float64)
        P.append(M @ M.T / 6 + torch.eye(6, dtype=torch.float64))
    z = (torch.rand(1, 600, 6, generator=g, dtype=torch.float64) * 2 - 1) * 1.5
    tau = torch.tensor(DELAYS)[torch.randint(0, 2, (1, 600), generator=g)]
    lam = torch.where((tau == DELAYS[0]).unsqueeze(-1), z @ (2 * P[0]), z @ (2 * P[1]))
    errors = {}
    for per_delay in (False, True):
        torch.manual_seed(0)
        spec = {"per_delay": True, "delays": DELAYS} if per_delay else {}
        net = CriticNet(6, 6, hidden=4, linear=True, **spec)
        fit = fit_least_squares(net, z, lam, max_iter=15, tau=tau)
        errors[per_delay] = float(fit.loss[0] / (lam**2).sum(-1).mean())
        torch.testing.assert_close(((net(z[0], tau[0]) - lam[0]) ** 2).sum(-1).mean(), fit.loss[0] * 1.0)
    assert errors[True] < 1e-6 and errors[False] > 1e-2


def _setting(uncertainty: str, count: int, seed: int, scale: float = 0.8):
    """Example 1's nominal part under the constant delays {1, 3}: (plant, DHP, batch, model, action,
    critic), the model a plain network or a 3-member ensemble around it."""
    plant = known_answer_plant()
    schedule = ConstantDelays(list(DELAYS), block=8)
    algo = DHP(plant, schedule, state="window", uncertainty=uncertainty, models=3)
    batch = box_batch(plant, schedule, algo.window_len, count=count, seed=seed, scale=scale)
    torch.manual_seed(1)
    model = ModelNet(plant.n, plant.m, hidden=6)
    if uncertainty == "ensemble":
        model = ModelEnsemble.around(model, 3)
    action = ActionNet(algo.view.action_in, plant.m)
    return plant, algo, batch, model, action, _critic(algo.view.critic_in, hidden=5, seed=2)


@pytest.mark.parametrize("uncertainty", ["none", "ensemble"])
def test_targets_continue_under_each_states_own_delay(uncertainty):
    """(26) at a state of delay τ equals the target of the critic whose only linear part is L_τ."""
    _, algo, batch, model, action, critic = _setting(uncertainty, count=40, seed=3)
    assert algo.delays == list(DELAYS)
    assert set(batch.tau.unique().tolist()) == set(DELAYS)  # both delays among the states
    target = algo.critic_target(critic, model, action, batch)
    for slot, tau in enumerate(DELAYS):
        rows = batch.tau == tau
        plain = _plain(critic, slot)
        torch.testing.assert_close(target[rows], algo.critic_target(plain, model, action, batch)[rows])
    other = _plain(critic, 1)  # the other delay's block gives other targets: the test can tell
    rows = batch.tau == 1
    assert not torch.allclose(target[rows], algo.critic_target(other, model, action, batch)[rows])


def _under(batch: StateBatch, tau: int) -> StateBatch:
    return StateBatch(batch.window, torch.full_like(batch.tau, tau), batch.weight)


@pytest.mark.parametrize("uncertainty", ["none", "ensemble"])
def test_the_action_weighs_every_delay_at_every_state(uncertainty):
    """(28) with a per-delay critic: u(k) = −½R⁻¹ mean_τ (∂x̂_τ(k+1)/∂u)ᵀ λ̂(z_τ(k+1); τ) over the listed
    delays, whatever τ the state was drawn with; the Newton solution is its fixed point (the
    stationary point of the mean over τ of U + V̂_i)."""
    plant, algo, batch, model, action, critic = _setting(uncertainty, count=30, seed=5, scale=0.3)
    with torch.no_grad():
        critic.w.mul_(0.1)  # a near-quadratic V̂: the Newton iteration converges
        critic.l.mul_(0.3)
    u = action(algo.view.action_input(batch.window, batch.x_del)).detach()

    def mean_over_delays(u):
        parts = [
            algo.action_target(_plain(critic, j), model, _under(batch, t), u) for j, t in enumerate(DELAYS)
        ]
        return sum(parts) / len(parts)

    torch.testing.assert_close(algo.action_target(critic, model, batch, u), mean_over_delays(u))
    solution = algo.action_solution(critic, model, batch, u, steps=8)
    assert (solution.abs() < plant.box_u).all()  # inside the box: the fixed point, not the clamp
    torch.testing.assert_close(solution, mean_over_delays(solution), rtol=1e-8, atol=1e-10)
    single = algo.action_target(_plain(critic, 0), model, _under(batch, DELAYS[0]), solution)
    assert not torch.allclose(solution, single, atol=1e-4)  # one delay alone gives another u


def test_per_delay_round_trips_and_a_damaged_spec_is_refused(tmp_path):
    from dhp_torch.config import ConfigError
    from dhp_torch.runs.checkpoint import load_networks, save_networks

    critic = _critic(6, members=2)
    model, action = ModelNet(2, 1), ActionNet(6, 1, members=2)
    path = save_networks(tmp_path / "networks.pt", model=model, critic=critic, action=action)
    loaded = load_networks(path)[0]["critic"]
    X, tau = torch.randn(2, 5, 6, dtype=torch.float64), torch.tensor([[1, 3, 1, 3, 3]] * 2)
    assert loaded.delays == DELAYS
    torch.testing.assert_close(loaded(X, tau), critic(X, tau), rtol=0, atol=0)
    payload = torch.load(path, weights_only=True)
    payload["critic"]["spec"]["delays"] = [3, 1]  # tampered: the blocks would be read in another order
    torch.save(payload, path)
    with pytest.raises(ConfigError) as info:
        load_networks(path)
    assert info.value.key == "controller.run_dir" and "increasing" in str(info.value)


@pytest.mark.parametrize(
    ("overrides", "key", "problem"),
    [
        (["algo=hdp_window", "+algo.critic.per_delay=true"], "algo.critic.per_delay", "is for DHP"),
        (
            ["algo=dhp", "algo.critic.per_delay=true", "++algo.phase=0"],
            "algo.critic.per_delay",
            "needs .linear=true",
        ),
        (["algo=dhp_window", "algo.critic.per_delay=maybe"], "algo.critic.per_delay", "true or false"),
        (["algo=dhp", "algo.action_delayed=true"], "algo.action_delayed", "is for algo.state=window"),
        (["algo=dhp_window", "algo.action_delayed=maybe"], "algo.action_delayed", "true or false"),
        (
            ["algo=dhp_window", "algo.action.per_delay=true", "++algo.phase=0"],
            "algo.action.per_delay",
            "needs .linear=true",
        ),
        (["algo=dhp_window", "algo.action.per_delay=maybe"], "algo.action.per_delay", "true or false"),
        (["algo=hdp_window", "+algo.action.per_delay=true"], "algo.action.per_delay", "is for DHP"),
    ],
)
def test_bad_range_settings_name_their_key(compose_cfg, tmp_path, overrides, key, problem):
    """A range controller's settings (per-delay critic and action, delayed action) refused in one line."""
    from dhp_torch import train
    from dhp_torch.config import ConfigError

    cfg = compose_cfg("train", [*overrides, "trainer.progress=false"])
    with pytest.raises(ConfigError) as info:
        train.run(cfg, out_dir=tmp_path)
    assert info.value.key == key and problem in str(info.value)
    assert not list(tmp_path.iterdir())  # refused before identification, nothing written


def test_a_constant_delay_has_one_block():
    assert ConstantDelay(4).values() == [4]
    assert ConstantDelays([1, 2, 3, 4], block=5).values() == [1, 2, 3, 4]


def test_a_per_delay_training_runs_saves_and_loads(compose_cfg, tmp_path):
    """End to end (tiny): the critic of a taus1_4 training holds one linear block per delay, its fit
    read each state's τ (a fit that ignored it would refuse), and the run loads with the same blocks."""
    from dhp_torch import train
    from dhp_torch.api import load
    from dhp_torch.runs.checkpoint import load_networks
    from tests.test_train import TINY

    cfg = compose_cfg(
        "train",
        [*TINY, "algo=dhp_window", "delay=taus1_4", "algo.critic.per_delay=true", "verify.histories=2"],
    )
    train.run(cfg, out_dir=tmp_path)
    critic = load_networks(tmp_path / "networks.pt")[0]["critic"]
    assert critic.delays == (1, 2, 3, 4) and critic.l.shape == (1, 4 * 10, 10)
    assert critic.l.abs().amax() > 0  # the linear parts were fitted
    blocks = critic.l[0].reshape(4, 10, 10)
    assert not torch.allclose(blocks[0], blocks[3])  # each delay its own
    agent = load(tmp_path)
    assert agent.networks.critic.delays == (1, 2, 3, 4)
