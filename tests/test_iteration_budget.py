"""The iteration budget sized from the plant when the user gives none (``trainer.i_max=null``, issue 35)."""

from __future__ import annotations

import math

import numpy as np

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.api import DHP
from dhp_torch.core.metrics import settling_time
from dhp_torch.data import record_plant
from dhp_torch.dynamics import operating_box as ob
from dhp_torch.dynamics.builders import linear_plant
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.pipeline.source import Source
from dhp_torch.plants import DataPlant
from tests.test_api import TINY

SLOW = {  # a slow linear plant: its LQR settles in 75 steps, so the budget is above the floor of 40
    "A": [[0.98, 0.1], [0.0, 0.97]],
    "Ad": [[0.02, 0.0], [0.01, 0.02]],  # Ad ≠ 0: x(k−τ) matters
    "B": [[0.0], [0.05]],
    "x0": [1.0, -1.0],
    "gamma2": 0.1,  # γ² > 0
    "horizon": 150,
}
B = 2  # τ = 2


def _settling_of_the_true_lqr(plant, b: int) -> int:
    """t_s of the plant's own augmented LQR from φ, by AugmentedLQR (not the module's code)."""
    lqr = AugmentedLQR(plant, tau=b)
    Phi_cl = lqr.Phi - lqr.Gamma @ lqr.K.numpy()
    z = plant.initial_history(b).numpy().reshape(-1)
    xs = [z[:2]]
    for _ in range(plant.horizon):
        z = Phi_cl @ z
        xs.append(z[:2])
    return settling_time(np.array(xs))


def test_the_budget_is_twice_the_settling_time_of_the_fitted_lqr():
    """A linear plant is fitted exactly: the budget is max(40, ⌈2 t_s⌉) of its own LQR's path, for a
    sized box and for a box the user gives alike."""
    t_s = _settling_of_the_true_lqr(linear_plant(**SLOW, name="slow", box={"x": 1.5, "u": 2.0}), B)
    assert t_s > 20  # the factor, not the floor, decides
    want = {"i_max": max(ob.I_MAX_FLOOR, math.ceil(ob.SETTLING_FACTOR * t_s)), "settling": t_s}
    sized = Source.from_specs(linear_plant(**SLOW, name="slow"), delay=B).plant
    assert sized.box_record["settling"] == t_s
    assert ob.iteration_budget(sized, B) == want
    given = Source.from_specs(linear_plant(**SLOW, name="slow", box={"x": 1.5, "u": 2.0}), delay=B).plant
    assert given.box_record is None and ob.iteration_budget(given, B) == want


def test_a_fast_plant_keeps_the_floor_and_a_path_that_never_settles_counts_the_horizon():
    fast = dict(SLOW, B=[[0.0], [1.0]], A=[[0.5, 0.1], [0.0, 0.4]])
    plant = Source.from_specs(linear_plant(**fast, name="fast"), delay=B).plant
    assert plant.box_record["settling"] < ob.I_MAX_FLOOR / ob.SETTLING_FACTOR
    assert ob.iteration_budget(plant, B)["i_max"] == ob.I_MAX_FLOOR
    short = dict(SLOW, horizon=30)  # t_s = 75 > N = 30: the path has not settled by the horizon
    plant = Source.from_specs(linear_plant(**short, name="short"), delay=B).plant
    assert plant.box_record.get("settling") is None
    assert ob.iteration_budget(plant, B) == {"i_max": max(ob.I_MAX_FLOOR, 2 * 30), "settling": None}


def test_a_recording_is_budgeted_from_its_transitions():
    """A recording with a box of its own: the fit on its transitions nearest the origin (exact for a
    linear plant), and no transitions yet: the floor."""
    truth = linear_plant(**SLOW, name="slow", box={"x": 1.5, "u": 2.0})
    rec = record_plant(truth, ConstantDelay(B), episodes=60, steps=40, seed=0)
    data = DataPlant(rec, name="slow_data", x0=SLOW["x0"], horizon=SLOW["horizon"], box={"x": 1.5, "u": 2.0})
    assert ob.iteration_budget(data, B) == {"i_max": ob.I_MAX_FLOOR, "settling": None}
    data.make_transitions(ConstantDelay(B))
    t_s = _settling_of_the_true_lqr(truth, B)
    assert ob.iteration_budget(data, B) == {"i_max": math.ceil(ob.SETTLING_FACTOR * t_s), "settling": t_s}


def test_a_training_without_i_max_stops_at_the_sized_budget_and_records_it(monkeypatch):
    """The trainer asks for the budget when it starts; a user's i_max is used as given."""
    monkeypatch.setattr(ob, "I_MAX_FLOOR", 1)
    monkeypatch.setattr(ob, "SETTLING_FACTOR", 0.04)  # ⌈0.04 · 75⌉ = 3 iterations
    settings = {k: v for k, v in TINY.items() if k != "i_max"}
    slow = linear_plant(
        **SLOW, name="slow"
    )  # the paper's view: a sized budget trains the window where it fails
    agent = DHP(slow, delay=B, seed=0, eps=0.0, state="current", **settings).learn()
    t = agent.training
    assert t["i_max_sized"] == {"i_max": 3, "settling": 75}
    assert t["i_max"] == 3 and t["iterations"] == 3 and t["status"] == "stopped_at_i_max"
    given = DHP(linear_plant(**SLOW, name="slow"), delay=B, seed=0, eps=0.0, **TINY).learn().training
    assert given["i_max"] == TINY["i_max"] == given["iterations"] and "i_max_sized" not in given
