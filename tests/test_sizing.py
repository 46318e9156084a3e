"""``sizing``: the box and budget sized from the plant (the default) or the paper's (issue 35, item 3)."""

from __future__ import annotations

import pytest
import torch

from dhp_torch.api import DHP, load
from dhp_torch.config import CONFIG_DIR, ConfigError
from dhp_torch.config.settings import sizing
from dhp_torch.data import record_plant
from dhp_torch.dynamics.builders import linear_plant
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.pipeline import settings as run_settings
from dhp_torch.pipeline.source import Source
from dhp_torch.plants import DataPlant
from dhp_torch.runs.cache import training_config, training_key
from dhp_torch.runs.resume import differences
from tests.test_api import TINY

SLOW = {  # its LQR settles in 75 steps from φ: the sized budget (150) and box differ from the paper's
    "A": [[0.98, 0.1], [0.0, 0.97]],
    "Ad": [[0.02, 0.0], [0.01, 0.02]],  # Ad ≠ 0
    "B": [[0.0], [0.05]],
    "x0": [1.0, -1.0],
    "gamma2": 0.1,  # γ² > 0
    "horizon": 150,
}
B = 2  # τ = 2
EXPERIMENTS = sorted(p.stem for p in (CONFIG_DIR / "experiment").glob("*.yaml"))


def _plant(**extra):
    return linear_plant(**SLOW, name="slow", **extra)


def test_the_paper_keeps_the_initial_box_and_sized_sizes_it_on_the_same_plant():
    plant = _plant()
    sized = Source.from_specs(plant, delay=B).plant
    box = (sized.box_x.clone(), sized.box_u.clone())
    assert sized.box_record is not None and sized.box_x.tolist() != [1.5, 1.5]
    paper = Source.from_specs(plant, delay=B, sizing="paper").plant  # the same object, sized before
    assert paper is plant and paper.box_record is None
    assert paper.box_x.tolist() == [1.5, 1.5] and paper.box_u.tolist() == [2.0]
    assert paper.sizing["b"] == B  # the verification's reference is fitted in the box it uses
    again = Source.from_specs(plant, delay=B).plant
    assert torch.equal(again.box_x, box[0]) and torch.equal(again.box_u, box[1])


def test_the_cli_config_reads_the_sizing(compose_cfg):
    cfg = compose_cfg("train", ["sizing=paper"])
    plant = Source.from_config(cfg, plant=_plant()).plant
    assert plant.box_record is None and plant.box_x.tolist() == [1.5, 1.5]
    cfg = compose_cfg("train", [])
    assert cfg.sizing == "plant" and Source.from_config(cfg, plant=_plant()).plant.box_record is not None


def test_a_users_box_is_the_same_under_both():
    for name in sizing.SIZINGS:
        plant = Source.from_specs(_plant(box={"x": 0.7, "u": 3.0}), delay=B, sizing=name).plant
        assert plant.box_x.tolist() == [0.7, 0.7] and plant.box_u.tolist() == [3.0]


def test_the_paper_budget_is_used_when_no_i_max_is_given(monkeypatch):
    """The trainer runs the paper's budget and records no sized one; a user's i_max wins."""
    assert sizing.PAPER_I_MAX == 40  # the paper's examples ran 40 iterations
    monkeypatch.setattr(run_settings, "PAPER_I_MAX", 3)  # the same code path, a short training
    settings = {k: v for k, v in TINY.items() if k != "i_max"}
    t = DHP(_plant(), delay=B, seed=0, eps=0.0, sizing="paper", **settings).learn().training
    assert t["i_max"] == 3 == t["iterations"] and "i_max_sized" not in t
    given = DHP(_plant(), delay=B, seed=0, eps=0.0, sizing="paper", **TINY).learn().training
    assert given["i_max"] == TINY["i_max"] == given["iterations"]


def test_the_sized_budget_is_the_default():
    agent = DHP(_plant(), delay=B, seed=0, **{k: v for k, v in TINY.items() if k != "i_max"})
    assert agent.cfg.sizing == "plant" and agent.run_settings.trainer.i_max is None


def test_a_recording_under_the_paper_keeps_its_range():
    rec = record_plant(_plant(box={"x": 1.5, "u": 2.0}), ConstantDelay(B), 60, 40, seed=0)
    data = DataPlant(rec, x0=SLOW["x0"], horizon=SLOW["horizon"])
    data_range = data.box_x.clone()
    agent = DHP(data, delay=B, seed=0, sizing="paper", **TINY)
    assert torch.equal(agent.plant.box_x, data_range) and agent.plant.box_record is None
    sized = DHP(DataPlant(rec, x0=SLOW["x0"], horizon=SLOW["horizon"]), delay=B, seed=0, **TINY)
    assert sized.plant.box_record is not None and not torch.equal(sized.plant.box_x, data_range)


def test_a_saved_paper_run_loads_in_the_box_it_was_trained_in(tmp_path):
    """load() rebuilds the plant from the run's config, its sizing with it: not sized again."""
    agent = DHP(_plant(), delay=B, seed=0, sizing="paper", **TINY).learn()
    again = load(agent.save(tmp_path / "run"))
    assert again.cfg.sizing == "paper" and again.plant.box_record is None
    assert again.plant.box_x.tolist() == [1.5, 1.5] and again.plant.box_u.tolist() == [2.0]


def test_the_sizing_keys_a_cached_training_and_a_resume(compose_cfg):
    """A training under the paper's sizing is another training: its cache key differs, and resuming a
    run with the other sizing is refused naming it; a record from before the key existed (no sizing,
    model.val_fraction written out) matches a config of today with their defaults."""
    plant, paper = compose_cfg("train", []), compose_cfg("train", ["sizing=paper"])
    assert training_key(plant) != training_key(paper)
    assert differences(training_config(plant), training_config(paper)) == ["sizing (plant → paper)"]
    older = training_config(plant)
    older.pop("sizing")
    older["model"]["val_fraction"] = 0.2
    assert differences(older, training_config(plant)) == []
    assert differences(older, training_config(paper)) == ["sizing (plant → paper)"]


def test_a_bad_sizing_is_named_before_any_work():
    with pytest.raises(ConfigError, match=r"sizing.*allowed: plant, paper"):
        DHP(_plant(), delay=B, sizing="papers")


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_table_preset_runs_the_papers_sizing_on_a_plant_with_its_own_box(experiment, compose_cfg):
    """Tables 1-3 and their variants: the paper's budget, and the paper's plants carry their box, so
    the sizing's box rule never applies to them."""
    cfg = compose_cfg("train", [f"experiment={experiment}"])
    assert cfg.sizing == "paper" and cfg.trainer.get("i_max") is None
    assert cfg.plant.box is not None and cfg.plant.box.x is not None
