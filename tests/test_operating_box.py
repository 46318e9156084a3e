"""The operating box sized from the plant's closed loop when the user gives none (issue 35)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.api import DHP, load
from dhp_torch.benchmarks.dynamics import bilinear_cubic
from dhp_torch.data import record_plant
from dhp_torch.dynamics import operating_box as ob
from dhp_torch.dynamics.builders import linear_plant
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.dynamics.simulate import Trajectory
from dhp_torch.pipeline.evaluate import box_use
from dhp_torch.pipeline.source import Source
from dhp_torch.plants import DataPlant
from tests.test_api import TINY

MATRICES = {
    "A": [[0.9, 0.3], [-0.2, 1.05]],
    "Ad": [[0.1, 0.0], [0.05, 0.2]],  # Ad ≠ 0: x(k−τ) matters
    "B": [[0.0], [1.0]],
    "x0": [1.0, -1.0],
    "gamma2": 0.1,  # γ² > 0
    "horizon": 60,
}


def _plant(**extra):
    return linear_plant(**MATRICES, name="sized", **extra)


def _peaks_of_the_true_lqr(plant, b: int) -> tuple[float, float]:
    """The closed loop of the plant's own augmented LQR from φ, by AugmentedLQR (not the module's code)."""
    lqr = AugmentedLQR(plant, tau=b)
    Phi_cl = lqr.Phi - lqr.Gamma @ lqr.K.numpy()
    z = plant.initial_history(b).numpy().reshape(-1)
    xs, us = [z[:2]], []
    for _ in range(plant.horizon):
        us.append(-lqr.K.numpy() @ z)
        z = Phi_cl @ z
        xs.append(z[:2])
    return float(np.abs(xs).max()), float(np.abs(us).max())


def test_the_box_is_sized_from_the_closed_loop_of_the_fitted_linear_model():
    """A linear plant (F = 0, f = 0) is fitted exactly by least squares: the sized box is the margins
    times the peaks of its own delay-augmented LQR from φ at τ = 2."""
    b = 2
    plant = Source.from_specs(_plant(), delay=b).plant
    peak_x, peak_u = _peaks_of_the_true_lqr(_plant(box={"x": 1.5, "u": 2.0}), b)
    assert plant.box_record["peak_x"] == pytest.approx(peak_x, rel=1e-6)
    assert plant.box_record["peak_u"] == pytest.approx(peak_u, rel=1e-6)
    assert plant.box_x.tolist() == pytest.approx([ob.MARGIN_X * peak_x] * 2, rel=1e-6)
    assert float(plant.box_u) == pytest.approx(max(2.0, ob.MARGIN_U * peak_u), rel=1e-6)


def test_the_fit_reads_the_delayed_state():
    """Zeros for x(k−τ) in the fit lose Ad: the peaks then differ from the true LQR's."""
    plant = _plant(box={"x": 1.5, "u": 2.0})
    g = torch.Generator().manual_seed(0)
    x, x_del, u, x_next = ob.sample_transitions(plant, 500, 10, g)
    A, Ad, _ = ob.linear_fit(x, x_del, u, x_next)
    assert np.allclose(Ad, MATRICES["Ad"], atol=1e-9) and np.allclose(A, MATRICES["A"], atol=1e-9)
    _, Ad0, _ = ob.linear_fit(x, torch.zeros_like(x_del), u, x_next)
    assert not np.allclose(Ad0, MATRICES["Ad"], atol=1e-3)


def test_a_users_box_is_kept_and_sizing_depends_only_on_the_plant_and_b():
    given = Source.from_specs(_plant(box={"x": 0.7, "u": 3.0}), delay=2).plant
    assert given.box_x.tolist() == [0.7, 0.7] and given.box_u.tolist() == [3.0] and given.box_record is None
    plant = _plant(f=bilinear_cubic)  # nonlinear: the least-squares fit depends on the box it samples
    torch.manual_seed(5)
    before = torch.rand(3)
    torch.manual_seed(5)
    sized = Source.from_specs(plant, delay=2).plant
    assert sized is plant  # the agent's plant is the user's object
    assert torch.equal(torch.rand(3), before)  # the global stream is left untouched
    box2 = plant.box_x.clone()
    Source.from_specs(plant, delay=4)
    assert plant.box_record["b"] == 4
    Source.from_specs(plant, delay=2)  # again from the initial box, not from the last sized one
    assert torch.equal(plant.box_x, box2)


def test_recorded_data_keep_the_transitions_near_the_box():
    plant = _plant(box={"x": 1.5, "u": 2.0})
    rec = record_plant(plant, ConstantDelay(2), 500, 20, seed=0)  # unstable plant: runs far out
    data = DataPlant(rec, x0=[1.0, -1.0], horizon=60)
    assert data.box_auto
    made = data.make_transitions(2)
    record = ob.size_recorded(data, 2)
    kept = data.transitions
    assert record["of"] == len(made) and record["kept"] == len(kept)
    assert len(kept) >= max(ob.NEAR_MIN, ob.NEAR_QUANTILE * len(made)) - 1
    assert float(kept.radius().max()) <= record["near"] < float(made.radius().max())
    assert not data.box_auto and data.box_x.tolist() == [record["x"]] * 2
    config = data.rebuild_config()
    assert config["near"] == record["near"] and config["box"]["x"] == [record["x"]] * 2
    again = DataPlant(rec, **{k: config[k] for k in ("x0", "horizon", "box", "near")})
    assert not again.box_auto and len(again.make_transitions(2)) == len(kept)


def test_a_closed_loop_outside_the_box_is_said_in_one_line(capsys):
    plant = _plant(box={"x": 0.5, "u": 2.0})
    x = torch.tensor([[[1.0, -1.0], [0.2, float("nan")]]])  # a diverged member's NaN is left out
    u = torch.tensor([[[1.0]]])
    traj = Trajectory(x, u, torch.zeros(1, 1, 2), np.zeros(1, dtype=int), torch.tensor([False]))
    assert box_use(plant, traj) == {"x": 2.0, "u": 0.5}
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "|x| reaches 2.00× box.x" in err[0] and "|u|" not in err[0]
    inside = Trajectory(x / 4, u, torch.zeros(1, 1, 2), np.zeros(1, dtype=int), torch.tensor([False]))
    assert box_use(plant, inside)["x"] == 0.5 and capsys.readouterr().err == ""
    assert "give plant.box to widen it" in err[0]


def test_a_capped_box_the_loop_leaves_is_said_with_the_reason_it_was_kept(capsys):
    """The box the run kept small on purpose is not met with "give plant.box to widen it" alone: the
    line says why it was kept (the residual's growth), as on fresh_40 (1.18× box.x)."""
    plant = _plant(box={"x": 0.5, "u": 2.0})
    plant.box_record = {"x": 0.5, "capped": True, "residual": 0.02, "grown_residual": 0.09}
    x = torch.tensor([[[1.0, -1.0]]])
    traj = Trajectory(
        x, torch.zeros(1, 1, 1), torch.zeros(1, 1, 2), np.zeros(1, dtype=int), torch.tensor([False])
    )
    box_use(plant, traj)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x was kept at ±0.5" in err[0] and "from 0.02 to 0.09" in err[0]
    plant.box_record = {**plant.box_record, "capped": False}
    box_use(plant, traj)
    assert "give plant.box to widen it" in capsys.readouterr().err


def test_a_saved_run_is_evaluated_in_the_box_it_was_trained_in(tmp_path):
    """load() rebuilds the plant without a box: it is sized again, to the same box (it depends only
    on the plant and b), so verification, export and evaluation see the training's box."""
    agent = DHP(_plant(f=bilinear_cubic), 2, seed=0, **TINY).learn()
    trained = agent.plant.box_x.clone(), agent.plant.box_u.clone()
    metrics, _ = agent.evaluate(unverified=True)
    assert metrics["operating_box"]["x"] == pytest.approx(float(trained[0][0]))
    again = load(agent.save(tmp_path / "run"))
    assert torch.equal(again.plant.box_x, trained[0]) and torch.equal(again.plant.box_u, trained[1])


def test_a_run_saved_before_the_package_took_its_layers_still_loads(tmp_path):
    """A run_config.json of the flat layout names dhp_torch.delays.* and dhp_torch.networks.*: load()
    renames them to their place today and gives the same controller (issue 36)."""
    agent = DHP(_plant(box={"x": 1.5, "u": 2.0}), 2, seed=0, **TINY).learn()
    run = agent.save(tmp_path / "run")
    path = run / "run_config.json"
    text = path.read_text()
    old = text.replace("dhp_torch.dynamics.delays.", "dhp_torch.delays.")
    old = old.replace("dhp_torch.models.networks.", "dhp_torch.networks.")
    assert old != text
    path.write_text(old)
    again = load(run)
    assert again.evaluate(unverified=True)[0]["cost"] == agent.evaluate(unverified=True)[0]["cost"]


NON_NORMAL = {  # the LQR's path from φ overshoots ‖x0‖∞ = 1 to 1.8: the box grows past ±1.5
    "A": [[0.6, 2.0], [0.0, 0.6]],
    "Ad": [[0.05, 0.0], [0.0, 0.05]],  # Ad ≠ 0
    "B": [[0.3], [1.0]],
    "x0": [0.2, 1.0],
    "gamma2": 0.1,  # γ² > 0
    "horizon": 60,
}


def test_the_box_grows_only_as_far_as_its_linear_model_holds(caplog):
    """The same overshooting plant: linear, its box grows to 1.25 × the path's peak; with a cubic
    −0.5 x1³ the linear model's residual grows more than 1.5× in that box, so x stays at the initial
    ±1.5, and the box's line says why. A grown box whose model holds records its residuals too."""
    from dhp_torch.benchmarks.fresh import Term

    linear = linear_plant(**NON_NORMAL, name="linear")
    ob.sized_plant(linear, 2)
    r = linear.box_record
    assert r["x"] == pytest.approx(ob.MARGIN_X * r["peak_x"]) and r["x"] > 2.2 and r["capped"] is False
    assert r["residual"] < 1e-9 and r["grown_residual"] < 1e-9
    cubic = linear_plant(**NON_NORMAL, f=Term("cubic", 0.5, 0, 0, 2), name="cubic")
    with caplog.at_level("INFO", logger="dhp_torch.dynamics.operating_box"):
        ob.sized_plant(cubic, 2)
    r = cubic.box_record
    assert r["capped"] is True and r["x"] == 1.5 and cubic.box_x.tolist() == [1.5, 1.5]
    assert r["grown_residual"] > ob.GROWTH_RESIDUAL * r["residual"] and r["peak_x"] > 1.8
    assert "x kept at the initial box" in caplog.text


def test_the_residual_is_the_linear_model_s_share_of_x_next_it_misses():
    """A model that is exact gives 0; one that predicts nothing gives 1."""
    g = torch.Generator().manual_seed(0)
    x, x_del, u = (torch.randn(50, 2, generator=g, dtype=torch.float64) for _ in range(3))
    A, Ad, B = np.array([[0.5, 0.1], [0.0, 0.9]]), np.eye(2) * 0.1, np.array([[1.0, 0.0], [0.0, 2.0]])
    x_next = x @ torch.tensor(A.T) + x_del @ torch.tensor(Ad.T) + u @ torch.tensor(B.T)
    assert ob.relative_residual((A, Ad, B), (x, x_del, u, x_next)) == pytest.approx(0.0, abs=1e-12)
    zero = np.zeros((2, 2))
    assert ob.relative_residual((zero, zero, zero), (x, x_del, u, x_next)) == pytest.approx(1.0)
    # below the floor a residual's growth does not cap the box: 1e-6 → 5e-3 (×5000) holds, 2e-2 does not
    box = ob.SizedBox(2.0, 2.0, 1.5, 2.0, 1.6, 0.5)
    noise = torch.randn(50, 2, generator=g, dtype=torch.float64)
    scale = float(x_next.pow(2).mean().sqrt() / noise.pow(2).mean().sqrt())

    def with_residual(share: float):
        return (x, x_del, u, x_next + share * scale * noise)

    inside = with_residual(1e-6)
    assert not ob.linear_holds(box, (A, Ad, B), inside, with_residual(5e-3)).capped
    capped = ob.linear_holds(box, (A, Ad, B), inside, with_residual(2e-2))
    assert capped.capped and capped.x == 1.5 and capped.grown_residual == pytest.approx(2e-2, rel=0.05)
