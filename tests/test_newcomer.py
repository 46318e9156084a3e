"""A newcomer's first hour (issue 37): one thread by default, a run evaluated from its folder alone,
a refused key never suggested as its own fix."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dhp_torch import evaluate, load
from dhp_torch.api import DHP
from dhp_torch.builders import make_delay, make_plant
from dhp_torch.config import ConfigError, hydra_error_line
from dhp_torch.data import record_plant, to_table, write_table
from dhp_torch.runtime import configure
from tests.test_security import TINY, snapshot


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Tiny trainings saved as run folders: Example 1, an ensemble of 2, and Example 2 from recorded data."""
    root = tmp_path_factory.mktemp("runs")
    torch.set_num_threads(1)
    rec = record_plant(make_plant("example2"), make_delay(2), episodes=5, steps=30, seed=3)
    data = make_plant("from_data", data=str(write_table(to_table(rec), root / "rec.csv")))
    return {
        "equations": DHP("example1", 2, seed=0, **TINY).learn().save(root / "equations"),
        "ensemble": DHP("example1", 2, seed=0, ensemble=2, **TINY).learn().save(root / "ensemble"),
        "data": DHP(data, 2, seed=0, **TINY).learn().save(root / "data"),
    }


def _evaluate(compose_cfg, out: Path, run: Path, *overrides: str) -> dict:
    """``python -m dhp_torch.evaluate run=<run> <overrides>`` into ``out``, in this process."""
    given = [f"run={run}", *overrides]
    return evaluate.run(compose_cfg("evaluate", [*given, "threads=1"]), out_dir=out, overrides=given)


def test_the_default_is_one_thread_per_job():
    """``threads: null`` is one torch thread, whatever the cores: a second one waits on a busy core."""
    torch.set_num_threads(2)
    configure(None)
    assert torch.get_num_threads() == 1


def test_a_run_is_evaluated_from_its_folder_at_another_delay(compose_cfg, runs, tmp_path):
    before = snapshot(runs["equations"])
    metrics = _evaluate(compose_cfg, tmp_path, runs["equations"], "delay=tau3")
    assert metrics["delay"] == "tau=3" and metrics["train_delay"] == "tau=2"
    expected, _ = load(runs["equations"]).evaluate(3)
    assert metrics["cost"] == expected["cost"] and metrics["training"] == expected["training"]
    assert json.loads((tmp_path / "metrics.json").read_text())["cost"] == metrics["cost"]
    assert (tmp_path / "trajectory.csv").is_file() and snapshot(runs["equations"]) == before


def test_without_a_delay_the_run_is_evaluated_as_trained(compose_cfg, runs, tmp_path):
    metrics = _evaluate(compose_cfg, tmp_path, runs["equations"])
    assert metrics["delay"] == "tau=2" and metrics["cost"] == load(runs["equations"]).evaluate()[0]["cost"]


def test_a_plant_setting_changes_the_recorded_plant(compose_cfg, runs, tmp_path):
    metrics = _evaluate(compose_cfg, tmp_path, runs["equations"], "plant.x0=[0.5,-0.5]")
    on_x0 = load(runs["equations"], make_plant("example1", x0=[0.5, -0.5])).evaluate()[0]
    assert metrics["cost"] == on_x0["cost"] != load(runs["equations"]).evaluate()[0]["cost"]


def test_an_ensemble_run_is_evaluated_member_by_member(compose_cfg, runs, tmp_path):
    metrics = _evaluate(compose_cfg, tmp_path, runs["ensemble"], "delay=tau1")
    assert [m["seed"] for m in metrics["members"]] == [0, 1] and metrics["delay"] == "tau=1"


def test_a_data_run_on_its_model_and_on_a_named_simulator(compose_cfg, runs, tmp_path):
    on_model = _evaluate(compose_cfg, tmp_path / "model", runs["data"], "delay.tau=3")
    assert on_model["evaluated_on"] == "model" and on_model["delay"] == "tau=3"
    sim = _evaluate(
        compose_cfg, tmp_path / "sim", runs["data"], "plant=from_data", "plant.simulator=example2"
    )
    assert sim["evaluated_on"] == "simulator" and sim["cost"] != on_model["cost"]


@pytest.mark.parametrize(
    ("overrides", "key", "words"),
    [
        (["controller=zero"], "controller", "action network"),
        (["plant=example2"], "plant", "trained on plant 'example1'"),
        (["+seed=3"], "seed", "is not a setting of run=<dir>"),
    ],
)
def test_what_a_run_cannot_take_is_one_line(compose_cfg, runs, tmp_path, overrides, key, words):
    with pytest.raises(ConfigError, match=words) as info:
        _evaluate(compose_cfg, tmp_path / "out", runs["equations"], *overrides)
    assert info.value.key == key and not (tmp_path / "out").exists()


def test_a_folder_without_a_run_names_the_key_run(compose_cfg, tmp_path):
    with pytest.raises(ConfigError, match="holds no trained run") as info:
        _evaluate(compose_cfg, tmp_path / "out", tmp_path)
    assert info.value.key == "run"


def test_the_docs_command_exits_0_into_a_folder_of_its_own(runs, tmp_path):
    out = tmp_path / "evaluated"
    args = [f"run={runs['data']}", "delay=tau3", "threads=1", f"hydra.run.dir={out}"]
    proc = subprocess.run([sys.executable, "-m", "dhp_torch.evaluate", *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert proc.stdout.strip().splitlines()[-1] == evaluate.summary_line(metrics, out)


@pytest.mark.parametrize(
    ("app", "override", "advice"),
    [
        ("train", "run=x", "it is a key of the analyze app, the evaluate app, the export app"),
        ("evaluate", "plant.simulator=example2", "it is a key of plant=from_data"),
        ("train", "trainer.i_maks=3", "did you mean trainer.i_max?"),
    ],
)
def test_a_refused_key_is_never_its_own_suggestion(compose_cfg, app, override, advice):
    with pytest.raises(Exception) as info:
        compose_cfg(app, [override])
    line = hydra_error_line(info.value)
    key = override.partition("=")[0]
    assert line.endswith(advice) and f"did you mean {key}" not in line


def test_evaluate_never_writes_into_the_run_folder(compose_cfg, runs):
    before = snapshot(runs["equations"])
    with pytest.raises(ConfigError, match="a folder of its own") as info:
        _evaluate(compose_cfg, runs["equations"], runs["equations"])
    assert info.value.key == "hydra.run.dir" and snapshot(runs["equations"]) == before
