"""Plant steps against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from dhp_torch.config import ConfigError
from dhp_torch.plants import DelayedLinearPlant, build_plant
from dhp_torch.plants.nonlinearities import resolve
from dhp_torch.plants.uncertainty import Uncertainty

T = torch.float64


def _t(*rows):
    return torch.tensor(rows, dtype=T)


def test_example1_step_by_hand(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example1"]).plant)
    x, xd, u = _t([1.0, -1.0]), _t([0.5, 2.0]), _t([0.3])
    k = 3
    F = math.cos(k)
    # A x = [-1, -2]; Ad xd = [0.55, 0.7]; B u = [0, 0.3]
    # E1 x = [0, 0, 0]; E2 u = [0, 0.3, 0]; Ed xd = [0, 0, 2.5] -> H F (·) = F [0.25, 0.3]
    expected = _t([-1 + 0.55 + F * 0.25, -2 + 0.7 + 0.3 + F * 0.3])
    got = plant.step(x, xd, u, torch.tensor([k]))
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-14)


def test_example2_step_by_hand(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example2"]).plant)
    x, xd, u = _t([1.0, -1.0, 1.0]), _t([0.2, 0.4, -0.5]), _t([0.7])
    k = 5
    F = math.sin(k)
    Ax = [0.7 - 0.5, 0.05 - 0.8, -0.3 + 0.6]
    Adxd = [-0.04, -0.04 - 0.05, 0.1]
    Bu = [0.21, 0.0, 0.42]
    e = 0.2 * 1.0 + 0.3 * 1.0 + 0.4 * 0.7  # E1 x + E2 u (Ed = 0)
    dlt = [0.1 * F * e, 0.0, 0.2 * F * e]
    f = [0.4 * -0.5, 0.0, 0.2 * math.sin(0.4)]
    expected = _t([Ax[i] + Adxd[i] + Bu[i] + dlt[i] + f[i] for i in range(3)])
    torch.testing.assert_close(plant.step(x, xd, u, torch.tensor([k])), expected, rtol=0, atol=1e-14)


def test_reactor_step_by_hand(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=reactor", "plant.rho=0.3"]).plant)
    x, xd, u = _t([1.0, -1.0]), _t([0.5, -2.0]), _t([0.4])
    k, dt = 7, 0.05
    s = math.sin(k * dt)
    x1dot = -2.0 * 1.0 + 0.5 * -1.0 + 0.3 * s * (-2.0) ** 2
    x2dot = -2.0 * -1.0 + 0.5 * 0.5 + 0.5 * -2.0 + 1.0 * 0.4 + 0.3 * s * 0.5**2
    expected = _t([1.0 + dt * x1dot, -1.0 + dt * x2dot])
    torch.testing.assert_close(plant.step(x, xd, u, torch.tensor([k])), expected, rtol=0, atol=1e-14)


def test_batched_step_matches_rows(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example2"]).plant)
    g = torch.Generator().manual_seed(1)
    x, xd, u = (torch.randn(6, d, generator=g, dtype=T) for d in (3, 3, 1))
    k = torch.arange(6)
    batched = plant.step(x, xd, u, k)
    rows = torch.cat([plant.step(x[i : i + 1], xd[i : i + 1], u[i : i + 1], k[i : i + 1]) for i in range(6)])
    torch.testing.assert_close(batched, rows, rtol=0, atol=1e-15)


def test_nominal_linear_matches_step_with_zero_uncertainty(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=reactor", "plant.rho=0"]).plant)
    A, Ad, B = plant.nominal_linear()
    x, xd, u = _t([0.3, -0.2]), _t([0.1, 0.4]), _t([1.5])
    expected = x @ A.T + xd @ Ad.T + u @ B.T
    torch.testing.assert_close(plant.step(x, xd, u, torch.tensor([11])), expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("kind", "fn"),
    [("cos", math.cos), ("sin", math.sin), ("zero", lambda k: 0.0), ("constant", lambda k: -0.5)],
)
def test_uncertainty_kinds(kind, fn):
    F = Uncertainty(kind=kind, value=-0.5)
    k = torch.arange(0, 20)
    torch.testing.assert_close(F(k), torch.tensor([fn(i) for i in range(20)], dtype=T))


def test_random_uncertainty_is_seeded_function_of_k():
    F = Uncertainty(kind="random", seed=4)
    far = F(torch.tensor([5000]))  # grows the table
    first = F(torch.arange(10))
    again = Uncertainty(kind="random", seed=4)
    torch.testing.assert_close(again(torch.arange(10)), first)
    torch.testing.assert_close(again(torch.tensor([5000])), far)
    assert (first.abs() <= 1).all() and first.std() > 0.1
    assert not torch.equal(Uncertainty(kind="random", seed=5)(torch.arange(10)), first)


def test_initial_history_constant_and_explicit(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example1"]).plant)
    torch.testing.assert_close(plant.initial_history(2), _t([1.0, -1.0], [1.0, -1.0], [1.0, -1.0]))
    cfg = compose_cfg("evaluate", ["plant=example1", "plant.history=[[3,3],[2,2],[1,-1]]"])
    plant = build_plant(cfg.plant)
    # listed oldest first (s = −2, −1, 0); returned newest first
    torch.testing.assert_close(plant.initial_history(2), _t([1.0, -1.0], [2.0, 2.0], [3.0, 3.0]))
    torch.testing.assert_close(plant.initial_history(1), _t([1.0, -1.0], [2.0, 2.0]))


def test_plant_without_target_is_the_class_of_eq1(compose_cfg):
    cfg = compose_cfg("evaluate", ["plant=example2"]).plant
    with_target = build_plant(cfg)
    without = build_plant({k: v for k, v in cfg.items() if k != "_target_"})
    assert type(without) is DelayedLinearPlant
    x, x_del, u = _t([0.3, -0.2, 0.5]), _t([0.1, 0.4, -0.6]), _t([0.7])
    k = torch.tensor([3])
    torch.testing.assert_close(without.step(x, x_del, u, k), with_target.step(x, x_del, u, k))


def test_resolve_checks_f_on_a_tiny_batch():
    assert resolve("example2", 3) is resolve("example2")
    with pytest.raises(ConfigError, match=r"on zeros \(2, 4\) it raised ValueError") as info:
        resolve("example2", 4)
    assert info.value.key == "plant.f"
    with pytest.raises(ConfigError, match="unknown option"):
        resolve(["not", "a", "name"], 2)


def test_box_half_widths_one_or_per_coordinate(compose_cfg):
    plant = build_plant(compose_cfg("evaluate", ["plant=example2", "plant.box.x=[1.0, 2.0, 3.0]"]).plant)
    assert plant.box_x.tolist() == [1.0, 2.0, 3.0] and plant.box_u.tolist() == [2.0]
    plant = build_plant(compose_cfg("evaluate", ["plant=example2", "plant.box.x=0.5"]).plant)
    assert plant.box_x.tolist() == [0.5] * 3
