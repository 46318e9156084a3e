"""The speed work's invariants: batched code paths give exactly the numbers of the loops they replace."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dhp_torch import make_plant, train
from dhp_torch.algorithms.base import PolicyFunction
from dhp_torch.analysis.bound import clairvoyant_bound, clairvoyant_bounds
from dhp_torch.core.metrics import cost, costs, settled, settling_time
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.training.members import MemberBook
from dhp_torch.training.verify import Verifier, VerifySettings
from tests.test_train import FAST


def test_batched_costs_and_settling_equal_the_per_trajectory_metrics():
    """costs() and settled() of a batch give, bit for bit, what cost() and settling_time() give per row
    (the verification judges every rollout with them), diverged (NaN) rows included."""
    rng = np.random.default_rng(0)
    B, N, n, m = 12, 40, 3, 2
    decay = np.exp(-rng.uniform(0.0, 0.3, (B, 1, 1)) * np.arange(N + 1)[None, :, None])
    x = rng.normal(size=(B, N + 1, n)) * decay
    x[3, 20:] = np.nan
    u, x_del = rng.normal(size=(B, N, m)), rng.normal(size=(B, N, n))
    Q = rng.normal(size=(n, n))
    Q, R = Q @ Q.T, np.diag([0.5, 2.0])
    J, ok = costs(x, u, x_del, Q, R, 0.1), settled(x)
    for b in range(B):
        expected = cost(x[b], u[b], x_del[b], Q, R, 0.1)
        assert J[b] == expected or (np.isnan(J[b]) and np.isnan(expected))
        assert ok[b] == (settling_time(x[b]) is not None)
    assert ok.any() and not ok.all()


def test_a_member_is_judged_alone_exactly_as_in_the_whole_batch():
    """check(members=[1]) gives member 1 the very result of check() and the others None."""
    plant = make_plant("example2", uncertainty={"kind": "zero"})
    gain = torch.tensor([[-0.04, -0.23, -0.38]], dtype=torch.float64)
    policy = PolicyFunction(lambda k, x, x_del: x @ gain.T, 1)
    verifier = Verifier(plant, ConstantDelay(2), 0, [3, 7, 11], VerifySettings(histories=5))
    every = verifier.check(policy)
    alone = verifier.check(policy, members=[1])
    assert alone[0] is None and alone[2] is None
    assert alone[1] == every[1] and every[1] != every[0]


@pytest.fixture
def stop_member_0_at_iteration_1(monkeypatch):
    """Member 0 of an ensemble is reported diverged at iteration 1; the spy records whom each
    verification judges."""
    judged: list = []
    real_diverged, real_check = MemberBook.diverged, Verifier.check

    def diverged(self, row, j):
        return "stopped by the test" if j == 0 and row.i == 1 else real_diverged(self, row, j)

    def check(self, controller, members=None):
        judged.append(members)
        return real_check(self, controller, members)

    monkeypatch.setattr(MemberBook, "diverged", diverged)
    monkeypatch.setattr(Verifier, "check", check)
    return judged


def test_only_the_running_members_are_verified(compose_cfg, tmp_path, stop_member_0_at_iteration_1):
    """After member 0 stops, the verification judges member 1 alone (its rows are checked, member 0's
    are not written)."""
    over = [*FAST, "ensemble=2", "trainer.i_max=4", "trainer.eps=0", "logger.enabled=false"]
    train.run(compose_cfg("train", over), out_dir=tmp_path)
    assert stop_member_0_at_iteration_1 == [None, [1], [1]]  # iterations 1, 2, 3 (none at i = 0)
    members = json.loads((tmp_path / "training.json").read_text())["members"]
    assert members[0]["status"] == "diverged" and members[0]["iterations"] == 2
    assert all(row["verified"] is not None for row in members[1]["history"][1:])


def test_the_bounds_in_lockstep_equal_separate_bounds():
    """clairvoyant_bounds runs every history's L-BFGS as alone: the same iterations and J* as separate
    clairvoyant_bound calls, up to the order of the floating-point operations in the batched rollout
    (measured: 1e-15 relative; Example 1 at the analysis's defaults: 1e-16 in 2 of its 9 J*)."""
    plant, delay = make_plant("example1"), ConstantDelay(2)
    phis = torch.tensor([[1.0, -1.0], [0.5, 0.2], [40.0, -40.0]], dtype=torch.float64)
    phis = phis.unsqueeze(1).expand(3, 3, 2)
    together = clairvoyant_bounds(plant, delay, phis, horizon=20, restarts=3, iterations=15)
    for h, found in enumerate(together):
        alone = clairvoyant_bound(plant, delay, phi=phis[h], horizon=20, restarts=3, iterations=15)
        assert found.iterations == alone.iterations > 1
        assert found.J == pytest.approx(alone.J, rel=1e-13, abs=0)
        # J is flat at the optimum: u is determined to about √ε of J there (measured 2e-8)
        torch.testing.assert_close(found.u, alone.u, rtol=0, atol=1e-6)


def test_the_bounds_batched_with_and_without_the_lqr_gain_equal_separate_bounds():
    """The batched starts and final evaluations of clairvoyant_bounds keep each history's own
    parametrisation and best start. On an unstable plant whose input gain 0.2 + 2 cos k changes sign,
    the nominal LQR's loop diverges from the first history (its inputs are optimised without the gain,
    from u = 0) and not from the other two (with the gain, from the LQR's inputs); each history gets
    the bound it gets alone. Example 2 from 3·x0: every start diverges (J* = inf) beside ones that do
    not."""
    from dhp_torch import linear_plant

    scalar = linear_plant(
        A=[[1.2]],
        Ad=[[0.2]],
        B=[[0.2]],
        H=[[1.0]],
        E2=[[2.0]],
        uncertainty={"kind": "cos"},
        x0=[1.0],
        horizon=12,
    )
    x0 = torch.tensor([[1.0, -1.0, 1.0], [2.2, -2.2, 2.2], [3.0, -3.0, 3.0]], dtype=torch.float64)
    cases = [
        (
            scalar,
            ConstantDelay(1),
            torch.tensor([[1.0, 1.0], [1.0, -5.0], [0.01, 1.0]], dtype=torch.float64)[..., None],
        ),
        (make_plant("example2", horizon=45), ConstantDelay(2), x0.unsqueeze(1).expand(3, 3, 3)),
    ]
    found = []
    for plant, delay, phis in cases:
        together = clairvoyant_bounds(plant, delay, phis, restarts=3, iterations=15)
        for h, bound in enumerate(together):
            alone = clairvoyant_bound(plant, delay, phi=phis[h], restarts=3, iterations=15)
            assert bound.iterations == alone.iterations
            assert bound.costs == pytest.approx(alone.costs, rel=1e-12, abs=0)
            assert bound.J == pytest.approx(alone.J, rel=1e-12, abs=0)
            assert bound.converged == alone.converged
            torch.testing.assert_close(bound.u, alone.u, rtol=0, atol=1e-6)
        found.append(together)
    (diverging, *gained), (_, _, hopeless) = found
    # what the case claims: the LQR's start diverges from the first history only
    assert diverging.costs[0] == np.inf and all(np.isfinite(b.costs[0]) for b in gained)
    assert np.isfinite(diverging.J) and hopeless.J == np.inf and hopeless.iterations == 0
    # and it is optimised in u itself, from u = 0: below the cost of u = 0 (the LQR's gain would start
    # it from the diverging loop)
    zero = simulate(scalar, lambda k, x, x_del: 0.0, ConstantDelay(1), phi=cases[0][2][:1]).cost(scalar)
    assert diverging.J < 0.1 * zero


@pytest.fixture(scope="module")
def tiny_agent():
    from dhp_torch import DHP
    from tests.test_security import TINY as TINY_API

    torch.set_num_threads(1)
    return DHP("example2", 2, seed=0, **TINY_API).learn()


def test_onnx_is_traced_and_falls_back_to_dynamo(tiny_agent, tmp_path, monkeypatch):
    """An ONNX export traces (the dynamo exporter re-runs torch.export at every export: seconds each);
    where tracing fails, the dynamo exporter writes the file, and either file is checked against
    predict()."""
    from dhp_torch.exporting.policy import export_agent

    real, calls = torch.onnx.export, []

    def spy(*args, dynamo=True, **kwargs):
        calls.append(dynamo)
        return real(*args, dynamo=dynamo, **kwargs)

    monkeypatch.setattr(torch.onnx, "export", spy)
    traced = export_agent(tiny_agent, tmp_path / "traced.onnx", "onnx", unverified=True)
    assert calls == [False] and traced["max_abs_error"] <= 1e-5

    def no_tracing(*args, dynamo=True, **kwargs):
        calls.append(dynamo)
        if not dynamo:
            raise RuntimeError("tracing failed")
        return real(*args, dynamo=dynamo, **kwargs)

    monkeypatch.setattr(torch.onnx, "export", no_tracing)
    fallback = export_agent(tiny_agent, tmp_path / "dynamo.onnx", "onnx", unverified=True)
    assert calls == [False, False, True] and fallback["max_abs_error"] <= 1e-5


def test_a_failing_run_in_lockstep_stops_the_others_with_its_own_error():
    """One job's exception reaches the caller as itself; the jobs waiting on it do not hang."""
    from dhp_torch.analysis.lockstep import run_in_lockstep

    def batch(pending):
        return {k: (torch.tensor(float(k)), torch.zeros(1)) for k in pending}

    def fine(lockstep):
        for _ in range(3):
            lockstep.evaluate(0, None)
        return "done"

    def failing(lockstep):
        lockstep.evaluate(1, None)
        raise ZeroDivisionError("planted")

    assert run_in_lockstep([fine, lambda ls: ls.evaluate(1, None)[0].item()], batch) == ["done", 1.0]
    with pytest.raises(ZeroDivisionError, match="planted"):
        run_in_lockstep([fine, failing], batch)


def test_the_comparators_are_designed_once_per_design_delay(tiny_agent, monkeypatch):
    """Both comparators are designed for one constant delay (a constant schedule's τ, another
    schedule's bound b): the F cases and the histories' case under the training delay, each τ = 0 … b
    and the random schedules Rand[1, b] share the design of their delay, so b + 1 designs in all."""
    import dhp_torch.analysis.stage as stage
    from dhp_torch.analysis.closed_loop import AnalysisSettings

    real, designed = stage._comparators, []
    monkeypatch.setattr(stage, "_comparators", lambda p, d: designed.append(d.label()) or real(p, d))
    s = AnalysisSettings(histories=1, F_values=2, F_sequences=2, schedules=1)
    rob = stage.robustness(tiny_agent, s)
    assert len(rob["constant_F"]["cases"]) == 2 and len(rob["random_F"]["cases"]) == 2
    b = max(tiny_agent.delay.bound, 2)
    assert sorted(designed) == sorted({*designed}) and len(designed) == b + 1, designed  # τ = 0 … b, once
