"""The F̂(X) = wᵀ tanh(vᵀX) networks: shapes, admissibility by construction, eq. (23)."""

from __future__ import annotations

import pytest
import torch

from dhp_torch.networks import ActionNet, CriticNet, ModelNet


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
