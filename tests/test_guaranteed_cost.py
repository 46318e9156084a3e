"""The guaranteed-cost LMI controller: its bound holds on the linear part of Example 2."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.base import build_controller
from dhp_torch.algorithms.guaranteed_cost import GuaranteedCost
from dhp_torch.config import ConfigError
from dhp_torch.core.metrics import cost
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import build_plant

HORIZON = 300
UNCERTAINTIES = {
    "cos": ["plant.uncertainty.kind=cos"],
    "sin": ["plant.uncertainty.kind=sin"],
    "plus_one": ["plant.uncertainty.kind=constant", "plant.uncertainty.value=1.0"],
    "minus_one": ["plant.uncertainty.kind=constant", "plant.uncertainty.value=-1.0"],
    "random": ["plant.uncertainty.kind=random", "plant.uncertainty.seed=7"],
}


def _linear_example2(compose_cfg, *overrides: str, tau: int = 2):
    """Example 2 with f = 0, and the guaranteed_cost controller built from its config."""
    cfg = compose_cfg(
        "evaluate", ["plant=example2", "plant.f=zero", "controller=guaranteed_cost", *overrides]
    )
    plant = build_plant(cfg.plant)
    assert plant.f_spec == "zero"
    delay = ConstantDelay(tau)
    return plant, build_controller(cfg.controller, plant, delay), delay


def _cost(plant, traj) -> float:
    return cost(
        traj.x[0].numpy(), traj.u[0].numpy(), traj.x_del[0].numpy(),
        plant.Q.numpy(), plant.R.numpy(), plant.gamma2,
    )  # fmt: skip


@pytest.mark.parametrize("kind", list(UNCERTAINTIES))
@pytest.mark.parametrize("tau", [1, 2, 3, 4])
def test_bound_holds_and_loop_is_stable(compose_cfg, tau, kind):
    plant, ctrl, delay = _linear_example2(compose_cfg, *UNCERTAINTIES[kind], tau=tau)
    assert isinstance(ctrl, GuaranteedCost) and ctrl.tau == tau and ctrl.status == "optimal"
    traj = simulate(plant, ctrl, delay, horizon=HORIZON)
    assert not bool(traj.diverged[0]) and torch.isfinite(traj.x).all()
    J = _cost(plant, traj)
    assert 0 < J <= ctrl.bound
    x_norm = traj.x[0].norm(dim=-1)
    assert x_norm[-1] < 1e-6 * x_norm[0]
    assert x_norm.max() < 10 * x_norm[0]


def test_bound_grows_with_tau_but_the_gain_barely_moves(compose_cfg):
    ctrls = [_linear_example2(compose_cfg, tau=tau)[1] for tau in (1, 2, 3, 4)]
    bounds = [c.bound for c in ctrls]
    assert bounds == sorted(bounds) and len(set(bounds)) == 4
    # the LMI is delay-independent; only the objective's history term depends on d
    assert all(torch.allclose(c.K, ctrls[0].K, atol=0.2) for c in ctrls)


def test_certificate_decreases_along_a_nonconstant_history(compose_cfg):
    """W(k+1) − W(k) + ℓ(k) ≤ 0 step by step, W = xᵀPx + Σ_{i=k−d}^{k−1} xᵀ(S − γ²I)x."""
    history = "[[0.5,0.2,-0.3],[-1.0,0.4,0.8],[0.3,-0.6,0.1],[1.0,-1.0,1.0]]"  # oldest first
    plant, ctrl, delay = _linear_example2(
        compose_cfg, "plant.uncertainty.kind=random", f"plant.history={history}", tau=3
    )
    traj = simulate(plant, ctrl, delay, horizon=60)
    phi = plant.initial_history(3).numpy()[::-1]  # φ(−3) … φ(0)
    xs = np.vstack((phi[:-1], traj.x[0].numpy()))  # x(−3) … x(60)
    S_eff = ctrl.S - plant.gamma2 * np.eye(plant.n)

    def W(k: int) -> float:
        past = xs[k : k + 3]  # x(k−3) … x(k−1)
        x = xs[k + 3]
        return float(x @ ctrl.P @ x + np.einsum("si,ij,sj->", past, S_eff, past))

    assert W(0) == pytest.approx(ctrl.bound, rel=1e-12)
    stage = plant.cost_terms(traj.x[0, :-1], traj.u[0], traj.x_del[0]).numpy()
    steps = np.array([W(k + 1) - W(k) + stage[k] for k in range(60)])
    assert steps.max() <= 1e-9 * ctrl.bound
    assert _cost(plant, traj) <= ctrl.bound


def test_law_info_and_default_tau(compose_cfg):
    plant, ctrl, _ = _linear_example2(compose_cfg, tau=2)
    window = plant.initial_history(2).unsqueeze(0).repeat(4, 1, 1)
    u = ctrl(0, window[:, 2], window)
    assert u.shape == (4, 1) and torch.allclose(u, window[:, 0] @ ctrl.K.T)
    info = json.loads(json.dumps(ctrl.info()))
    assert set(info) == {"K", "bound", "tau", "solver", "status"}
    assert info["solver"] == "CLARABEL" and np.array(info["K"]).shape == (1, 3)
    random = GuaranteedCost(plant, RandomDelay(4, 8, seed=0))
    assert random.tau == 8 and random.bound == pytest.approx(GuaranteedCost(plant, tau=8).bound)


def test_reactor_is_rejected(compose_cfg):
    cfg = compose_cfg("evaluate", ["plant=reactor", "controller=guaranteed_cost"])
    plant = build_plant(cfg.plant)
    with pytest.raises(ConfigError, match=re.escape("needs a plant of eq. (1) with H, E1, E2, Ed")):
        build_controller(cfg.controller, plant, ConstantDelay(2))


@pytest.mark.parametrize(
    "overrides",
    [
        # no input and an unstable A
        ["plant.A=[[1.2,0,0],[0,1.2,0],[0,0,1.2]]", "plant.B=[[0.0],[0.0],[0.0]]", "plant.E2=[[0.0]]"],
        # a huge ΔA that K cannot cancel (E2 = 0)
        ["plant.H=[[10.0],[0.0],[20.0]]", "plant.E2=[[0.0]]"],
    ],
    ids=["B0_unstable_A", "huge_H"],
)
def test_infeasible_lmi_is_reported(compose_cfg, overrides):
    with pytest.raises(ConfigError, match="LMI infeasible") as err:
        _linear_example2(compose_cfg, *overrides)
    assert err.value.key == "controller"


def test_a_wrong_solution_fails_the_post_check(compose_cfg, monkeypatch):
    solve = GuaranteedCost._solve

    def wrong(self, x0, phi):
        X, Z, Y, eps, status = solve(self, x0, phi)
        return X, Z, 3 * Y, eps, status  # K = 3 K*: (D) no longer holds

    monkeypatch.setattr(GuaranteedCost, "_solve", wrong)
    with pytest.raises(ConfigError, match="badly conditioned: the decrease condition"):
        _linear_example2(compose_cfg)


def test_scs_agrees_with_clarabel(compose_cfg):
    plant, ctrl, _ = _linear_example2(compose_cfg, tau=2)
    scs = GuaranteedCost(plant, tau=2, solver="SCS")
    assert scs.solver == "SCS" and scs.bound == pytest.approx(ctrl.bound, rel=1e-4)
    assert torch.allclose(scs.K, ctrl.K, atol=1e-3)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["controller.solver=MOSEK"], "controller.solver"),
        (["controller.tau=-1"], "controller.tau"),
        (["plant.gamma2=1.5"], "plant.gamma2"),
    ],
)
def test_bad_settings_name_their_key(compose_cfg, overrides, key):
    with pytest.raises(ConfigError) as err:
        _linear_example2(compose_cfg, *overrides)
    assert err.value.key == key
