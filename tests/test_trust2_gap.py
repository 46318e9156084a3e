"""Both gaps (issue 38, item 5): J/J* − 1 and the gap on the part of J a controller can change,
(J − c)/(J* − c) − 1, with c the cost no controller changes, derived from the code's own cost."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR, ZeroController
from dhp_torch.core.metrics import controllable_gap, cost, fixed_cost, gap
from dhp_torch.dynamics.builders import make_plant
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.report import build_report
from tests.test_report import write_job


def _parts(traj, plant):
    x, u, x_del = (t[0].numpy() for t in (traj.x, traj.u, traj.x_del))
    Q, R = plant.Q.numpy(), plant.R.numpy()
    return x, u, x_del, Q, R


def test_c_of_a_constant_delay_from_a_constant_history_by_hand():
    """Example 1 (Q = I, γ² = 0.1, x0 = [1, −1]) at τ = 4: c = x0ᵀQx0 − γ²(τ + 1)‖x0‖² = 2 − 1 = 1."""
    plant = make_plant("example1")
    traj = simulate(plant, ZeroController(plant), ConstantDelay(4))
    x, _, x_del, Q, _ = _parts(traj, plant)
    assert fixed_cost(x, x_del, traj.tau, Q, plant.gamma2) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("delay", [ConstantDelay(2), RandomDelay(1, 5, seed=3)])
def test_c_is_what_no_controller_changes(delay):
    """Two controllers (u = 0 and the LQR) from the same φ under the same τ(k): the same c, and J − c is
    exactly the sum of the stage terms a controller reaches (x(k) for k ≥ 1, u(k), x(k−τ(k)) with
    k − τ(k) ≥ 1), term by term from eq. (2)."""
    plant = make_plant("example1")
    found = []
    for controller in (ZeroController(plant), AugmentedLQR(plant, ConstantDelay(2))):
        traj = simulate(plant, controller, delay)
        x, u, x_del, Q, R = _parts(traj, plant)
        c = fixed_cost(x, x_del, traj.tau, Q, plant.gamma2)
        J = cost(x, u, x_del, Q, R, plant.gamma2)
        later = np.arange(len(traj.tau)) - traj.tau >= 1
        reached = (
            np.einsum("ki,ij,kj->", x[1 : len(u)], Q, x[1 : len(u)])
            + np.einsum("ki,ij,kj->", u, R, u)
            - plant.gamma2 * (x_del[later] ** 2).sum()
        )
        assert J - c == pytest.approx(reached, rel=1e-12)
        found.append((c, J))
    assert found[0][0] == pytest.approx(found[1][0], rel=1e-12) and found[0][1] != found[1][1]


def test_both_gaps_by_hand():
    assert gap(3.0, 2.0) == pytest.approx(0.5) and gap(None, 2.0) is None and gap(3.0, 0.0) is None
    assert controllable_gap(3.0, 2.0, 1.0) == pytest.approx(1.0)  # (3 − 1)/(2 − 1) − 1
    assert controllable_gap(3.0, 2.0, -1.0) == pytest.approx(1 / 3)  # (3 + 1)/(2 + 1) − 1
    assert controllable_gap(3.0, 1.0, 1.0) is None  # J* − c = 0: no ratio
    assert controllable_gap(None, 2.0, 1.0) is None


def test_the_clairvoyant_run_records_c():
    from dhp_torch.analysis.clairvoyant import Clairvoyant

    plant = make_plant("example1")
    info = Clairvoyant(plant, ConstantDelay(4), restarts=1, iterations=5).info()
    assert info["fixed_cost"] == pytest.approx(1.0, rel=1e-12)


def test_the_report_gives_both_gaps_each_named(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "clairvoyant", "tau=2", 0, t_s=9, J=2.0, controller_info={"fixed_cost": 1.0})
    for seed, J in enumerate((3.0, 4.0, 5.0)):
        write_job(root, "dhp", "tau=2", seed, t_s=10, J=J)
    cells = build_report(root, figures=False)["cells"]
    c = cells["tau=2|dhp"]
    assert c["gap_values"] == pytest.approx([0.5, 1.0, 1.5])
    assert c["gap_c_values"] == pytest.approx([1.0, 2.0, 3.0])  # (J − 1)/(2 − 1) − 1
    assert c["fixed_cost"] == 1.0 and c["gap_c_median_all"] == pytest.approx(2.0)
    md = (root / "report" / "table.md").read_text()
    assert "controllable gap median" in md and "(J − c)/(J* − c) − 1" in md
    line = next(x for x in md.splitlines() if x.startswith("| tau=2 | dhp"))
    assert line.split(" | ")[-1] == "200 % |" and " 100 % |" in line  # the controllable and J/J* − 1
    assert json.loads(json.dumps(c))  # the record stays JSON


def test_analysis_gives_both_gaps(tmp_path):
    """A tiny trained run analysed: gap.controllable beside gap, from the same J and J*, with c."""
    from dhp_torch.api import DHP
    from tests.test_security import TINY

    agent = DHP("example1", 2, seed=0, **TINY).learn()
    record = agent.analyze(histories=1, F_values=2, F_sequences=1, schedules=1, restarts=1, iterations=5)
    g, b = record["gap"], record["bound"]
    c = g["fixed_cost"]["phi"]
    assert c == pytest.approx(2 - 0.1 * 3 * 2, rel=1e-12)  # x0ᵀQx0 − γ²(τ + 1)‖x0‖², τ = 2
    J = (g["phi"][0] + 1) * b["J_phi"]
    assert g["controllable"]["phi"][0] == pytest.approx((J - c) / (b["J_phi"] - c) - 1, rel=1e-9)
    assert torch.isfinite(torch.tensor(g["controllable"]["lqr_phi"]))
