"""The spread of x(k+1) the data show, and the mode a run plans with from it (``algo.uncertainty: null``)."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest
import torch

from dhp_torch import DHP, load
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.spread import SPREAD_THRESHOLD, degree_for, relative_spread, sized_uncertainty
from dhp_torch.models.ensemble import ModelEnsemble
from tests import apps
from tests.test_security import TINY

SIZED = {k: v for k, v in TINY.items() if k != "uncertainty"}  # the budget, the mode left to the data


def _box(N: int, n: int, half: float, g: torch.Generator) -> torch.Tensor:
    return (2 * torch.rand(N, n, generator=g, dtype=torch.float64) - 1) * half


def test_a_smooth_nonlinearity_is_explained_and_does_not_count_as_spread():
    """x(k+1) = x − 0.5 x³ + 0.2 x(k−τ) + u, no uncertainty: the cubic fit leaves nothing (a linear fit
    would leave 6 % of x(k+1) unexplained)."""
    g = torch.Generator().manual_seed(0)
    x, x_del, u = _box(2000, 1, 1.5, g), _box(2000, 1, 1.5, g), _box(2000, 1, 2.0, g)
    x_next = x - 0.5 * x**3 + 0.2 * x_del + u
    assert degree_for(3, 1500) == 3
    assert relative_spread(x, x_del, u, x_next) < 1e-9


def test_the_spread_of_an_input_gain_1_plus_f_is_its_share_of_x_next():
    """x(k+1) = 0.9 x + 0.1 x(k−τ) + (1 + f) u with f i.i.d. uniform in [−1, 1]: what no function of the
    inputs explains is f u, so ρ² = E[f²u²] / E[x(k+1)²] = (U²/9) / (0.82 X²/3 + U²/3 + U²/9)."""
    g = torch.Generator().manual_seed(1)
    N, X, U = 20_000, 1.5, 2.0
    x, x_del, u = _box(N, 1, X, g), _box(N, 1, X, g), _box(N, 1, U, g)
    f = 2 * torch.rand(N, 1, generator=g, dtype=torch.float64) - 1
    x_next = 0.9 * x + 0.1 * x_del + (1 + f) * u
    held_back = slice(15_000, None)  # the share ρ is measured on
    unexplained = math.sqrt(float(((f * u)[held_back] ** 2).sum() / (x_next[held_back] ** 2).sum()))
    expected = math.sqrt((U**2 / 9) / (0.82 * X**2 / 3 + U**2 / 3 + U**2 / 9))
    assert relative_spread(x, x_del, u, x_next) == pytest.approx(unexplained, rel=0.01)
    assert relative_spread(x, x_del, u, x_next) == pytest.approx(expected, rel=0.05)


def test_the_rule_plans_with_the_spread_only_above_the_threshold_and_only_when_sizing():
    assert sized_uncertainty(SPREAD_THRESHOLD + 0.01, True)["mode"] == "ensemble"
    assert sized_uncertainty(SPREAD_THRESHOLD - 0.01, True)["mode"] == "none"
    assert sized_uncertainty(0.9, False)["mode"] == "none"  # sizing=paper: the paper's certainty equivalence
    assert (
        sized_uncertainty(math.nan, True)["mode"] == "none"
        and sized_uncertainty(None, True)["mode"] == "none"
    )
    assert sized_uncertainty(0.5, True) == {"mode": "ensemble", "spread": 0.5, "threshold": SPREAD_THRESHOLD}


@pytest.mark.parametrize(
    "plant, settings, mode",
    [
        ("example1", {}, "ensemble"),  # input gain 1 + cos k: ρ 0.41
        ("example2", {}, "none"),  # ρ 0.07
        ("example1", {"sizing": "paper"}, "none"),
        ("example1", {"state": "window", "phase": 3}, "none"),  # a phase-aware run cannot plan with it
    ],
)
def test_a_run_without_a_mode_sizes_it_from_its_plants_samples(plant, settings, mode):
    agent = DHP(plant, 2, seed=0, **SIZED, **settings)
    assert agent.algorithm.planning.mode == mode and agent.cfg.algo.uncertainty == mode
    record = agent.run_settings.data_metrics["uncertainty_sized"]
    assert record["mode"] == mode and record["threshold"] == SPREAD_THRESHOLD
    assert (record["spread"] > SPREAD_THRESHOLD) == (plant == "example1")
    assert ("why" in record) == ("phase" in settings)  # the phase-aware run says why it plans with none
    assert isinstance(agent.model, ModelEnsemble) == (mode == "ensemble")


def test_a_plan_with_the_spread_reads_the_clock_where_every_sample_shows_a_period(caplog):
    """Example 1's F(k) = cos k: the frequency fit of the sizing samples finds ω = 1, and with 2 000
    identification samples each member's fit finds it too: the run reads the clock (algo.phase=2,
    certainty equivalence, β = 1) and one line says so. With 100 samples a member's fit finds no period:
    the run keeps the spread and says why. Input gain 1 + F(k) with i.i.d. F (a spread as large): no
    period, the spread. A run planned with certainty equivalence (Example 2), one that gives
    algo.phase=0, and recorded data, whose transitions have no step k, do not look."""
    import logging

    from dhp_torch import linear_plant, make_plant

    with caplog.at_level(logging.INFO, logger="dhp_torch.pipeline.settings"):
        agent = DHP("example1", 2, seed=0, **{**SIZED, "samples": 2000})
    record = agent.run_settings.data_metrics["uncertainty_sized"]
    assert record["mode"] == "none" and record["phase"] == 2 and record["spread_mode"] == "ensemble"
    assert (
        agent.algorithm.view.phase == 2 and agent.cfg.algo.phase == 2 and agent.cfg.algo.uncertainty == "none"
    )
    assert agent.algorithm.planning.mode == "none" and agent.run_settings.trainer.relaxation == 1.0
    assert record["period"]["identifiable"] and record["period"]["omega"] == pytest.approx(1.0, abs=1e-6)
    lines = [r.getMessage() for r in caplog.records if "has a period" in r.getMessage()]
    assert len(lines) == 1 and "reads the clock of k (algo.phase=2" in lines[0]
    few = DHP("example1", 2, seed=0, **SIZED)  # 100 samples: a member's fit finds a spurious peak
    record = few.run_settings.data_metrics["uncertainty_sized"]
    assert (
        record["mode"] == "ensemble"
        and record["period"]["identifiable"]
        and "no period" in record["phase_why"]
    )
    assert few.algorithm.view.phase == 0 and few.run_settings.trainer.relaxation == 0.5
    told = DHP("example1", 2, seed=0, **{**SIZED, "samples": 2000, "algo.phase": 0})
    record = told.run_settings.data_metrics["uncertainty_sized"]
    assert record["mode"] == "ensemble" and "period" not in record and told.algorithm.view.phase == 0
    caplog.clear()
    gain = linear_plant(
        A=[[0.9]],
        Ad=[[0.1]],
        B=[[1.0]],
        H=[[1.0]],
        E2=[[1.0]],
        uncertainty={"kind": "random"},
        x0=[1.0],
        name="g",
    )
    with caplog.at_level(logging.INFO, logger="dhp_torch.pipeline.settings"):
        record = DHP(gain, 2, seed=0, **SIZED).run_settings.data_metrics["uncertainty_sized"]
    assert record["mode"] == "ensemble" and not record["period"]["identifiable"]
    assert not any("has a period" in r.getMessage() for r in caplog.records)
    assert "period" not in DHP("example2", 2, seed=0, **SIZED).run_settings.data_metrics["uncertainty_sized"]
    # a recording of Example 1 plans with the spread too, but its transitions carry no step k
    from dhp_torch.data import record_plant
    from dhp_torch.dynamics.delays import ConstantDelay
    from dhp_torch.plants import DataPlant

    data = DataPlant(record_plant(make_plant("example1"), ConstantDelay(2), 200, 20, seed=0), x0=[1.0, -1.0])
    record = DHP(data, 2, seed=0, **SIZED).run_settings.data_metrics["uncertainty_sized"]
    assert record["mode"] == "ensemble" and "period" not in record


def test_a_controller_that_reads_the_clock_needs_the_step_k(tmp_path):
    """The sized clock's controller depends on the plant's step k: predict without k is refused in one
    line naming k, and u(k) changes with k at the same state; a loaded run is the same controller. The
    spread's controller ignores k."""
    agent = DHP("example1", 2, seed=0, **{**SIZED, "samples": 2000}).learn()  # in the window view
    x = np.array([[0.5, -0.3], [1.0, 0.2]])
    z = np.stack([x, 0.8 * x, 0.6 * x], axis=1)  # z(k) = [x(k), x(k−1), x(k−2)] of each state
    with pytest.raises(ConfigError) as info:
        agent.predict(z, unverified=True)
    assert info.value.key == "k" and "algo.phase=2" in str(info.value)
    u0, u3 = agent.predict(z, k=0, unverified=True), agent.predict(z, k=3, unverified=True)
    assert np.abs(u0 - u3).max() > 1e-3
    with pytest.raises(ConfigError) as info:  # its loop varies with k: no time-invariant linearisation
        agent.linearize()
    assert info.value.key == "algo.phase"
    again = load(agent.save(tmp_path / "run"))
    np.testing.assert_array_equal(again.predict(z, k=3, unverified=True), u3)
    blind = DHP("example1", 2, seed=0, **SIZED).learn()  # the spread (its members' samples: no period)
    assert blind.predict(x, x, unverified=True) == pytest.approx(
        blind.predict(x, x, k=3, unverified=True), abs=0
    )


def test_a_mode_the_user_gives_is_used_as_given():
    agent = DHP("example1", 2, seed=0, **SIZED, uncertainty="none")
    assert (
        agent.algorithm.planning.mode == "none" and "uncertainty_sized" not in agent.run_settings.data_metrics
    )


def test_a_sized_run_records_the_mode_it_ran_and_loads_as_it_ran(tmp_path):
    """run_config.json holds the sized mode (a load, a resume and the cache read it, not the rule
    again), metrics.json what it was sized from, and the summary names it."""
    agent = DHP("example1", 2, seed=0, models=2, **SIZED).learn()
    out = agent.save(tmp_path / "run")
    recorded = json.loads((out / "run_config.json").read_text())
    assert recorded["algo"]["uncertainty"] == "ensemble" and recorded["trainer"]["relaxation"] == 0.5
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["uncertainty_sized"]["mode"] == "ensemble" and metrics["uncertainty_sized"]["spread"] > 0.3
    again = load(out)
    assert isinstance(again.model, ModelEnsemble)
    x = [[1.0, -1.0]]
    assert again.predict(x, x, unverified=True) == pytest.approx(agent.predict(x, x, unverified=True), abs=0)
    app = [sys.executable, "-m", "dhp_torch.evaluate", f"run={out}", f"hydra.run.dir={tmp_path / 'ev'}"]
    proc = apps.run([*app, "unverified=true"], capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("example1 | dhp, ensemble | train tau=2"), proc.stdout


def test_a_sized_mode_is_named_where_only_its_metrics_say_it(tmp_path):
    """A summary of metrics and the report name the mode a run sized (``algo.uncertainty: null`` in the
    composed config Hydra keeps), from metrics.json; a run of the paper's mode stays plain."""
    from dhp_torch.core.labels import run_label
    from dhp_torch.report import load_job
    from tests.test_report import write_job

    sized = {"mode": "ensemble", "spread": 0.41, "threshold": SPREAD_THRESHOLD}
    assert run_label({"controller": "dhp", "uncertainty_sized": sized}) == "dhp, ensemble"
    assert run_label({"controller": "dhp", "uncertainty_sized": {**sized, "mode": "none"}}) == "dhp"
    assert run_label({"controller": "dhp", "uncertainty_sized": sized}, "none") == "dhp"  # given wins
    trained = {"critic": {"hidden": 8}, "uncertainty": None}
    job = write_job(tmp_path, "dhp", "tau=2", 0, 5, algo=trained, uncertainty_sized=sized)
    assert load_job(job).uncertainty == "ensemble"
    plain = write_job(tmp_path / "plain", "dhp", "tau=2", 0, 5, algo={**trained, "uncertainty": "none"})
    assert load_job(plain).uncertainty == "none"


# The relaxed iteration a sized spread runs with (trainer.relaxation) ------------------------------
def test_the_relaxed_target_is_beta_times_the_target_plus_the_rest_of_the_previous_critic():
    """β = 0.25 (not 0.5, so that β and 1 − β cannot be swapped unseen): β·T + (1 − β)·λ̂_i on the
    batch's states; β = 1 and V_0 = 0 (no λ̂_i) leave the target itself."""
    from dhp_torch.algorithms import dhp
    from dhp_torch.dynamics.delays import ConstantDelay
    from dhp_torch.models.networks import CriticNet
    from dhp_torch.training.fit_step import FitStep
    from dhp_torch.training.trainer import TrainerSettings
    from tests.helpers import box_batch, known_answer_plant

    plant, delay = known_answer_plant(), ConstantDelay(2)
    algo = dhp.DHP(plant, delay, state="window")
    torch.manual_seed(0)
    critic = CriticNet(algo.view.critic_in, algo.critic_dim, hidden=4).requires_grad_(False)
    batch = box_batch(plant, delay, algo.window_len, count=32, seed=1)
    previous = critic(algo.view.critic_input(batch.window))
    target = torch.randn(previous.shape, generator=torch.Generator().manual_seed(2), dtype=previous.dtype)
    assert previous.abs().min() > 0  # the previous critic is seen in every entry
    step = FitStep(algo, plant.box_x, TrainerSettings(relaxation=0.25), book=None)
    assert torch.equal(step.relaxed(target, critic, batch), 0.25 * target + 0.75 * previous)
    assert step.relaxed(target, None, batch) is target
    plain = FitStep(algo, plant.box_x, TrainerSettings(relaxation=1.0), book=None)
    assert plain.relaxed(target, critic, batch) is target


@pytest.mark.parametrize(
    "settings, beta",
    [
        ({}, 0.5),
        ({"uncertainty": "none"}, 1.0),
        ({"uncertainty": "ensemble"}, 1.0),
        ({"sizing": "paper"}, 1.0),
    ],
)
def test_only_a_mode_sized_to_the_spread_relaxes_and_the_run_records_its_beta(settings, beta):
    """Example 1 (ρ 0.41; with 100 samples its members' fits find no period, so the spread is kept): the
    sized spread relaxes with β = 0.5; a mode the user gives, and the paper's
    algorithm, run eq. (26) as printed (β = 1). The run's config holds a β ≠ 1 it ran (a null resolves
    to β = 1 again wherever the mode is recorded)."""
    agent = DHP("example1", 2, seed=0, **SIZED, **settings)
    assert agent.run_settings.trainer.relaxation == beta
    assert agent.cfg.trainer.get("relaxation") == (beta if beta != 1 else None)
    given = DHP("example1", 2, seed=0, **SIZED, **settings, relaxation=0.8)
    assert given.run_settings.trainer.relaxation == 0.8 and given.cfg.trainer.relaxation == 0.8


@pytest.mark.parametrize("beta", [0, -0.5, 1.5, "half", float("nan")])
def test_a_relaxation_outside_0_1_is_refused_naming_the_key(beta):
    from dhp_torch.config import ConfigError

    with pytest.raises(ConfigError, match=r"trainer\.relaxation") as info:
        DHP("example1", 2, seed=0, **SIZED, relaxation=beta)
    assert info.value.key == "trainer.relaxation"
