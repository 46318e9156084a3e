"""The dual-mode controller (controller=dual_mode): the local law near the origin and its checks."""

from __future__ import annotations

import control
import numpy as np
import pytest
import torch

from dhp_torch import evaluate, make_plant, train
from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.classical import AugmentedLQR, augment
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.models.networks import ModelNet
from dhp_torch.variants.terminal import DualMode, linearisation
from tests.test_train import FAST, TINY

EPS = 1e-5
"""tanh(εX)/ε = X − ε²X³/3: a model network this small inside is linear to about 1e-10."""


def linear_model(blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], hidden: int = 8) -> ModelNet:
    """A model network whose member j is x̂(k+1) = A_j x(k) + Ad_j x(k−τ) + B_j u(k) (to ~1e-10)."""
    n, m = blocks[0][2].shape
    net = ModelNet(n, m, hidden=hidden, members=len(blocks))
    with torch.no_grad():
        net.v.zero_(), net.b.zero_(), net.w.zero_()
        for j, (A, Ad, B) in enumerate(blocks):
            M = torch.as_tensor(np.hstack([A, Ad, B]))
            for i in range(2 * n + m):
                net.v[j, i, i] = EPS
                net.w[j, i] = M[:, i] / EPS
    return net


class Sentinel(Controller):
    """A stand-in for the trained action: 7 everywhere, so the switch is visible."""

    history_len = 0

    def __init__(self, members: int, m: int) -> None:
        self.members, self.m = members, m

    def __call__(self, k, x_del, window):
        return torch.full((window.shape[0], self.m), 7.0, dtype=window.dtype)


@pytest.fixture
def example1():
    plant = make_plant("example1")  # Ad ≠ 0, γ² = 0.1
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    assert np.abs(Ad).sum() > 0 and plant.gamma2 > 0
    return plant, (A, Ad, B)


def expected_gain(plant, A, Ad, B, tau, weight):
    n = plant.n
    N = n * (tau + 1)
    Qz = np.zeros((N, N))
    Qz[:n, :n] = weight * plant.Q.numpy() - plant.gamma2 * np.eye(n)
    K, _, _ = control.dlqr(*augment(A, Ad, B, tau), Qz, plant.R.numpy())
    return np.asarray(K)


def test_linearisation_is_the_model_jacobian_per_member():
    torch.manual_seed(0)
    net = ModelNet(3, 2, hidden=6, members=2)  # random, nonlinear
    A, Ad, B = linearisation(net)
    h = 1e-6
    for j in range(2):
        for name, J, which in (("A", A, 0), ("Ad", Ad, 1), ("B", B, 2)):
            base = [torch.zeros(2, 1, 3, dtype=torch.float64)] * 2 + [
                torch.zeros(2, 1, 2, dtype=torch.float64)
            ]
            cols = []
            for i in range(J.shape[-1]):
                plus = [t.clone() for t in base]
                minus = [t.clone() for t in base]
                plus[which][j, 0, i], minus[which][j, 0, i] = h, -h
                with torch.no_grad():
                    cols.append(((net(*plus) - net(*minus))[j, 0] / (2 * h)).numpy())
            np.testing.assert_allclose(J[j], np.stack(cols, -1), atol=1e-7, err_msg=name)


@pytest.mark.parametrize("weight", [1.0, 10.0])
def test_local_law_is_the_lqr_of_a_linear_model(example1, weight):
    """Known answer: on a linear model the local law is u = −K_c z, K_c the LQR of that model on the
    window, member by member (member 1's A differs); with c = 1 and the plant's own nominal matrices it
    is the exact-delay LQR of the comparators (an independent design)."""
    plant, (A, Ad, B) = example1
    tau = 2
    A1 = A + 0.05
    model = linear_model([(A, Ad, B), (A1, Ad, B)])
    law = DualMode(Sentinel(2, plant.m), model, plant, tau, weight, radius=10.0)
    for j, Aj in enumerate((A, A1)):
        np.testing.assert_allclose(law.K[j].numpy(), expected_gain(plant, Aj, Ad, B, tau, weight), rtol=1e-6)
    if weight == 1.0:
        lqr = AugmentedLQR(plant, ConstantDelay(tau))
        np.testing.assert_allclose(law.K[0].numpy(), lqr.K.numpy(), rtol=1e-6)
    g = torch.Generator().manual_seed(1)
    z = (torch.rand(2 * 4, tau + 1, plant.n, generator=g, dtype=torch.float64) - 0.5) * 0.4  # inside ±box_u
    u = law.local(z).unflatten(0, (2, 4))
    for j in range(2):
        np.testing.assert_allclose(
            u[j].numpy(), -(z.unflatten(0, (2, 4))[j].flatten(1) @ law.K[j].T).numpy(), atol=1e-7
        )


def test_local_law_solves_eq_28_on_a_nonlinear_model():
    """On a nonlinear model the Newton steps reach the stationary point of uᵀRu + ẑ(k+1)ᵀP ẑ(k+1)."""
    plant = make_plant("example2")
    torch.manual_seed(3)
    model = ModelNet(plant.n, plant.m, hidden=8, members=2, init=0.3)
    tau = 3
    law = DualMode(Sentinel(2, plant.m), model, plant, tau, 3.0, radius=10.0, newton_steps=8)
    g = torch.Generator().manual_seed(2)
    z = (torch.rand(2 * 5, tau + 1, plant.n, generator=g, dtype=torch.float64) - 0.5) * 0.6
    u = law.local(z).unflatten(0, (2, 5)).requires_grad_(True)
    assert (u.abs() < plant.box_u).all()  # not clipped: stationarity holds
    zz = z.unflatten(0, (2, 5))
    z_next = torch.cat((model(zz[:, :, 0], zz[:, :, tau], u), zz[:, :, :tau].flatten(-2)), dim=-1)
    value = ((u @ plant.R) * u).sum(-1) + torch.einsum("ebi,eij,ebj->eb", z_next, law.P, z_next)
    (grad,) = torch.autograd.grad(value.sum(), u)
    assert grad.abs().max() < 1e-9
    start = -torch.einsum("emN,ebN->ebm", law.K, zz.flatten(-2))
    assert (u.detach() - start).abs().max() > 1e-4  # the model is nonlinear: the steps did move u


def test_switch_is_on_the_whole_window(example1):
    plant, (A, Ad, B) = example1
    tau = 2
    law = DualMode(Sentinel(1, plant.m), linear_model([(A, Ad, B)]), plant, tau, 1.0, radius=0.1)
    near = torch.full((1, tau + 1, plant.n), 0.05, dtype=torch.float64)  # 0.05 / 1.5 < 0.1 of the box
    far = near.clone()
    far[0, tau, 0] = 0.3  # only x(k−τ) is outside
    x_del = near[:, tau]
    assert law(0, x_del, near).item() == pytest.approx(law.local(near).item(), abs=1e-12)
    assert law(0, far[:, tau], far).item() == 7.0
    assert law.local(near).item() != 7.0


def _run(compose_cfg, tmp_path):
    run = tmp_path / "run"
    train.run(compose_cfg("train", ["plant=example2", *FAST]), out_dir=run)
    return run


def test_dual_mode_evaluates_a_run_and_radius_zero_is_the_trained_action(compose_cfg, tmp_path):
    run = _run(compose_cfg, tmp_path)
    common = ["plant=example2", "delay=constant", "delay.tau=2", f"controller.run_dir={run}"]
    trained = evaluate.run(compose_cfg("evaluate", ["controller=trained", *common]), out_dir=tmp_path / "a")
    alone = evaluate.run(
        compose_cfg("evaluate", ["controller=dual_mode", "controller.radius=0", *common]),
        out_dir=tmp_path / "b",
    )
    assert alone["cost"] == pytest.approx(trained["cost"], rel=1e-12)
    dual = evaluate.run(
        compose_cfg("evaluate", ["controller=dual_mode", "controller.radius=0.5", *common]),
        out_dir=tmp_path / "c",
    )
    assert dual["controller"] == "dual_mode" and dual["controller_info"]["weight"] == 1.0
    assert dual["controller_info"]["radius"] == 0.5 and dual["cost"] != trained["cost"]


@pytest.mark.parametrize(
    "override, key",
    [
        ("controller.weight=0.5", "controller.weight"),
        ("controller.radius=-0.1", "controller.radius"),
        ("delay=random", "delay"),
        ("delay.tau=0", "delay"),
        ("controller.run_dir=nowhere", "controller.run_dir"),
    ],
)
def test_dual_mode_refuses_in_one_line(compose_cfg, tmp_path, override, key):
    run = _run(compose_cfg, tmp_path)
    overrides = ["plant=example2", "controller=dual_mode", f"controller.run_dir={run}", override]
    with pytest.raises(ConfigError) as err:
        evaluate.run(compose_cfg("evaluate", overrides), out_dir=tmp_path / "ev")
    assert err.value.key == key


def test_a_member_without_a_local_lqr_plays_its_action(example1):
    plant, (A, Ad, B) = example1
    tau = 2
    unstabilisable = (2.0 * np.eye(plant.n), Ad, np.zeros_like(B))  # B = 0, A unstable: no LQR
    law = DualMode(
        Sentinel(2, plant.m), linear_model([(A, Ad, B), unstabilisable]), plant, tau, 1.0, radius=1.0
    )
    assert law.found == [True, False] and law.info()["local_law"] == [True, False]
    near = torch.full((2, tau + 1, plant.n), 0.05, dtype=torch.float64)
    u = law(0, near[:, tau], near)
    assert u[1].item() == 7.0 and u[0].item() == pytest.approx(law.local(near)[0].item(), abs=1e-12)


def test_train_app_evaluates_the_dual_mode_law(compose_cfg, tmp_path):
    plain = train.run(compose_cfg("train", ["plant=example2", *FAST]), out_dir=tmp_path / "a")
    alone = train.run(
        compose_cfg("train", ["plant=example2", *FAST, "eval.dual_mode={radius: 0}"]), out_dir=tmp_path / "b"
    )
    assert alone["controller"] == "dual_mode" and alone["cost"] == pytest.approx(plain["cost"], rel=1e-12)
    dual = train.run(
        compose_cfg("train", ["plant=example2", *FAST, "eval.dual_mode={weight: 3, radius: 0.5}"]),
        out_dir=tmp_path / "c",
    )
    assert dual["controller_info"]["weight"] == 3.0 and dual["cost"] != plain["cost"]


@pytest.mark.parametrize(
    "overrides, key",
    [
        (["eval.dual_mode={weight: 0.5}"], "eval.dual_mode.weight"),
        (["eval.dual_mode={radius: 0.3, bogus: 1}"], "eval.dual_mode.bogus"),
        (["eval.dual_mode=3"], "eval.dual_mode"),
        (["eval.dual_mode={}", "delay@eval.delay=random"], "eval.delay"),
        (["eval.dual_mode={}", "algo.phase=1"], "eval.dual_mode"),
    ],
)
def test_train_app_refuses_before_training(compose_cfg, tmp_path, overrides, key):
    with pytest.raises(ConfigError) as err:
        train.run(compose_cfg("train", ["plant=example2", *FAST, *overrides]), out_dir=tmp_path)
    assert err.value.key == key
    assert not (tmp_path / "training.json").exists()


def test_api_agent_keeps_dual_mode_beside_its_own_evaluation_delay():
    import dhp_torch.api as api

    tiny = {k: int(v) if v.isdigit() else v for k, v in (o.split("=") for o in TINY)}
    tiny["trainer.progress"] = False
    agent = api.DHP("example2", delay=2, eval_delay=3, **tiny, **{"eval.dual_mode": {"radius": 0.5}})
    metrics, _ = agent.learn().evaluate()
    assert metrics["controller"] == "dual_mode" and metrics["controller_info"]["tau"] == 3


def test_dual_mode_of_a_model_ensemble_plays_its_nominal_model(compose_cfg, tmp_path):
    overrides = ["plant=example2", *FAST, "algo.uncertainty=ensemble", "eval.dual_mode={radius: 0.5}"]
    metrics = train.run(compose_cfg("train", overrides), out_dir=tmp_path)
    assert metrics["controller"] == "dual_mode" and metrics["controller_info"]["tau"] == 2
    assert np.isfinite(metrics["cost"])
