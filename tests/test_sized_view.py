"""The view of a DHP run that gives no ``algo.state`` (``algo.state: null``): the delay window where the
run reads the clock of k under a constant delay it is evaluated at, the paper's view otherwise, with a
budget of WINDOW_I_MAX_FLOOR (120) iterations at least in the window."""

from __future__ import annotations

import logging

import pytest

from dhp_torch import DHP, make_plant
from dhp_torch.config.settings.trainer import TrainerSettings
from dhp_torch.dynamics.delays import ConstantDelay, ConstantDelays, RandomDelay, TimeVaryingDelay
from dhp_torch.dynamics.operating_box import I_MAX_FLOOR, WINDOW_I_MAX_FLOOR, iteration_budget
from dhp_torch.dynamics.state import BOTH_TAU, CurrentState, WindowState, sized_view, why_both
from dhp_torch.training.trainer import budgeted
from tests.test_security import TINY

SIZED = {k: v for k, v in TINY.items() if k not in ("uncertainty", "state")}  # mode and view: sized


def test_the_window_where_the_clock_is_read_under_the_constant_delay_it_is_evaluated_at():
    jumps, tau2 = RandomDelay(1, 4, seed=0), ConstantDelay(2)
    assert sized_view(True, tau2, tau2, clocked=True) == "window"
    assert sized_view(True, tau2, tau2, clocked=False) == "fallback"  # the window where it fails
    assert sized_view(False, tau2, tau2, clocked=True) == "current"  # sizing=paper: Algorithm 1
    for other in (ConstantDelay(5), ConstantDelay(0), RandomDelay(1, 2, seed=0)):  # not trained at
        assert sized_view(True, tau2, other, clocked=True) == "current"
    for delay in (jumps, TimeVaryingDelay(1, 4), ConstantDelays([1, 2, 3, 4])):  # a delay that changes:
        assert sized_view(True, delay, delay, clocked=True) == "both"  # both views, one kept
        assert sized_view(True, delay, delay, clocked=False) == "both"
        assert sized_view(False, delay, delay, clocked=False) == "current"  # sizing=paper
        assert sized_view(True, delay, ConstantDelay(5), clocked=False) == "current"  # beyond b = 4
    assert sized_view(True, jumps, ConstantDelay(2), clocked=False) == "both"  # within b
    assert sized_view(True, RandomDelay(3, 3), RandomDelay(3, 3), clocked=True) == "window"  # τ = 3


def test_both_views_at_one_constant_delay_of_three_steps_or_more_without_the_clock():
    tau2, tau3, tau6 = ConstantDelay(2), ConstantDelay(3), ConstantDelay(6)
    assert BOTH_TAU == 3
    assert sized_view(True, tau3, tau3, clocked=False) == "both"
    assert sized_view(True, tau6, tau6, clocked=False) == "both"
    assert sized_view(True, tau2, tau2, clocked=False) == "fallback"  # the paper's, the window if it fails
    assert sized_view(True, ConstantDelay(1), ConstantDelay(1), clocked=False) == "fallback"
    assert sized_view(True, tau2, tau2, clocked=False, sized_budget=False) == "current"  # i_max given
    assert sized_view(True, tau3, tau3, clocked=False, sized_budget=False) == "both"  # both, as asked
    assert sized_view(False, tau2, tau2, clocked=False) == "current"  # sizing=paper
    assert sized_view(True, tau2, tau3, clocked=False) == "current"  # evaluated at another delay
    assert sized_view(True, tau3, tau3, clocked=True) == "window"  # the clock's rule
    assert sized_view(False, tau3, tau3, clocked=False) == "current"  # sizing=paper
    assert sized_view(True, tau3, tau2, clocked=False) == "current"  # evaluated at another delay
    assert sized_view(True, RandomDelay(3, 3), RandomDelay(3, 3), clocked=False) == "both"  # τ(k) = 3
    assert why_both(tau3) == "the paper's view leaves out the 2 states between x(k) and x(k−3)"
    assert why_both(RandomDelay(1, 3, seed=0)) == "the delay changes from step to step"
    assert why_both(tau2) == "the delay is one constant τ = 2"


def test_the_sized_budget_never_falls_below_the_floor_a_window_view_records():
    plant = make_plant("example2")
    paper = iteration_budget(plant, 2)
    assert paper["i_max"] == I_MAX_FLOOR and "floor" not in paper  # Example 2 settles in 12 steps
    window = iteration_budget(plant, 2, WINDOW_I_MAX_FLOOR)
    assert window == {**paper, "i_max": WINDOW_I_MAX_FLOOR, "floor": WINDOW_I_MAX_FLOOR}
    settings, budget = budgeted(TrainerSettings(i_max_floor=WINDOW_I_MAX_FLOOR), plant, 2)
    assert settings.i_max == WINDOW_I_MAX_FLOOR and budget == window
    given, none = budgeted(TrainerSettings(i_max=7, i_max_floor=WINDOW_I_MAX_FLOOR), plant, 2)
    assert given.i_max == 7 and none is None  # a given i_max is used as given


def _view(agent) -> tuple[str, bool, int | None]:
    cfg = agent.cfg
    return cfg.algo.state, bool(cfg.algo.critic.get("linear")), cfg.trainer.get("i_max_floor")


def test_example1_reads_the_clock_in_the_window_view_and_says_so(caplog):
    """Example 1's samples show F(k) = cos k's period (2 000 identification samples): the run reads the
    clock, and in the window view, with its linear part and 120 iterations at least."""
    with caplog.at_level(logging.INFO, logger="dhp_torch.pipeline.view_choice"):
        agent = DHP("example1", 2, seed=0, **{**SIZED, "samples": 2000})
    assert isinstance(agent.algorithm.view, WindowState) and agent.algorithm.view.b == 2
    assert agent.algorithm.view.phase == 2
    assert _view(agent) == ("window", True, WINDOW_I_MAX_FLOOR)
    assert agent.run_settings.trainer.i_max_floor == WINDOW_I_MAX_FLOOR
    assert agent.run_settings.data_metrics["state_sized"] == {"state": "window", "clocked": True}
    lines = [r.getMessage() for r in caplog.records if "window view" in r.getMessage()]
    assert len(lines) == 1 and "reads the clock of k" in lines[0]


@pytest.mark.parametrize(
    "plant, delay, settings, expected",
    [
        ("example1", 2, {"algo.phase": 0}, (None, False, None)),  # the spread, no clock
        ("example1", 2, {"sizing": "paper"}, (None, False, None)),
        ("example1", 2, {"state": "current"}, ("current", False, None)),  # given: as given
        ("example1", 2, {"i_max_floor": 50}, ("window", True, 50)),
        ("example1", {"a": 1, "b": 3, "seed": 0}, {}, (None, False, None)),  # Rand[1, 3]: the paper's
        ("example2", 2, {}, (None, False, None)),  # ρ 0.07: certainty equivalence, no clock
    ],
)
def test_the_paper_view_elsewhere_and_a_given_view_or_floor_as_given(plant, delay, settings, expected):
    agent = DHP(plant, delay, seed=0, **{**SIZED, "samples": 2000}, **settings)
    assert _view(agent) == expected
    view = WindowState if expected[0] == "window" else CurrentState
    assert type(agent.algorithm.view) is view


@pytest.mark.parametrize("eval_delay", [5, 0])
def test_an_evaluation_at_another_delay_keeps_the_paper_view(eval_delay):
    agent = DHP("example1", 2, seed=0, eval_delay=eval_delay, **{**SIZED, "samples": 2000})
    assert agent.algorithm.view.phase == 2 and _view(agent) == (None, False, None)
