"""The analysis stage (dhp_torch/analysis/closed_loop.py): gains at the origin, the closed loop's spectral
radius."""

from __future__ import annotations

import json

import numpy as np
import numpy.polynomial.polynomial as P
import pytest
import torch

from dhp_torch import make_plant
from dhp_torch.analysis.closed_loop import closed_loop, linearize, spectral_radius
from dhp_torch.dynamics.state import CurrentState, WindowState
from dhp_torch.models.networks import ActionNet
from tests import apps
from tests.helpers import linear_net


def _radius_by_hand(A, Ad, B, Kx, Kd, tau) -> float:
    """max |λ| over the roots of det(λ^τ (λI − A − B K_x) − (Ad + B K_d)) = 0 (n = 2), the characteristic
    equation of x(k+1) = (A + B K_x) x(k) + (Ad + B K_d) x(k−τ), expanded as polynomials in λ."""
    M1, M0 = A + B @ Kx, Ad + B @ Kd

    def entry(i, j):  # λ^{τ+1} δ_ij − λ^τ M1_ij − M0_ij, coefficients lowest first
        c = np.zeros(tau + 2)
        c[tau + 1] += float(i == j)
        c[tau] -= M1[i, j]
        c[0] -= M0[i, j]
        return c

    det = P.polysub(P.polymul(entry(0, 0), entry(1, 1)), P.polymul(entry(0, 1), entry(1, 0)))
    return float(np.abs(P.polyroots(det)).max())


@pytest.mark.parametrize("tau", [1, 2, 3])
def test_spectral_radius_against_the_characteristic_equation(tau):
    """Example 1's nominal A, Ad (≠ 0), B; gains on x(k) and x(k−τ) read off an action network."""
    plant = make_plant("example1")
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    K = torch.tensor([[0.2, -0.7, -0.1, -0.25]], dtype=torch.float64)
    gains = linearize(linear_net(ActionNet, K, eps=1e-6), CurrentState(2), 2)
    np.testing.assert_allclose(gains[0], K.numpy(), rtol=1e-6, atol=1e-9)
    Kx, Kd = gains[0][:, :2], gains[0][:, 2:]
    got = spectral_radius(closed_loop(A, Ad, B, gains[0], tau, window=False))
    assert got == pytest.approx(_radius_by_hand(A, Ad, B, Kx, Kd, tau), rel=1e-9)


def test_window_gains_act_on_their_lags():
    """The window view's gains K_j act on x(k−j): [K_0, 0, K_2] at τ = 2 is the paper's [K_x, K_d]."""
    plant = make_plant("example1")
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    Kx, Kd = np.array([[0.2, -0.7]]), np.array([[-0.1, -0.25]])
    K = torch.tensor(np.hstack((Kx, np.zeros((1, 2)), Kd)), dtype=torch.float64)
    gains = linearize(linear_net(ActionNet, K, eps=1e-6), WindowState(n=2, b=2), 2)
    np.testing.assert_allclose(gains[0], K.numpy(), rtol=1e-6, atol=1e-9)
    got = spectral_radius(closed_loop(A, Ad, B, gains[0], 2, window=True))
    assert got == pytest.approx(_radius_by_hand(A, Ad, B, Kx, Kd, 2), rel=1e-9)


SMALL = dict(histories=1, F_values=2, F_sequences=1, schedules=1, restarts=1, iterations=30)


def test_analysis_of_a_trained_run(tiny_agent, tmp_path):
    """A tiny DHP run on Example 1 at τ = 2 (the session's, saved here): analysis.json's keys, the
    spectral radius from its own gains, the gap as J/J* − 1 of the evaluation and the bound, the
    comparators on the same draws."""
    from dhp_torch import load
    from dhp_torch.analysis.bound import clairvoyant_bound

    agent = tiny_agent
    agent.save(tmp_path)
    record = load(tmp_path).analyze(out_dir=tmp_path, **SMALL)
    on_disk = json.loads((tmp_path / "analysis.json").read_text())
    assert {"bound", "gap", "spectral_radius", "robustness", "linearization"} <= set(on_disk)
    assert (tmp_path / "analysis.png").is_file() and "Spectral radius" in (
        tmp_path / "analysis.md"
    ).read_text()
    plant = agent.plant
    A, Ad, B = (M.numpy() for M in plant.nominal_linear())
    K = np.array(record["linearization"]["gains"][0])
    hand = _radius_by_hand(A, Ad, B, K[:, :2], K[:, 2:], 2)
    assert record["spectral_radius"]["nominal"]["2"][0] == pytest.approx(hand, rel=1e-9)
    J = agent.evaluate()[0]["cost"]
    J_star = clairvoyant_bound(plant, agent.delay, restarts=1, iterations=30).J
    assert record["bound"]["J_phi"] == pytest.approx(J_star, rel=1e-9)
    assert record["gap"]["phi"][0] == pytest.approx(J / J_star - 1, rel=1e-9)
    assert record["gap"]["lqr_phi"] > 0  # no feedback law beats the clairvoyant bound
    rob = record["robustness"]
    assert set(rob) == {"constant_F", "random_F", "constant_delay", "random_delay", "histories"}
    assert {"learned", "lqr"} <= set(rob["constant_delay"]["summary"])
    assert [c["case"] for c in rob["constant_delay"]["cases"]] == ["tau=0", "tau=1", "tau=2"]


def test_a_bound_the_optimiser_stopped_above_is_the_least_J_found(tiny_agent, tmp_path, monkeypatch):
    """fresh_230's case in the analysis: where the optimiser's J* lies above a controller's J from a
    history (its starts diverged), that history's J* is the least J found and the record says which."""
    import dataclasses

    from dhp_torch import load
    from dhp_torch.analysis import stage

    found = stage.clairvoyant_bounds

    def too_high(*args, **kwargs):  # an optimiser that stops 10× above what it found
        return [dataclasses.replace(b, J=10 * b.J) for b in found(*args, **kwargs)]

    monkeypatch.setattr(stage, "clairvoyant_bounds", too_high)
    tiny_agent.save(tmp_path)
    record = load(tmp_path).analyze(out_dir=tmp_path, **SMALL)
    J, lqr = tiny_agent.evaluate()[0]["cost"], record["gap"]["lqr_phi"]
    assert 0 in record["bound"]["undercut"] and record["bound"]["J_phi"] <= J
    assert min(record["gap"]["phi"][0], lqr) == pytest.approx(0.0, abs=1e-12)  # the least found: gap 0
    assert all(g >= 0 for g in (record["gap"]["phi"][0], lqr))
    assert "the least J found" in (tmp_path / "analysis.md").read_text()


def test_the_least_J_found_reads_every_member_and_the_lqr_from_each_history():
    from dhp_torch.analysis.stage import least_found

    row = lambda J: {"cost": J}  # noqa: E731
    learned = [row(5.0), row(1.0), row(None), row(3.0)]  # 2 members × 2 histories, member-major
    bounds, undercut = least_found([2.0, 2.5], learned, [row(4.0), row(2.0)], E=2, H1=2)
    assert bounds == [2.0, 1.0] and undercut == [1]  # φ: the optimiser's; history 1: member 0's
    bounds, undercut = least_found([2.0, 2.5], learned[:2], [row(1.5), row(float("inf"))], E=1, H1=2)
    assert bounds == [1.5, 1.0] and undercut == [0, 1]  # φ: the LQR's


def test_analyze_app_refuses_a_folder_without_a_run(tmp_path):
    import sys

    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.analyze", f"run={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0
    assert "run" in proc.stderr and "holds no trained run" in proc.stderr
