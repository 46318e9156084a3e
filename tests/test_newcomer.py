"""A newcomer's first hour (issue 37): one thread by default, a run evaluated from its folder alone,
a refused key never suggested as its own fix, steps that say what they do, runs named by what they are."""

from __future__ import annotations

import io
import json
import re
import sys
from pathlib import Path

import pytest
import torch

from dhp_torch import evaluate, load
from dhp_torch.analysis.closed_loop import AnalysisSettings
from dhp_torch.analysis.stage import analyze
from dhp_torch.api import DHP
from dhp_torch.config import ConfigError, hydra_error_line, run_name
from dhp_torch.core.observers import StepProgress
from dhp_torch.core.paths import check_name
from dhp_torch.core.runtime import configure
from dhp_torch.data import record_plant, to_table, write_table
from dhp_torch.dynamics.builders import make_delay, make_plant
from tests import apps
from tests.test_analysis import SMALL
from tests.test_security import TINY, TINY_CLI, snapshot

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def runs(tmp_path_factory, tiny_run, trained_copy) -> dict[str, Path]:
    """Tiny trainings saved as run folders: Example 1, an ensemble of 2, and Example 2 from recorded data."""
    root = tmp_path_factory.mktemp("runs")
    torch.set_num_threads(1)
    rec = record_plant(make_plant("example2"), make_delay(2), episodes=5, steps=30, seed=3)
    data = make_plant("from_data", data=str(write_table(to_table(rec), root / "rec.csv")))
    return {
        "equations": tiny_run,
        "ensemble": trained_copy(ensemble=2),
        "data": DHP(data, 2, seed=0, **TINY).learn().save(root / "data"),
    }


def _evaluate(compose_cfg, out: Path, run: Path, *overrides: str) -> dict:
    """``python -m dhp_torch.evaluate run=<run> <overrides>`` into ``out``, in this process (the tiny
    trainings never pass the verification: ``unverified=true``)."""
    given = [f"run={run}", "unverified=true", *overrides]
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
    expected, _ = load(runs["equations"]).evaluate(3, unverified=True)
    assert metrics["cost"] == expected["cost"] and metrics["training"] == expected["training"]
    assert json.loads((tmp_path / "metrics.json").read_text())["cost"] == metrics["cost"]
    assert (tmp_path / "trajectory.csv").is_file() and snapshot(runs["equations"]) == before


def test_without_a_delay_the_run_is_evaluated_as_trained(compose_cfg, runs, tmp_path):
    metrics = _evaluate(compose_cfg, tmp_path, runs["equations"])
    assert (
        metrics["delay"] == "tau=2"
        and metrics["cost"] == load(runs["equations"]).evaluate(unverified=True)[0]["cost"]
    )


def test_a_plant_setting_changes_the_recorded_plant(compose_cfg, runs, tmp_path):
    metrics = _evaluate(compose_cfg, tmp_path, runs["equations"], "plant.x0=[0.5,-0.5]")
    on_x0 = load(runs["equations"], make_plant("example1", x0=[0.5, -0.5])).evaluate(unverified=True)[0]
    assert metrics["cost"] == on_x0["cost"] != load(runs["equations"]).evaluate(unverified=True)[0]["cost"]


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
    proc = apps.run([sys.executable, "-m", "dhp_torch.evaluate", *args], capture_output=True, text=True)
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


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_a_terminal_only_the_first_line_shows():
    stream, logged = io.StringIO(), []
    steps = StepProgress(stream, logged.append)
    steps.start("analyze", "a, b", "1 s")
    steps("a")
    assert stream.getvalue() == "analyze: a, b; usually 1 s\n" and logged[1].startswith("analyze: a (")
    steps = StepProgress(Terminal())
    steps.start("analyze", "a, b", "1 s")
    steps("a")
    assert steps.stream.getvalue().splitlines()[1] == "analyze: a (0 s so far)"


def test_analysis_says_what_it_will_do_then_each_step(runs, tmp_path):
    stream = Terminal()
    logged: list[str] = []
    record = analyze(
        load(runs["equations"]),
        AnalysisSettings(**{**SMALL, "iterations": 3}),
        tmp_path,
        StepProgress(stream, logged.append),
    )
    lines = stream.getvalue().splitlines()
    assert (
        lines[0].startswith("analyze: linearisation, robustness over 2 constant F")
        and "; usually " in lines[0]
    )
    steps = [line for line in logged[1:] if re.fullmatch(r"analyze: .* \(\d+ s so far\)", line)]
    assert len(steps) == len(logged) - 1 >= 6  # linearisation, 5 robustness scenarios, the bound, writing
    assert lines[1:] == steps
    text = (tmp_path / "analysis.md").read_text()
    trained = json.loads((runs["equations"] / "training.json").read_text())["seconds"]
    assert (
        f"the training's iterations took {trained:.1f} s, this analysis took {record['seconds']:.1f} s"
        in text
    )
    assert "Took" not in text


@pytest.mark.parametrize(
    ("delay", "name"),
    [
        ({"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": 2}, "example1_dhp_tau2"),
        (
            {"_target_": "dhp_torch.dynamics.delays.EstimatedDelay", "max": 5, "tau": None},
            "example1_dhp_tau-estimate",
        ),
        ({"_target_": "dhp_torch.dynamics.delays.RandomDelay", "a": 1, "b": 5}, "example1_dhp_rand1-5"),
        ({"_target_": "dhp_torch.dynamics.delays.TimeVaryingDelay", "a": 1, "b": 4}, "example1_dhp_tv1-4"),
        ({"_target_": "dhp_torch.dynamics.delays.ConstantDelays", "taus": [1, 2]}, "example1_dhp_taus1-2"),
    ],
)
def test_a_run_folder_is_named_by_plant_algorithm_and_delay(delay, name):
    assert run_name("example1", "dhp", delay) == name


def test_a_run_name_is_one_valid_path_component():
    name = run_name("../my plant/ρ=1", "..", {"tau": "2/.."})
    assert check_name(name, "name") == name and "/" not in name


def test_the_cli_run_folder_and_tensorboard_mark_the_kept_iterate(tmp_path):
    """One tiny training from the command line: its folder's name, the TensorBoard tags the guide lists."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    drop = ("logger.enabled=false", "trainer.progress=false")
    args = [a for a in TINY_CLI if a not in drop] + ["trainer.i_max=4", "delay=tau3", "algo.state=current"]
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.train", *args], cwd=tmp_path, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    identification, training = proc.stderr.splitlines()[:2]  # what each long step will do, off a terminal
    assert identification.startswith("model identification: the model network on 100 samples")
    assert training.startswith("dhp training: up to i_max=4 iterations") and "; usually " in training
    (run,) = (tmp_path / "outputs" / "train").glob("*/*")
    assert re.fullmatch(r"\d\d-\d\d-\d\d_example1_dhp_tau3", run.name)
    events = EventAccumulator(str(run))
    events.Reload()
    scalars = set(events.Tags()["scalars"])
    kept = json.loads((run / "training.json").read_text())["kept_iteration"]
    assert [(e.step, e.value) for e in events.Scalars("iter/kept")] == [(kept, kept)]
    assert "iter/kept_iterate/text_summary" in events.Tags()["tensors"] and "iter/V_critic" not in scalars
    guide = (DOCS / "guide.md").read_text()
    listed = set(
        re.findall(
            r"`((?:iter|model|critic|action)/[A-Za-z_]+)`",
            guide.split("## Logs, progress and TensorBoard")[1],
        )
    )
    assert (
        scalars & {t for t in scalars if t.split("/")[0] in ("iter", "model", "critic", "action")} <= listed
    )
    assert "iter/V_critic" in listed and "`iter/V_critic` (HDP only" in " ".join(guide.split())  # not DHP's
