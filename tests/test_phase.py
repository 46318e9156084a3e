"""The phase-aware class (:mod:`dhp_torch.variants.phase`): ω from samples, clocked windows, scheduled
networks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dhp_torch.models.networks import ActionNet, ModelNet, TanhNet
from dhp_torch.variants.phase import (
    clock,
    clocked,
    draw_phases,
    estimate_omega,
    harmonics,
    rotate,
    window_clocks,
)

F64 = torch.float64


def _unit_clock(g: torch.Generator, N: int) -> torch.Tensor:
    return clock(2 * math.pi * torch.rand(N, generator=g, dtype=F64))


def _phase_net(in_dim=5, out=3, h=2, seed=0) -> TanhNet:
    torch.manual_seed(seed)
    net = TanhNet(in_dim, 4, out, phase=h)
    with torch.no_grad():
        net.l.uniform_(-0.5, 0.5)  # L = 0 at the start would hide a dropped or transposed block
    return net


def test_harmonics_are_cos_and_sin_of_multiples_of_the_phase():
    theta = torch.linspace(-7, 7, 29, dtype=F64)
    phi = harmonics(clock(theta), 3)
    expected = [torch.ones_like(theta)]
    for j in (1, 2, 3):
        expected += [torch.cos(j * theta), torch.sin(j * theta)]
    torch.testing.assert_close(phi, torch.stack(expected, -1), rtol=0, atol=1e-13)


def test_rotate_advances_the_clock_by_omega():
    theta = torch.linspace(0, 6, 13, dtype=F64)
    torch.testing.assert_close(rotate(clock(theta), 0.7), clock(theta + 0.7), rtol=0, atol=1e-15)


def test_clocked_window_gives_each_entry_its_own_step():
    window = torch.randn(3, 4, 2, dtype=F64)
    k = torch.tensor([0, 5, 11])
    out = clocked(window, 0.3, k)
    assert out.shape == (3, 4, 4) and torch.equal(out[..., :2], window)
    for b in range(3):
        for j in range(4):
            torch.testing.assert_close(out[b, j, 2:], clock(torch.tensor(0.3 * (int(k[b]) - j), dtype=F64)))


def test_drawn_clocks_lie_on_the_circle_and_step_back_by_omega():
    c = window_clocks(draw_phases(torch.Generator().manual_seed(0), (50,)), 4, 0.9)
    torch.testing.assert_close(c.norm(dim=-1), torch.ones(50, 4, dtype=F64), rtol=0, atol=1e-14)
    torch.testing.assert_close(rotate(c[:, 1:], 0.9), c[:, :-1], rtol=0, atol=1e-14)
    theta = torch.atan2(c[:, 0, 1], c[:, 0, 0])
    assert float(theta.min()) < -2.5 and float(theta.max()) > 2.5  # the phase covers the circle


def test_phase_network_is_anchored_at_the_physical_origin_for_every_phase():
    net = _phase_net()
    c = _unit_clock(torch.Generator().manual_seed(1), 20)
    X0 = torch.cat((torch.zeros(20, 3, dtype=F64), c), -1)
    assert float(net(X0).detach().abs().max()) == 0.0
    X = torch.cat((torch.randn(20, 3, dtype=F64), c), -1)
    assert float(net(X).detach().abs().max()) > 0.1


def test_phase_network_linear_part_is_the_scheduled_gain():
    """With the tanh layer silenced, F̂(X) = Σ_j φ_j(θ) L_jᵀ X_x exactly."""
    net = _phase_net(h=2)
    with torch.no_grad():
        net.w.zero_()
    c = _unit_clock(torch.Generator().manual_seed(2), 7)
    x = torch.randn(7, 3, dtype=F64)
    L = net.l[0].reshape(5, 3, 3)
    expected = torch.einsum("bj,bi,jio->bo", harmonics(c, 2), x, L)
    torch.testing.assert_close(net(torch.cat((x, c), -1)), expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("offset", [False, True])
def test_phase_gauss_newton_matrix_is_jt_omega_j_of_the_network(offset):
    """The LM's JᵀΩJ and JᵀΩr of a phase-aware network, against autograd through its own forward."""
    from dhp_torch.models.lm import gauss_newton

    net = _phase_net(h=2)
    g = torch.Generator().manual_seed(3)
    N = 30
    X = torch.cat((torch.rand(N, 3, generator=g, dtype=F64) * 2 - 1, _unit_clock(g, N)), -1).unsqueeze(0)
    T = torch.randn(1, N, 3, generator=g, dtype=F64)
    omega = torch.rand(1, N, generator=g, dtype=F64)
    omega = omega / omega.sum()
    V = torch.cat((net.v, net.b), dim=1).detach()
    W = torch.cat((net.w, net.l), dim=1).detach()
    c = torch.randn(1, 1, 3, generator=g, dtype=F64) * 0.1 if offset else None
    A, grad, _ = gauss_newton(net, X, T, omega, V, W, c)
    shapes = [V.shape[1:], W.shape[1:]]

    def f(theta):
        sizes = [shapes[0].numel(), shapes[1].numel()]
        v, w, *rest = torch.split(theta, sizes + ([3] if offset else []))
        v, w = v.reshape(shapes[0]), w.reshape(shapes[1])
        b0 = v[-1:]
        v = v[:-1]
        anchor = torch.tanh(X[0, :, -2:] @ v[-2:] + b0)
        y = (torch.tanh(X[0] @ v + b0) - anchor) @ w[: net.hidden] + net.linear_features(X[0]) @ w[
            net.hidden :
        ]
        return (y + (rest[0] if offset else 0.0)).reshape(-1)

    theta = torch.cat([V.reshape(-1), W.reshape(-1)] + ([c.reshape(-1)] if offset else []))
    # the hand-written f is the network's forward: checked at θ before it serves as the reference
    torch.testing.assert_close(
        f(theta)[: N * 3] - (c.reshape(-1).repeat(N) if offset else 0), net(X[0]).reshape(-1)
    )
    J = torch.autograd.functional.jacobian(f, theta)
    om = omega[0].repeat_interleave(3)
    torch.testing.assert_close(A[0], J.T @ (om[:, None] * J), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(grad[0], J.T @ (om * (f(theta) - T.reshape(-1))), rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# ω from the identification samples


def _samples(plant, N=10_000, seed=0):  # model.samples by default
    from dhp_torch.models.identification import sample_transitions

    x, x_del, u, x_next, k = sample_transitions(
        plant, N, 10_000, torch.Generator().manual_seed(seed), steps=True
    )
    return k, torch.cat((x, x_del, u), -1), x_next


@pytest.mark.parametrize(("name", "omega"), [("example1", 1.0), ("example2", 1.0), ("reactor", 0.05)])
def test_omega_is_learnt_from_the_samples(name, omega):
    """F(k) = cos k, sin k (Example 2 with its nonlinear f), sin(k·dt) with dt = 0.05: ω to 1e-6, a grid
    step (7.9e-5) alone would be off by up to half of it and lose the phase over 10⁴ steps."""
    from dhp_torch.dynamics.builders import make_plant

    w, record = estimate_omega(*_samples(make_plant(name)))
    assert abs(w - omega) < 1e-6
    assert record["grid_step"] > 1e-5  # the refinement did the last digits
    assert record["phased_mse"] < 0.5 * record["blind_mse"]


def test_a_plant_without_a_periodic_F_shows_no_phase_gain():
    from dhp_torch.dynamics.builders import make_plant

    _, record = estimate_omega(*_samples(make_plant("example1", uncertainty={"kind": "zero"})))
    assert record["phased_mse"] > 0.5 * record["blind_mse"] or record["blind_mse"] < 1e-20


def test_phase_model_is_identified_far_better_than_the_phase_blind_one():
    """Example 1 (Ad ≠ 0, F = cos k ≠ 0): the model that reads the clock fits x(k+1) to a validation
    MSE below 1e-3 of the phase-blind model's on the same samples; each member learns its own ω, as a
    run of its own would."""
    from dhp_torch.dynamics.builders import make_plant
    from dhp_torch.models.identification import IdentificationSettings, identify_model

    plant = make_plant("example1")
    s = IdentificationSettings(samples=3000, iterations=20, gn_samples=1000)
    errors = {}
    for phase in (0, 1):
        torch.manual_seed(0)
        net = ModelNet(2, 1, hidden=8, phase=phase, members=2)
        gens = [torch.Generator().manual_seed(j) for j in (0, 1)]
        found = identify_model(plant, net, gens, s)
        errors[phase] = [r.val_mse for r in found]
        if phase:
            assert len(net.omega) == 2 and all(abs(w - 1.0) < 1e-6 for w in net.omega)
            assert [r.phase["omega"] for r in found] == list(net.omega)
            single = ModelNet(2, 1, hidden=8, phase=1)
            identify_model(plant, single, torch.Generator().manual_seed(1), s)
            assert single.omega[0] == net.omega[1]
    assert all(p < 1e-3 * b for p, b in zip(errors[1], errors[0], strict=True))


# --------------------------------------------------------------------------------------------------
# the clocked state: model, views, plant of the model, controller


def _clocked_state(N=6, n=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.cat((torch.randn(N, n, generator=g, dtype=F64), _unit_clock(g, N)), -1)


def test_the_model_steps_its_clock_exactly_and_reads_only_x_k_clock():
    torch.manual_seed(0)
    model = ModelNet(2, 1, phase=2, omega=0.7)
    x, x_del = _clocked_state(seed=1), _clocked_state(seed=2)
    u = torch.randn(6, 1, dtype=F64)
    out = model(x, x_del, u)
    assert out.shape == (6, 4)
    torch.testing.assert_close(out[:, 2:], rotate(x[:, 2:], 0.7), rtol=0, atol=1e-15)
    other = x_del.clone()
    other[:, 2:] = _unit_clock(torch.Generator().manual_seed(9), 6)
    assert torch.equal(model(x, other, u), out)  # x(k−τ)'s clock is not read
    shifted = x.clone()
    shifted[:, 2:] = rotate(x[:, 2:], 0.3)
    assert float((model(shifted, x_del, u)[:, :2] - out[:, :2]).detach().abs().max()) > 1e-3  # x(k)'s is
    net = TanhNet.forward(model, torch.cat((x[:, :2], x_del[:, :2], u, x[:, 2:]), -1))
    torch.testing.assert_close(out[:, :2], net, rtol=0, atol=0)


@pytest.mark.parametrize("kind", ["current", "window"])
def test_the_views_read_the_clock_of_x_k_last(kind):
    from dhp_torch.dynamics.state import build_state

    view = build_state(kind, 2, 2, phase=3, delayed=kind == "window")
    window = torch.randn(3, 4, 3, 4, dtype=F64)  # (members, batch, L, n + 2)
    x_del = window[..., 2, :]
    critic, action = view.critic_input(window), view.action_input(window, x_del)
    assert critic.shape[-1] == view.critic_in and action.shape[-1] == view.action_in
    for X in (critic, action):
        assert torch.equal(X[..., -2:], window[..., 0, 2:])
    if kind == "window":
        assert torch.equal(critic[..., :-2], window[..., :3, :2].flatten(-2))
        assert torch.equal(action[..., -4:-2], x_del[..., :2])
    else:
        assert torch.equal(action[..., :4], torch.cat((window[..., 0, :2], x_del[..., :2]), -1))
    older = window.clone()
    older[..., 1:, 2:] = 0.0  # the older entries' clocks are not read
    assert torch.equal(view.critic_input(older), critic)


def test_the_model_plant_and_the_controller_read_the_clock_of_step_k():
    from dhp_torch.dynamics.builders import make_plant
    from dhp_torch.dynamics.state import build_state
    from dhp_torch.plants.model import ModelPlant
    from dhp_torch.runs.checkpoint import NetworkController

    plant = make_plant("example1")
    torch.manual_seed(0)
    model = ModelNet(2, 1, phase=1, omega=0.9)
    x, x_del, u = torch.randn(5, 2, dtype=F64), torch.randn(5, 2, dtype=F64), torch.randn(5, 1, dtype=F64)
    k = torch.tensor([0, 1, 2, 7, 40])
    got = ModelPlant(model, plant).step(x, x_del, u, k)
    clock_k = clock(0.9 * k.to(F64))
    want = model(torch.cat((x, clock_k), -1), x_del, u)[:, :2]
    torch.testing.assert_close(got, want, rtol=0, atol=0)

    view = build_state("window", 2, 2, phase=2)
    view = type(view)(view.n, view.b, phase=2, omega=(0.9,))
    action = ActionNet(view.action_in, 1, phase=2)
    with torch.no_grad():
        action.l.uniform_(-1, 1)
    controller = NetworkController(action, view)
    window = torch.randn(4, 3, 2, dtype=F64)
    for step in (0, 3):
        u = controller(step, window[:, 2], window)
        clocked = torch.cat((window, clock(0.9 * (step - torch.arange(3, dtype=F64))).expand(4, 3, 2)), -1)
        torch.testing.assert_close(u, action(view.action_input(clocked, window[:, 2])), rtol=0, atol=0)
    assert (
        float((controller(0, window[:, 2], window) - controller(3, window[:, 2], window)).abs().max()) > 1e-3
    )


# --------------------------------------------------------------------------------------------------
# training states


def test_phased_box_states_have_drawn_clocks_and_survive_a_resume():
    from dhp_torch.dynamics.delays import ConstantDelay
    from dhp_torch.dynamics.sampling import BoxStates

    box = torch.tensor([1.5, 1.5], dtype=F64)
    gens = [torch.Generator().manual_seed(s) for s in (0, 1)]
    source = BoxStates(box, 4, ConstantDelay(3), 200, gens, phased=True)
    with pytest.raises(ValueError, match="bind_clock"):
        source.sample()
    source.bind_clock([0.9, 1.1])
    batch = source.sample()
    assert batch.window.shape == (2, 200, 4, 4)
    c = batch.window[..., 2:]
    torch.testing.assert_close(c.norm(dim=-1), torch.ones(2, 200, 4, dtype=F64), rtol=0, atol=1e-14)
    for j, w in enumerate((0.9, 1.1)):  # each member's own ω between the entries
        torch.testing.assert_close(rotate(c[j, :, 1:], w), c[j, :, :-1], rtol=0, atol=1e-13)
    assert float(batch.window[..., :2].abs().max()) <= 1.5
    again = BoxStates(box, 4, ConstantDelay(3), 200, [torch.Generator().manual_seed(7)] * 2, phased=True)
    again.load_state_dict(source.state_dict())
    again.bind_clock([0.9, 1.1])
    assert torch.equal(again.sample().window, batch.window)


def test_phased_rollouts_carry_the_exact_clock():
    from dhp_torch.dynamics.delays import ConstantDelay
    from dhp_torch.dynamics.sampling import TrajectoryStates

    torch.manual_seed(0)
    model = ModelNet(2, 1, phase=1, omega=0.8)
    with torch.no_grad():
        model.w.mul_(0.01)
    box = torch.tensor([1.5, 1.5], dtype=F64)
    source = TrajectoryStates(
        model, box, 3, ConstantDelay(2), 40, 10, [torch.Generator().manual_seed(0)], phased=True
    )
    source.bind_clock([0.8])
    batch = source.sample(None)
    c = batch.window[0, :, 0, 2:].reshape(10, 4, 2)  # (steps, rollouts, clock) of x(k)
    for t in range(1, 10):
        torch.testing.assert_close(c[t], rotate(c[t - 1], 0.8), rtol=0, atol=1e-13)
    theta = torch.atan2(c[0, :, 1], c[0, :, 0])
    assert len(set(theta.tolist())) == 4  # each rollout starts at its own drawn phase


# --------------------------------------------------------------------------------------------------
# end to end


def test_phase_aware_window_controller_beats_the_phase_blind_one_and_survives_a_load(tmp_path):
    """Example 1 at τ = 3 (Ad ≠ 0, γ² > 0, F = cos k), the same small budget for both, J of eq. (2) on the
    true plant: the controller that reads the clock is below the phase-blind window controller and
    below the exact-delay LQR of the nominal plant (each knows: the phase-aware one the step k and
    the ω it learnt, the blind one nothing of F, the LQR A, Ad, B with F = 0). A load gives the same u."""
    from dhp_torch import DHP, load
    from dhp_torch.algorithms.classical import AugmentedLQR
    from dhp_torch.dynamics.builders import make_plant
    from dhp_torch.dynamics.delays import ConstantDelay
    from dhp_torch.dynamics.simulate import simulate

    budget = dict(samples=3000, iterations=20, i_max=8, states=512, eval_states=64, progress=False)
    J = {}
    for phase in (3, 0):
        agent = DHP(  # both certainty-equivalent: the blind one learns nothing of F either
            "example1",
            3,
            seed=0,
            state="window",
            phase=phase,
            critic={"linear": True},
            uncertainty="none",
            **budget,
        )
        agent.learn(tmp_path / f"phase{phase}")
        J[phase] = agent.evaluate().metrics["cost"]
        if phase:
            phased = agent
    plant = make_plant("example1")
    J_lqr = simulate(plant, AugmentedLQR(plant, ConstantDelay(3)), 3).cost(plant)
    assert J[3] < 0.9 * J[0] and J[3] < 0.9 * J_lqr
    assert all(abs(w - 1.0) < 1e-6 for w in phased.view.omega)
    again = load(tmp_path / "phase3")
    assert again.view == phased.view
    z = torch.randn(4, 4, 2, dtype=F64).numpy()
    for k in (0, 5):
        np.testing.assert_array_equal(again.predict(z, k=k), phased.predict(z, k=k))
    assert np.abs(phased.predict(z, k=0) - phased.predict(z, k=5)).max() > 1e-3


@pytest.mark.parametrize(
    ("settings", "key", "allowed"),
    [
        ({"phase": -1}, "algo.phase", "≥ 0"),
        ({"phase": 9}, "algo.phase", "8 harmonics"),
        ({"phase": "three"}, "algo.phase", "integer"),
        ({"omega": 1.0}, "algo.omega", "set algo.phase"),
        ({"phase": 2, "omega": 4.0}, "algo.omega", "(0, π]"),
        ({"phase": 2, "omega": 0.0}, "algo.omega", "> 0"),
        ({"phase": 2, "uncertainty": "expected"}, "algo.phase", "uncertainty=none"),
        ({"phase": 2, "uncertainty": "ensemble"}, "algo.phase", "uncertainty=none"),
    ],
)
def test_a_bad_phase_setting_is_one_line_naming_its_key(settings, key, allowed):
    from dhp_torch import DHP
    from dhp_torch.config import ConfigError

    with pytest.raises(ConfigError) as info:
        DHP("example1", 2, seed=0, state="window", progress=False, **settings)
    assert info.value.key == key and allowed in str(info.value) and "\n" not in str(info.value)


def test_growth_rate_is_the_spectral_radius_of_a_constant_loop_and_of_a_period():
    """A constant loop: its spectral radius. Two stable matrices (ρ = 0.5 each) alternated: the loop
    grows by √ρ(M₂M₁) ≈ 2.1 per step, which no frozen-time radius shows."""
    from dhp_torch.analysis.closed_loop import growth_rate, spectral_radius

    g = np.random.default_rng(0)
    M = g.normal(size=(4, 4)) * 0.4
    assert growth_rate([M] * 400) == pytest.approx(spectral_radius(M), rel=2e-2)
    M1, M2 = np.array([[0.5, 2.0], [0.0, 0.5]]), np.array([[0.5, 0.0], [2.0, 0.5]])
    assert spectral_radius(M1) == pytest.approx(0.5) and spectral_radius(M2) == pytest.approx(0.5)
    assert growth_rate([M1, M2] * 200) == pytest.approx(spectral_radius(M2 @ M1) ** 0.5, rel=1e-2)
    assert growth_rate([M1, M2] * 200) > 2


def test_recorded_data_without_steps_is_refused_for_a_phase_aware_model():
    from dhp_torch.config import ConfigError
    from dhp_torch.dynamics.builders import make_plant
    from dhp_torch.models.identification import IdentificationSettings, identify_model

    plant = make_plant("example1")
    x = torch.zeros(50, 2, dtype=F64)
    data = (x, x, torch.zeros(50, 1, dtype=F64), x)
    with pytest.raises(ConfigError) as info:
        identify_model(
            plant, ModelNet(2, 1, phase=1), torch.Generator(), IdentificationSettings(), transitions=data
        )
    assert info.value.key == "algo.phase" and "step k" in str(info.value)


def test_a_given_omega_is_the_clock_the_run_uses():
    """``algo.omega`` is taken as given, not learnt: a deliberately wrong ω (0.9 for cos k) is what the
    model, the view and the identification record hold."""
    from dhp_torch import DHP

    budget = dict(samples=400, iterations=2, i_max=2, states=64, eval_states=16, progress=False)
    agent = DHP("example1", 2, seed=0, state="window", phase=1, omega=0.9, **budget).learn()
    assert agent.model.omega == (0.9,) and agent.view.omega == (0.9,)
    assert agent.identification["phase"] == {"omega": 0.9, "given": True}
