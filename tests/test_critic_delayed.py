"""A window critic whose tanh layer reads [x(k), x(k−τ(k))] only (``algo.critic.hidden_input=delayed``).

λ̂(z, τ) = Lᵀz + (eq. (23) anchored)([x(k), x(k−τ(k))]): the linear part reads the whole window z(k) =
[x(k), …, x(k−b)], the tanh layer what the paper's action reads. The claims: each row's tanh input is
its own x(k−τ(k)) (not another lag), the LM solves its least squares exactly (A = JᵀΩJ), the targets
(26) and the action's (28) read τ at the successor, a checkpoint round-trips it, wrong settings are
refused in one line before any work, and a training with it runs end to end.
"""

from __future__ import annotations

import pytest
import torch

from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, TanhNet
from tests.helpers import (
    assert_gauss_newton_is_jt_omega_j,
    assert_refused_before_work,
    box_batch,
    known_answer_plant,
    train_and_load,
)

N = 2  # state size
B = 3  # window bound: z(k) = [x(k), …, x(k−3)], 8 inputs


def _critic(members: int = 1, seed: int = 0, hidden: int = 3) -> CriticNet:
    torch.manual_seed(seed)
    d = N * (B + 1)
    net = CriticNet(d, d, hidden=hidden, members=members, linear=True, hidden_input="delayed", n=N)
    with torch.no_grad():
        net.l.uniform_(-0.5, 0.5)  # L = 0 would hide a dropped or misplaced linear part
    return net


def _plain_tanh(net: CriticNet) -> TanhNet:
    """Eq. (23) anchored on 2n inputs with ``net``'s tanh weights (member 0), no linear part."""
    plain = TanhNet(2 * N, net.hidden, net.out_dim)
    with torch.no_grad():
        plain.v.copy_(net.v[:1])
        plain.b.copy_(net.b[:1])
        plain.w.copy_(net.w[:1])
    return plain


def test_the_tanh_layer_reads_each_rows_own_delayed_state():
    critic = _critic()
    g = torch.Generator().manual_seed(1)
    X = torch.rand(40, N * (B + 1), generator=g, dtype=torch.float64) * 2 - 1
    tau = torch.randint(0, B + 1, (40,), generator=g)
    window = X.reshape(40, B + 1, N)
    pair = torch.cat((window[:, 0], window[torch.arange(40), tau]), dim=-1)  # [x(k), x(k−τ(k))]
    expect = _plain_tanh(critic)(pair) + X @ critic.l[0]
    torch.testing.assert_close(critic(X, tau), expect, rtol=0, atol=1e-14)
    assert critic.v.shape[1] == 2 * N  # the tanh layer has 2n inputs, not n(b+1)
    with pytest.raises(ValueError, match="tau"):
        critic(X)
    zero = torch.zeros(5, N * (B + 1), dtype=torch.float64)
    assert torch.equal(critic(zero, tau[:5]), torch.zeros(5, N * (B + 1), dtype=torch.float64))


def test_the_gauss_newton_matrix_is_jt_omega_j():
    """A = JᵀΩJ and the gradient JᵀΩr from autograd's Jacobian of the LM's own forward pass."""
    critic = _critic()
    d = N * (B + 1)
    g = torch.Generator().manual_seed(2)
    X = torch.rand(1, 30, d, generator=g, dtype=torch.float64) * 2 - 1
    tau = torch.randint(1, B + 1, (1, 30), generator=g)
    T = torch.randn(1, 30, d, generator=g, dtype=torch.float64)
    omega = torch.rand(1, 30, generator=g, dtype=torch.float64)
    assert_gauss_newton_is_jt_omega_j(critic, X, T, omega / omega.sum(), tau)


def test_a_fit_reaches_a_costate_of_that_structure():
    """Targets λ = 2Pz + g(x(k), x(k−τ)) with g of the critic's own class: the fit finds them
    (relative error < 1e-6), reading each state's τ; a fit that read x(k−b) instead cannot."""
    from dhp_torch.models.lm import fit_least_squares

    truth = _critic(seed=3, hidden=2)
    d = N * (B + 1)
    g = torch.Generator().manual_seed(4)
    X = torch.rand(1, 400, d, generator=g, dtype=torch.float64) * 2 - 1
    tau = torch.randint(1, B, (1, 400), generator=g)  # 1, 2: never b, so x(k−b) is another state
    with torch.no_grad():
        T = truth(X, tau)
    errors = {}
    for name, lag in (("own", tau), ("oldest", torch.full_like(tau, B))):
        net = _critic(seed=5, hidden=2)
        fit = fit_least_squares(net, X, T, max_iter=200, tau=lag)
        errors[name] = float(fit.loss[0] / (T**2).sum(-1).mean())
    assert errors["own"] < 1e-6 < errors["oldest"]


def test_the_targets_read_tau_at_the_successor():
    """Eq. (26) with this critic is the gradient of U + ⟨z(k+1), λ̂(z(k+1), τ)⟩ in z(k), λ̂ read at each
    state's τ (by hand, through the model), and the action's solution of (28) steps with it."""
    from dhp_torch.algorithms.dhp import DHP
    from dhp_torch.dynamics.delays import ConstantDelays
    from dhp_torch.dynamics.state import delayed, shift

    plant = known_answer_plant()
    schedule = ConstantDelays([1, 3], block=8)  # two delays: a critic read at another τ would differ
    algo = DHP(plant, schedule, state="window")
    assert algo.window_len == B + 1
    batch = box_batch(plant, schedule, algo.window_len, count=24, seed=6)
    assert set(batch.tau.unique().tolist()) == {1, 3}
    torch.manual_seed(7)
    model, critic, action = ModelNet(N, 1, hidden=6), _critic(), ActionNet(algo.view.action_in, 1)
    target = algo.critic_target(critic, model, action, batch)
    window = batch.window.detach().clone().requires_grad_(True)
    x, x_del = window[..., 0, :], delayed(window, batch.tau)
    u = action(algo.view.action_input(window, x_del)).detach()  # eq. (26) as printed: u_i fixed
    x_next = model(x, x_del, u)
    z_next = algo.view.critic_input(shift(window, x_next))
    lam = critic(z_next.detach(), batch.tau)
    U = algo.stage_cost(x, u, x_del).sum()
    (expect,) = torch.autograd.grad(U + (z_next * lam).sum(), window, retain_graph=True)
    torch.testing.assert_close(target, algo.view.critic_input(expect), rtol=1e-10, atol=1e-12)
    other = critic(z_next.detach(), 4 - batch.tau)  # read at the other delay: other targets
    (wrong,) = torch.autograd.grad(U + (z_next * other).sum(), window)
    assert not torch.allclose(target, algo.view.critic_input(wrong))
    u0 = torch.zeros(*batch.tau.shape, 1, dtype=torch.float64)
    u_star = algo.action_solution(critic, model, batch, u0, steps=3)
    assert torch.isfinite(u_star).all() and u_star.abs().max() > 0


def test_it_round_trips_and_a_damaged_spec_is_refused(tmp_path):
    from dhp_torch.config import ConfigError
    from dhp_torch.runs.checkpoint import load_networks, save_networks

    critic = _critic(members=2)
    d = N * (B + 1)
    model, action = ModelNet(N, 1), ActionNet(d, 1, members=2)
    path = save_networks(tmp_path / "networks.pt", model=model, critic=critic, action=action)
    loaded = load_networks(path)[0]["critic"]
    X, tau = torch.randn(2, 5, d, dtype=torch.float64), torch.tensor([[1, 3, 0, 2, 3]] * 2)
    assert loaded.delayed_n == N
    torch.testing.assert_close(loaded(X, tau), critic(X, tau), rtol=0, atol=0)
    payload = torch.load(path, weights_only=True)
    payload["critic"]["spec"]["delayed_n"] = 3  # tampered: 8 inputs are not a window of 3-vectors
    torch.save(payload, path)
    with pytest.raises(ConfigError) as info:
        load_networks(path)
    assert info.value.key == "controller.run_dir" and "damaged" in str(info.value)


@pytest.mark.parametrize(
    ("overrides", "problem"),
    [
        (["algo=dhp", "algo.state=current", "algo.critic.hidden_input=delayed"], "window critic"),
        (
            ["algo=dhp_window", "algo.critic.hidden_input=delayed", "algo.critic.linear=false"],
            "window critic",
        ),
        (["algo=dhp_window", "algo.critic.hidden_input=lags"], "must be one of window, delayed"),
        (["algo=dhp_window", "algo.critic.hidden_input=delayed", "algo.phase=1"], "phase"),
        (["algo=hdp_window", "+algo.critic.linear=true", "+algo.critic.hidden_input=delayed"], "is for DHP"),
    ],
)
def test_bad_settings_name_their_key(compose_cfg, tmp_path, overrides, problem):
    cfg = compose_cfg("train", [*overrides, "trainer.progress=false"])
    assert_refused_before_work(cfg, tmp_path, "algo.critic.hidden_input", problem)


def test_a_training_with_it_runs_saves_and_loads(compose_cfg, tmp_path):
    from tests.test_train import FAST

    cfg = compose_cfg(
        "train",
        [*FAST, "algo=dhp_window", "delay=tau2", "algo.critic.hidden_input=delayed", "verify.histories=2"],
    )
    critic, _ = train_and_load(cfg, tmp_path)
    assert critic.delayed_n == 2 and critic.v.shape[1] == 4  # Example 1: n = 2, the tanh layer reads 2n
