"""agent.linearize(): the delay-augmented closed loop at the origin as a python-control StateSpace."""

from __future__ import annotations

import control
import numpy as np
import pytest

from dhp_torch.analysis.closed_loop import _radii, linearize, model_matrices
from dhp_torch.config import ConfigError
from dhp_torch.plants.model import ModelPlant
from tests.test_analysis import _radius_by_hand
from tests.test_api import TINY


@pytest.fixture(scope="module")
def agents(tiny_agent):
    """Tiny DHP runs on Example 1 at τ = 2 (Ad ≠ 0, F(k) = cos k, γ² = 0.1), the paper's view (the
    session's) and the window view."""
    from dhp_torch import DHP

    return {
        "current": tiny_agent,
        "window": DHP("example1", 2, seed=1, state="window", **TINY).learn(),
    }


def _matrices(agent, on: str) -> tuple[np.ndarray, ...]:
    """(A, Ad, B) read here: the plant's nominal matrices, or the model network's Jacobians at 0."""
    if on == "nominal":
        return tuple(M.numpy() for M in agent.plant.nominal_linear())
    return tuple(M.numpy() for M in ModelPlant(agent.model, agent.plant).nominal_linear())


@pytest.mark.parametrize("on", ["model", "nominal"])
@pytest.mark.parametrize("tau", [None, 1, 3])
def test_poles_are_the_roots_of_the_characteristic_equation(agents, on, tau):
    """Spectral radius of the StateSpace = max |λ| of det(λ^τ(λI − A − BK_x) − (Ad + BK_d)) (n = 2)."""
    agent = agents["current"]
    sys = agent.linearize(on=on, tau=tau)
    A, Ad, B = _matrices(agent, on)
    K = linearize(agent.action, agent.view, 2)[0]
    t = 2 if tau is None else tau  # default: the training delay
    assert sys.isdtime() and sys.nstates == 2 * (t + 1)
    hand = _radius_by_hand(A, Ad, B, K[:, :2], K[:, 2:], t)
    assert float(np.abs(sys.poles()).max()) == pytest.approx(hand, rel=1e-10)


@pytest.mark.parametrize("view", ["current", "window"])
def test_poles_equal_the_analysis_record(agents, view):
    """What analyze() writes under spectral_radius (model and nominal) is the StateSpace's radius."""
    agent = agents[view]
    gains = linearize(agent.action, agent.view, agent.plant.n)
    window = view == "window"
    for on in ("model", "nominal"):
        record = _radii(gains, _matrices(agent, on), [0, 1, 2], window)
        for t in (0, 1, 2):
            radius = float(np.abs(agent.linearize(on=on, tau=t).poles()).max())
            assert radius == pytest.approx(record[str(t)][0], rel=1e-10, abs=1e-12)


def test_each_member_is_analysed_with_its_own_model(tiny_pair):
    """An ensemble's members have their own model networks: member 1's radius in the analysis record
    is its gain on its own model, the StateSpace that linearize(member=1) gives."""
    agent = tiny_pair
    gains = linearize(agent.action, agent.view, agent.plant.n)
    record = _radii(gains, model_matrices(agent), [2], False)["2"]
    for j in (0, 1):
        radius = float(np.abs(agent.linearize(member=j).poles()).max())
        assert record[j] == pytest.approx(radius, rel=1e-10)
    assert record[0] != pytest.approx(record[1], rel=1e-6)  # the members differ: the check can fail


def test_input_is_a_disturbance_on_u_and_the_output_the_augmented_state(agents):
    """control.step_response of the StateSpace = the linear delayed loop iterated here by hand,
    x(k+1) = A x(k) + Ad x(k−τ) + B (K_x x(k) + K_d x(k−τ) + d), d = 1 from k = 0, zero history."""
    agent = agents["current"]
    A, Ad, B = _matrices(agent, "nominal")
    K = linearize(agent.action, agent.view, 2)[0]
    tau, N = 2, 12
    sys = agent.linearize(on="nominal")
    y = control.step_response(sys, T=np.arange(N + 1)).outputs[:, 0, :]  # (L·n, N+1)
    x = [np.zeros(2)] * (tau + 1)  # x(−τ) … x(0), newest last
    for _ in range(N):
        x_now, x_del = x[-1], x[-1 - tau]
        u = K[:, :2] @ x_now + K[:, 2:] @ x_del + 1.0
        x.append(A @ x_now + Ad @ x_del + B @ u)
    x = np.array(x[tau:])  # x(0) … x(N)
    np.testing.assert_allclose(y[0:2].T, x, rtol=1e-12, atol=1e-12)  # outputs x(k)
    np.testing.assert_allclose(y[4:6, 2:].T, x[:-2], rtol=1e-12, atol=1e-12)  # outputs x(k−2)
    assert sys.input_labels == ["d1"] and sys.output_labels[4:6] == ["x1(k-2)", "x2(k-2)"]


def test_the_open_loop_closes_to_the_closed_loop(agents):
    """The loop broken at u (for margins): closed with negative feedback it has the closed loop's poles."""
    agent = agents["current"]
    closed, open_ = agent.linearize(on="model"), agent.linearize(on="model", loop="open")
    back = control.feedback(open_, 1)  # negative feedback, python-control's convention
    np.testing.assert_allclose(
        np.sort_complex(back.poles()), np.sort_complex(closed.poles()), rtol=1e-9, atol=1e-12
    )


def test_bad_arguments_name_their_key(agents):
    agent = agents["window"]
    with pytest.raises(ConfigError, match=r"'tau'.*≤ 2"):
        agent.linearize(tau=3)  # the window holds x(k) … x(k−2)
    with pytest.raises(ConfigError, match="'on'"):
        agent.linearize(on="plant")
    with pytest.raises(ConfigError, match="'member'"):
        agent.linearize(member=1)
