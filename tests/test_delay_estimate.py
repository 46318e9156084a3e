"""delay=estimate: the τ whose model network validates best, on data made at a known τ."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from dhp_torch.config import ConfigError
from dhp_torch.data import record_plant
from dhp_torch.dynamics.builders import config_file, make_delay, make_plant
from dhp_torch.dynamics.delays import EstimatedDelay
from dhp_torch.models.delay_estimate import MIN_GAIN, choose, estimate_delay, prepare_recorded
from dhp_torch.models.identification import IdentificationSettings
from dhp_torch.plants import DataPlant

NET = OmegaConf.create(config_file("model", "default").net)
FAST = IdentificationSettings(samples=1000, iterations=15, gn_samples=600)


def _recording(tau: int, **plant):
    """120 episodes of 14 steps from x0 in ±0.5, u in ±2: the nonlinear Example 2 stays in range (from
    ±1.5 a quarter of its open-loop episodes leave ±3, and a few large states rule a least-squares fit)."""
    plant = make_plant("example2", **plant)
    return record_plant(plant, make_delay(tau), episodes=120, steps=14, seed=tau, box_x=0.5)


@pytest.mark.parametrize("tau", [2, 3])
@pytest.mark.parametrize("f", ["example2", "zero"])
def test_the_delay_of_example2_data_is_found(tau, f):
    """Ad ≠ 0, F = sin k, with and without the nonlinearity f(x(k−τ)): the true τ, and only it, fits."""
    est = estimate_delay(_recording(tau, f=f), 4, NET, FAST, seed=0)
    assert est.tau == tau and est.identifiable
    assert len(est.scores) == 5 and est.samples == 120 * (14 - 4)
    others = [s for t, s in enumerate(est.scores) if t != tau]
    assert min(others) > 1.1 * est.scores[tau]  # outside the default tolerance: a unique choice
    assert est.baseline > 1.1 * est.scores[tau] and est.gain > 10 * MIN_GAIN


def test_without_a_delayed_term_it_cannot_tell():
    """Ad = 0, Ed = 0, f = 0 and F = 0: x(k−τ) tells nothing about x(k+1) given x(k), u(k); every τ
    scores alike. (With F(k) = sin k it is not so: a past state reveals something of F, and so of k,
    which the model cannot see; τ ≥ 1 then scores better than τ = 0 even without a delayed term.)"""
    rec = _recording(2, f="zero", Ad=[[0.0] * 3] * 3, uncertainty={"kind": "zero"})
    est = estimate_delay(rec, 3, NET, FAST, seed=0)
    assert not est.identifiable
    assert est.gain < MIN_GAIN  # x(k−τ) explains (next to) nothing beyond the model that does not see it


def test_choose_is_the_smallest_within_the_tolerance():
    assert choose([0.5, 0.1, 0.105, 0.3], 0.1) == (1, False)
    assert choose([0.5, 0.1, 0.2, 0.3], 0.1) == (1, True)
    assert choose([0.1, 0.1], 0.0) == (0, False)


def test_estimate_needs_recorded_data():
    cfg = OmegaConf.create({"model": config_file("model", "default"), "delay": {"max": 3}})
    with pytest.raises(ConfigError, match=r"'delay': estimate needs recorded data"):
        prepare_recorded(cfg, make_plant("example2"), EstimatedDelay(3), seed=0)


def test_the_choice_is_recorded_and_fixes_the_schedule():
    rec = _recording(3)
    plant = DataPlant(rec)
    cfg = OmegaConf.create(
        {"model": {**config_file("model", "default"), "iterations": 15}, "delay": {"max": 4, "tau": None}}
    )
    delay = make_delay({"_target_": "dhp_torch.dynamics.delays.EstimatedDelay", "max": 4}, plant)
    model_extra, metrics = prepare_recorded(cfg, plant, delay, seed=0)
    assert delay(0) == delay(57) == 3 and delay.bound == 3 and cfg.delay.tau == 3
    assert metrics["delay_estimate"] == 3 and metrics["delay_identifiable"] is True
    assert len(model_extra["delay_scores"]) == 5 and metrics["evaluated_on"] == "model"
    assert metrics["data"]["transitions"] == 120 * (14 - 3) and metrics["data"]["dropped"] == 120 * 3
    assert cfg.plant.data is None  # the run folder records the plant without its file
    again = EstimatedDelay(**{k: v for k, v in delay.config.items() if k not in ("_target_", "unit")})
    assert again.tau == 3  # a run folder's record does not estimate again


def test_the_warning_gives_the_test_that_failed_with_its_numbers():
    """The issue's case: τ = 2 fits 250× better than the model without x(k−τ), and the estimate is still
    refused because that difference is a tiny share of the targets' mean square: the warning says so,
    not "no τ fits better" (issue 37)."""
    from dhp_torch.models.delay_estimate import MIN_GAIN, reason

    scores, baseline = [4.8e-3, 4.7e-3, 1.9e-5, 4.6e-3], 4.9e-3
    small = reason(2, scores, baseline, scale=10.0, tolerance=0.1, unique=True, better=True)
    assert "τ = 2 fits 258× better" in small and "1.900e-05 against 4.900e-03" in small
    assert f"below the {100 * MIN_GAIN:g} %" in small and "no τ fits better" not in small
    worse = reason(1, [5.0e-3, 4.8e-3], 4.9e-3, scale=1.0, tolerance=0.1, unique=True, better=False)
    assert worse.startswith("no τ fits better than the model without x(k−τ) by 10 %") and "4.800e-03" in worse
    tie = reason(1, [9e-3, 1.00e-3, 1.05e-3], 5e-2, scale=1.0, tolerance=0.1, unique=False, better=True)
    assert tie.startswith("τ = 1, 2 fit within 10 % of the best")
