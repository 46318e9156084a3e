"""The F̂(X) = wᵀ tanh(vᵀX) networks: shapes, admissibility by construction, eq. (23)."""

from __future__ import annotations

import pytest
import torch

from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet


@pytest.mark.parametrize("bias", [True, False])
def test_zero_maps_to_zero_exactly(bias):
    for seed in range(5):
        torch.manual_seed(seed)
        action, critic = ActionNet(6, 1, hidden=8, bias=bias), CriticNet(3, 3, hidden=8, bias=bias)
        model = ModelNet(3, 1, hidden=8, bias=bias)
        z = torch.zeros(4, 3, dtype=torch.float64)
        zero_u = torch.zeros(4, 1, dtype=torch.float64)
        assert torch.equal(action(torch.cat((z, z), -1)), zero_u)  # û(0, 0) = 0
        assert torch.equal(critic(z), torch.zeros(4, 3, dtype=torch.float64))  # λ̂(0) = 0
        assert torch.equal(model(z, z, torch.zeros(4, 1, dtype=torch.float64)), torch.zeros_like(z))


def test_bias_free_network_is_eq_23():
    net = CriticNet(2, 2, hidden=8, bias=False)
    X = torch.randn(5, 2, dtype=torch.float64)
    expected = torch.tanh(X @ net.v[0]) @ net.w[0]  # wᵀ tanh(vᵀX)
    torch.testing.assert_close(net(X), expected, rtol=0, atol=1e-15)  # batched vs plain matmul rounding


def test_biased_network_can_be_even():
    """V = xᵀPx is even; the anchored biased network can fit it, the bias-free one cannot."""
    x = (torch.rand(512, 1, dtype=torch.float64) * 2 - 1) * 1.5
    V = x**2
    errors = {}
    for bias in (True, False):
        torch.manual_seed(0)
        net = CriticNet(1, 1, hidden=8, bias=bias)
        opt = torch.optim.LBFGS(net.parameters(), max_iter=500, line_search_fn="strong_wolfe")

        def closure(net=net, opt=opt):
            opt.zero_grad()
            loss = ((net(x) - V) ** 2).mean()
            loss.backward()
            return loss

        opt.step(closure)
        errors[bias] = ((net(x) - V) ** 2).mean().item()
    assert errors[True] < 1e-4 < errors[False]


def test_init_range_and_shapes():
    net = ActionNet(4, 1, hidden=8, init=0.5)
    for p in net.parameters():
        assert p.abs().max() <= 0.5 and p.dtype == torch.float64
    assert net.v.shape == (1, 4, 8) and net.w.shape == (1, 8, 1)  # Example 1's 4-8-1
    assert ModelNet(2, 1).v.shape == (1, 5, 8) and CriticNet(2, 2).w.shape == (1, 8, 2)


def test_members_are_independent_networks():
    """An ensemble maps (members, batch, in) with each member's own weights, as its plain copy does."""
    torch.manual_seed(0)
    net = CriticNet(3, 2, hidden=5, members=4)
    X = torch.randn(4, 7, 3, dtype=torch.float64)
    out = net(X)
    assert out.shape == (4, 7, 2)
    for j in range(4):
        torch.testing.assert_close(out[j], net.member(j)(X[j]), rtol=0, atol=1e-15)
    # a plain batch goes to every member
    torch.testing.assert_close(net(X[0])[2], net.member(2)(X[0]), rtol=0, atol=1e-15)


@pytest.mark.parametrize(("key", "value"), [("hidden", 0), ("hidden", -3), ("init", 0.0), ("bias", "yes")])
def test_bad_sizes_name_their_key(compose_cfg, tmp_path, key, value):
    from dhp_torch import train
    from dhp_torch.config import ConfigError

    cfg = compose_cfg("train", [f"algo.critic.{key}={value}", "trainer.progress=false"])
    with pytest.raises(ConfigError) as info:
        train.run(cfg, out_dir=tmp_path)
    assert info.value.key == f"algo.critic.{key}"
    assert not list(tmp_path.iterdir())  # refused before identification, nothing written


def _theta_jacobian(net, X, V, W, c=None):
    """The network output at X as a function of the LM's flat parameter vector (V, W[, c]), member 0."""
    from dhp_torch.models.lm import _forward, _inputs

    Xt = _inputs(net, X)
    shapes = [V.shape[1:], W.shape[1:]] + ([c.shape[1:]] if c is not None else [])
    sizes = [a * b for a, b in shapes]

    def f(theta):
        parts = torch.split(theta, sizes)
        V_, W_ = parts[0].reshape(1, *shapes[0]), parts[1].reshape(1, *shapes[1])
        c_ = parts[2].reshape(1, *shapes[2]) if c is not None else None
        return _forward(net, Xt, V_, W_, c_)[2].reshape(-1)

    theta = torch.cat([V.reshape(-1), W.reshape(-1)] + ([c.reshape(-1)] if c is not None else []))
    return torch.autograd.functional.jacobian(f, theta), f(theta)


@pytest.mark.parametrize("offset", [False, True])
def test_linear_part_gauss_newton_matrix_is_jt_omega_j(offset):
    """The LM's normal equations with the linear part L z: A = JᵀΩJ and JᵀΩr from autograd's Jacobian."""
    from dhp_torch.models.lm import gauss_newton

    torch.manual_seed(0)
    net = CriticNet(5, 5, hidden=3, linear=True)
    with torch.no_grad():
        net.l.uniform_(-0.5, 0.5)  # L = 0 at the start would hide a transposed or dropped L block
    X = torch.rand(1, 40, 5, dtype=torch.float64) * 2 - 1
    T = torch.randn(1, 40, 5, dtype=torch.float64)
    omega = torch.rand(1, 40, dtype=torch.float64)
    omega = omega / omega.sum()
    V = torch.cat((net.v, net.b), dim=1).detach()
    W = torch.cat((net.w, net.l), dim=1).detach()
    c = torch.randn(1, 1, 5, dtype=torch.float64) * 0.1 if offset else None
    A, grad, _ = gauss_newton(net, X, T, omega, V, W, c)
    J, y = _theta_jacobian(net, X, V, W, c)
    om = omega[0].repeat_interleave(5)  # one weight per output entry of a state
    torch.testing.assert_close(A[0], J.T @ (om[:, None] * J), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(grad[0], J.T @ (om * (y - T.reshape(-1))), rtol=1e-10, atol=1e-12)


def test_linear_critic_reaches_the_full_rank_of_2pz():
    """λ = 2Pz of a window (n(b+1) = 10 > hidden = 4): the linear part fits it, eq. (23) alone cannot."""
    from dhp_torch.models.lm import fit_least_squares

    g = torch.Generator().manual_seed(0)
    M = torch.randn(10, 10, generator=g, dtype=torch.float64)
    P = M @ M.T / 10 + torch.eye(10, dtype=torch.float64)  # full rank 10
    z = (torch.rand(1, 512, 10, generator=g, dtype=torch.float64) * 2 - 1) * 1.5
    lam = z @ (2 * P)
    errors = {}
    for linear in (False, True):
        torch.manual_seed(0)
        net = CriticNet(10, 10, hidden=4, linear=linear)
        fit = fit_least_squares(net, z, lam, max_iter=15)
        errors[linear] = float(fit.loss[0] / (lam**2).sum(-1).mean())
        torch.testing.assert_close(((net(z[0]) - lam[0]) ** 2).sum(-1).mean(), fit.loss[0] * 1.0)
    assert errors[True] < 1e-6 and errors[False] > 1e-2


def test_linear_part_keeps_zero_and_round_trips(tmp_path):
    from dhp_torch.runs.checkpoint import load_networks, save_networks

    torch.manual_seed(0)
    critic = CriticNet(6, 6, hidden=8, members=2, linear=True)
    with torch.no_grad():
        critic.l.uniform_(-1, 1)
    zero = torch.zeros(2, 3, 6, dtype=torch.float64)
    assert torch.equal(critic(zero), zero)  # λ̂(0) = 0 with the linear part too
    assert CriticNet(6, 6, linear=True).l.abs().max() == 0  # starts as eq. (23)
    model, action = ModelNet(2, 1), ActionNet(6, 1, members=2)
    path = save_networks(tmp_path / "networks.pt", model=model, critic=critic, action=action)
    loaded = load_networks(path)[0]["critic"]
    X = torch.randn(2, 4, 6, dtype=torch.float64)
    torch.testing.assert_close(loaded(X), critic(X), rtol=0, atol=0)
    torch.testing.assert_close(critic.member(1)(X[1]), critic(X)[1], rtol=0, atol=1e-15)


def _wide_phase_critic(members: int = 2, seed: int = 0, phase: int = 3):
    """A phase-aware critic with a linear part per delay (phase 3: F·o ≈ 2900 output-layer weights) and
    its data."""
    torch.manual_seed(seed)
    d = 10
    net = CriticNet(
        d + 2, d, hidden=8, members=members, linear=True, per_delay=True, delays=(1, 2, 3, 4), phase=phase
    )
    with torch.no_grad():
        net.l.uniform_(-0.3, 0.3)
    g = torch.Generator().manual_seed(seed + 1)
    theta = torch.rand(members, 300, 1, generator=g, dtype=torch.float64) * 6.28
    X = torch.cat(
        (torch.rand(members, 300, d, generator=g, dtype=torch.float64) * 2 - 1, theta.cos(), theta.sin()), -1
    )
    tau = torch.randint(1, 5, (members, 300), generator=g)
    T = torch.randn(members, 300, d, generator=g, dtype=torch.float64) * 0.5
    return net, X, T, tau


def test_the_schur_step_is_the_dense_step():
    """The output block's M ⊗ I solved apart gives the dense Cholesky step to rounding, at every damping."""
    from dhp_torch.models import lm

    net, X, T, tau = _wide_phase_critic()
    E = net.members
    omega = torch.rand(E, 300, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    omega = omega / omega.sum(-1, keepdim=True)
    V = torch.cat((net.v, net.b), 1).detach()
    W = torch.cat((net.w, net.l), 1).detach()
    assert W.shape[1] * W.shape[2] >= lm.SCHUR_MIN
    Xt = lm._inputs(net, X)
    X0t = lm._anchor_inputs(net, Xt)
    t, h, y = lm._forward(net, Xt, V, W, None, net.linear_features(X, tau), X0t)
    A, grad = lm._normal_matrix(net, Xt, omega, V, W, None, t, h, y - T, None, X0t)
    (B, C, H), grad_s = lm._normal_matrix(net, Xt, omega, V, W, None, t, h, y - T, None, X0t, structured=True)
    assert torch.equal(grad, grad_s)
    eye = torch.eye(A.shape[-1], dtype=A.dtype)
    blocks = (
        B + 1e-6 * torch.eye(B.shape[-1], dtype=B.dtype),
        C,
        H + 1e-6 * torch.eye(H.shape[-1], dtype=H.dtype),
    )
    for mu in (1e3, 1e-1, 1e-6):
        mus = torch.tensor([mu, 10 * mu], dtype=torch.float64)
        dense, ok_dense = lm._dense_step(A + 1e-6 * eye, grad, mus, eye)
        schur, ok_schur = lm._schur_step(blocks, grad, mus, W.shape[2])
        assert ok_dense.all() and ok_schur.all()
        torch.testing.assert_close(schur, dense, rtol=0, atol=1e-9 * float(dense.abs().max()))


def test_a_wide_fit_through_the_schur_step_is_the_dense_fit(monkeypatch):
    """fit_least_squares above :data:`SCHUR_MIN` (the structured step, its ridge, its per-member accept)
    ends where the same fit with the dense step ends."""
    from dhp_torch.models import lm

    fits = []
    for schur_min in (10**9, 1):
        monkeypatch.setattr(lm, "SCHUR_MIN", schur_min)
        net, X, T, tau = _wide_phase_critic(seed=4, phase=1)  # forced either way: a small one will do
        fit = lm.fit_least_squares(net, X, T, max_iter=8, tau=tau)
        fits.append((fit, torch.cat((net.v.flatten(1), net.w.flatten(1), net.l.flatten(1)), 1).detach()))
    (dense, w_dense), (schur, w_schur) = fits
    assert torch.equal(dense.steps, schur.steps) and (dense.steps > 3).all()
    torch.testing.assert_close(schur.loss, dense.loss, rtol=1e-9, atol=0)
    torch.testing.assert_close(w_schur, w_dense, rtol=0, atol=1e-7 * float(w_dense.abs().max()))
