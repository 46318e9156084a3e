"""TensorBoard HParams: the flattened config and the final metrics, read back from the event file."""

from __future__ import annotations

import json

import pytest
from omegaconf import OmegaConf
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.hparams import metadata
from torch.utils.tensorboard import SummaryWriter

from dhp_torch.core.hparams import flatten_config, log_hparams

METRICS = {
    "settling_time": 15,
    "steady_state_error_pct": 0.0012,
    "cost": 9.5,
    "diverged": False,
    "settled": True,
    "plant": "example1",
    "training": {"iterations": 8, "converged": True},
}


def test_flatten_config_dotted_resolved_lists_as_text():
    cfg = OmegaConf.create(
        {
            "plant": {"A": [[0.0, 1.0], [-1.0, 1.0]], "horizon": 100, "history": None, "box": {"x": 1.5}},
            "delay": {"tau": 2},
            "eval": {"tau": "${delay.tau}"},
            "flag": True,
        }
    )
    assert flatten_config(cfg) == {
        "plant.A": "[[0.0, 1.0], [-1.0, 1.0]]",
        "plant.horizon": 100,
        "plant.history": "null",
        "plant.box.x": 1.5,
        "delay.tau": 2,
        "eval.tau": 2,
        "flag": True,
    }


def test_flatten_config_of_the_train_app(compose_cfg, monkeypatch):
    from hydra.core.hydra_config import HydraConfig

    monkeypatch.setattr(
        HydraConfig.instance(), "cfg", None
    )  # no Hydra run here (an earlier test may leave one)
    flat = flatten_config(compose_cfg("train", ["delay@eval.delay=random", "experiment=table1"]))
    assert flat["eval.delay.b"] == 5 and flat["algo.critic.hidden"] == 8 and flat["seed"] == 0
    assert json.loads(flat["plant.x0"]) == [1.0, -1.0]
    assert flat["train_cache"] == "${hydra:runtime.cwd}/outputs/cache"  # needs a Hydra run to resolve
    assert all(isinstance(v, bool | int | float | str) for v in flat.values())


def _read(run_dir):
    acc = EventAccumulator(str(run_dir))
    acc.Reload()
    content = acc.PluginTagToContent(metadata.PLUGIN_NAME)
    start = metadata.parse_session_start_info_plugin_data(content[metadata.SESSION_START_INFO_TAG])
    experiment = metadata.parse_experiment_plugin_data(content[metadata.EXPERIMENT_TAG])
    return acc, start, experiment


def test_log_hparams_writes_into_the_runs_own_event_file(compose_cfg, tmp_path):
    cfg = compose_cfg("train", ["plant=reactor", "delay.tau=3"])
    writer = SummaryWriter(log_dir=str(tmp_path))
    writer.add_scalar("eval/cost", METRICS["cost"], 0)
    written = log_hparams(writer, cfg, METRICS)
    writer.close()

    assert [p.name for p in tmp_path.iterdir()] == [next(tmp_path.glob("events.out.tfevents.*")).name]
    acc, start, experiment = _read(tmp_path)
    hp = start.hparams
    assert hp["plant.name"].string_value == "reactor" and hp["delay.tau"].number_value == 3
    assert hp["plant.dt"].number_value == 0.05 and hp["plant.x0"].string_value == "[1.0, -1.0]"
    assert set(hp) == set(flatten_config(cfg))
    assert {m.name.tag for m in experiment.metric_infos} == {
        "hparam/settling_time",
        "hparam/steady_state_error_pct",
        "hparam/cost",
        "hparam/diverged",
        "hparam/settled",
        "hparam/iterations",
    }
    assert written["hparam/settling_time"] == 15
    for tag, value in {"hparam/settling_time": 15, "hparam/cost": 9.5, "hparam/iterations": 8}.items():
        (event,) = acc.Scalars(tag)
        assert event.value == pytest.approx(value)
    assert acc.Scalars("hparam/diverged")[0].value == 0.0


def test_log_hparams_leaves_out_undefined_metrics(tmp_path):
    writer = SummaryWriter(log_dir=str(tmp_path))
    m = {**METRICS, "settling_time": None, "cost": None, "diverged": True, "settled": False, "training": None}
    log_hparams(writer, OmegaConf.create({"seed": 1}), m)
    writer.close()
    acc, start, experiment = _read(tmp_path)
    assert start.hparams["seed"].number_value == 1
    scalars = set(acc.Tags()["scalars"])
    assert "hparam/settling_time" not in scalars and "hparam/cost" not in scalars
    assert "hparam/iterations" not in scalars and acc.Scalars("hparam/diverged")[0].value == 1.0
    assert "hparam/settling_time" in {m.name.tag for m in experiment.metric_infos}  # the column stays
