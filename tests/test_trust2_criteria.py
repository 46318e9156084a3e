"""Tests that catch every criterion (issue 38, item 6) of the verification (verify.py), the dual-mode law
(terminal.py) and the clairvoyant controller's consistency check (bound.py): each fails when its
criterion is removed or narrowed (the mutants are listed in the issue's report)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import dhp_torch.training.verify as verify
from dhp_torch.analysis.clairvoyant import Clairvoyant
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.builders import make_plant
from dhp_torch.dynamics.delays import ConstantDelay, ConstantDelays, RandomDelay
from dhp_torch.dynamics.simulate import Trajectory, simulate
from dhp_torch.training.verify import Verifier, VerifySettings
from dhp_torch.variants.terminal import DualMode, DualModeSettings, check_dual_mode
from tests.test_terminal import Sentinel, linear_model

H = 4  # φ and three box histories
N = 100  # Example 1's horizon


# ------------------------------------------------------------------------- the verification's criteria
def _rollouts() -> dict:
    """Four rollouts that settle inside the box: x(k) = [1, −1]·0.5^k, u = 0.1."""
    decay = 0.5 ** torch.arange(N + 1, dtype=torch.float64)
    x = torch.stack((decay, -decay), -1).expand(H, N + 1, 2).clone()
    return {
        "x": x,
        "u": torch.full((H, N, 1), 0.1, dtype=torch.float64),
        "diverged": torch.zeros(H, dtype=bool),
    }


def _check(monkeypatch, rollouts: dict, delay=None, **settings) -> tuple[verify.Verification, list]:
    """The verification of a controller whose rollouts on the model are ``rollouts`` (planted)."""
    seen = []

    def planted(plant, controller, schedule, phi=None, **_):
        seen.append(schedule)
        B = phi.shape[0]
        x = rollouts["x"].repeat(B // H, 1, 1)
        tau = np.full(N, getattr(schedule, "tau", 2))
        return Trajectory(
            x, rollouts["u"].repeat(B // H, 1, 1), torch.zeros(B, N, 2, dtype=torch.float64), tau,
            rollouts["diverged"].repeat(B // H),
        )  # fmt: skip

    monkeypatch.setattr(verify, "simulate", planted)
    plant = make_plant("example1")
    verifier = Verifier(plant, delay or ConstantDelay(2), 2, [0], VerifySettings(histories=H - 1, **settings))
    return verifier.check(Sentinel(1, 1))[0], seen


def test_rollouts_that_settle_inside_the_box_verify(monkeypatch):
    v, _ = _check(monkeypatch, _rollouts())
    assert v.verified and (v.rollouts, v.settled, v.inside, v.diverged) == (H, H, H, 0)
    assert v.u_max_ratio == pytest.approx(0.05) and v.V_mean == pytest.approx(v.V_phi)


def test_a_rollout_that_settles_but_leaves_the_box_scale_does_not_count(monkeypatch):
    r = _rollouts()
    k = torch.arange(5, N + 1, dtype=torch.float64)
    r["x"][1, 5:, 0] = 9.0 * 0.5 ** (k - 5)  # 6× the box (1.5) at k = 5, then settles
    v, _ = _check(monkeypatch, r)
    assert not v.verified and (v.settled, v.inside) == (H - 1, H - 1) and "inside 5×" in v.reason
    assert _check(monkeypatch, r, box_scale=6.5)[0].verified  # 9 < 6.5 × 1.5


def test_exactly_one_failing_rollout_of_the_set(monkeypatch):
    r = _rollouts()
    r["x"][2] = torch.tensor([1.0, -1.0], dtype=torch.float64)  # never settles
    v, _ = _check(monkeypatch, r)
    assert not v.verified and v.settled == H - 1 and v.reason.startswith(f"{H - 1}/{H} rollouts")
    assert _check(monkeypatch, r, min_settled=0.75)[0].verified  # 3 of 4 is enough
    assert not _check(monkeypatch, r, min_settled=0.76)[0].verified  # ⌈0.76·4⌉ = 4


def test_a_rollout_that_nearly_settles_does_not(monkeypatch):
    r = _rollouts()
    r["x"][3, 50:] = torch.tensor([0.03, 0.0], dtype=torch.float64)  # 3 % of ‖x(0)‖∞ from k = 50 on
    assert _check(monkeypatch, r)[0].settled == H - 1
    r["x"][3, 50:] = torch.tensor([0.019, 0.0], dtype=torch.float64)  # inside the 2 % band
    assert _check(monkeypatch, r)[0].settled == H


def test_the_input_margin_is_a_bound_not_a_strict_one(monkeypatch):
    r = _rollouts()
    r["u"][0, 3] = 4.0  # 2 × the input box (2.0): allowed with u_margin = 1
    v, _ = _check(monkeypatch, r)
    assert v.verified and v.u_max_ratio == pytest.approx(2.0)
    r["u"][0, 3] = 4.02
    v, _ = _check(monkeypatch, r)
    assert not v.verified and "2.01× the input box" in v.reason
    assert _check(monkeypatch, r, u_margin=1.1)[0].verified


def test_a_diverged_rollout_fails_and_makes_the_mean_cost_infinite(monkeypatch):
    r = _rollouts()
    r["x"][3, 50:] = float("nan")
    r["diverged"][3] = True
    v, _ = _check(monkeypatch, r)
    assert not v.verified and (v.diverged, v.inside, v.settled) == (1, H - 1, H - 1)
    assert v.V_mean == float("inf") and "(1 diverge)" in v.reason


def test_every_constant_delay_of_a_set_is_rolled_out(monkeypatch):
    v, seen = _check(monkeypatch, _rollouts(), delay=ConstantDelays((1, 2, 3)))
    assert [s.tau for s in seen] == [1, 2, 3] and v.rollouts == 3 * H


# ------------------------------------------------------------------------- the dual-mode law's criteria
@pytest.fixture
def law_parts():
    plant = make_plant("example1")
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    return plant, linear_model([(A, Ad, B)])


@pytest.mark.parametrize("steps", [0, 1, 4])
def test_the_local_input_stays_in_the_box_after_every_newton_step(law_parts, steps):
    """A window far out (radius 100): −K z is beyond the input box ±2, so every step (and 0 steps)
    ends on the box's edge, never outside it."""
    plant, model = law_parts
    law = DualMode(Sentinel(1, 1), model, plant, 2, 1.0, radius=100.0, newton_steps=steps)
    z = 1.4 * torch.sign(law.K[0]).reshape(1, 3, 2)  # every entry pushing u the same way
    free = -(law.K[0] @ z.flatten(-2)[0]).item()
    assert abs(free) > 2.0
    assert law.local(z).item() == pytest.approx(float(np.sign(free)) * 2.0, abs=1e-12)


def test_the_switch_radius_is_strict_on_the_scaled_window(law_parts):
    plant, model = law_parts
    law = DualMode(Sentinel(1, 1), model, plant, 2, 1.0, radius=0.3)
    edge = torch.zeros(1, 3, 2, dtype=torch.float64)
    edge[0, 2, 1] = 0.3 * 1.5  # x(k−τ) alone at the radius × the box
    assert law(0, edge[:, 2], edge).item() == 7.0  # not inside: the trained action
    edge[0, 2, 1] = 0.29 * 1.5
    assert law(0, edge[:, 2], edge).item() == pytest.approx(law.local(edge).item(), abs=1e-12)


@pytest.mark.parametrize(
    ("cfg", "key"),
    [
        ({"weight": 0.99}, "c.weight"),
        ({"radius": -0.1}, "c.radius"),
        ({"newton_steps": -1}, "c.newton_steps"),
    ],
)
def test_dual_mode_settings_are_bounded(cfg, key):
    with pytest.raises(ConfigError) as info:
        DualModeSettings.from_config(cfg, "c")
    assert info.value.key == key
    assert DualModeSettings.from_config({"weight": 1.0, "radius": 0.0, "newton_steps": 0}, "c")


def test_the_dual_mode_needs_one_constant_delay_of_at_least_one():
    assert check_dual_mode(ConstantDelay(1), 0, False, "d", "k") == 1
    for delay in (ConstantDelay(0), RandomDelay(1, 3, seed=0), None):
        with pytest.raises(ConfigError, match="constant delay τ ≥ 1"):
            check_dual_mode(delay, 0, False, "d", "k")
    for phase, reads_delay in ((1, False), (0, True)):
        with pytest.raises(ConfigError) as info:
            check_dual_mode(ConstantDelay(2), phase, reads_delay, "d", "k")
        assert info.value.key == "k"


# --------------------------------------------------------------- the clairvoyant controller's check
@pytest.fixture(scope="module")
def clairvoyant():
    plant = make_plant("example1", horizon=20)
    controller = Clairvoyant(plant, ConstantDelay(2), restarts=1, iterations=20)
    traj = simulate(plant, controller, ConstantDelay(2))
    return controller, traj


def _window(traj, k: int, L: int = 3) -> torch.Tensor:
    """The window [x(k), x(k−1), …] the simulator hands the controller, φ(s) = x0 before k = 0."""
    rows = [traj.x[0, max(k - j, 0)] for j in range(L)]
    return torch.stack(rows).unsqueeze(0)


def test_a_clairvoyant_call_with_a_wrong_delayed_state_is_refused(clairvoyant):
    controller, traj = clairvoyant
    k = 5
    right = controller(k, traj.x_del[:, k], _window(traj, k))
    assert torch.equal(right, controller.bound.u[k].unsqueeze(0))
    with pytest.raises(ValueError, match=r"x\(5\)−τ\(5\)|x\(5−τ\(5\)\)"):
        controller(k, traj.x_del[:, k] + 1e-6, _window(traj, k))


def test_a_clairvoyant_call_off_its_trajectory_or_its_steps_is_refused(clairvoyant):
    controller, traj = clairvoyant
    wrong = _window(traj, 5).clone()
    wrong[0, 0, 0] += 1e-6
    with pytest.raises(ValueError, match=r"its x\(5\)"):
        controller(5, traj.x_del[:, 5], wrong)
    phi = _window(traj, 0).clone()
    phi[0, 2, 1] += 1e-6  # x(−2) of φ
    with pytest.raises(ValueError, match="initial history"):
        controller(0, traj.x_del[:, 0], phi)
    for k in (-1, 20):
        with pytest.raises(ValueError, match="k = 0 … 19"):
            controller(k, traj.x_del[:, 0], _window(traj, 0))
