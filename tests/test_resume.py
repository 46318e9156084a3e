"""resume=true: a killed or interrupted training goes on to the numbers of a run that never stopped."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

import pytest

from dhp_torch import train
from dhp_torch.config import ConfigError
from dhp_torch.training.callbacks import LogCallback
from tests import apps
from tests.conftest import cached_training

REPO = Path(__file__).resolve().parent.parent
SETTINGS = [
    "model.samples=800",
    "model.iterations=10",
    "trainer.i_max=8",
    "trainer.eps=0",  # never converged: all 8 iterations run
    "trainer.states=256",
    "trainer.fit_iterations=8",
    "trainer.eval_states=32",
    "trainer.progress=false",
    "logger.enabled=false",
    "eval.figures=false",
    "threads=1",
    "algo.uncertainty=none",  # certainty equivalence; the last case below resumes a sized mode
]


def _numbers(metrics: dict) -> list:
    return [metrics["cost"], metrics["settling_time"], metrics["training"]["iterations"]]


@pytest.fixture(scope="module")
def finished(request, tmp_path_factory) -> tuple[dict, Path]:
    """The uninterrupted training of SETTINGS (what ``train.run`` returned, and its folder), trained
    once for the tests that need it (cached by content); a test that resumes it works on a copy
    (:func:`_copy`)."""
    return cached_training(request, tmp_path_factory, SETTINGS)


def _copy(finished: tuple[dict, Path], to: Path) -> Path:
    shutil.copytree(finished[1], to, dirs_exist_ok=True)
    return to


@pytest.mark.parametrize(
    "extra",
    [
        [],
        ["trainer.resample=true"],
        ["ensemble=2", "trainer.sampling=trajectory", "algo.state=window"],
        ["ensemble=2", "algo.uncertainty=ensemble", "algo.models=2"],  # model.pt holds the model ensemble
        ["algo.uncertainty=expected", "algo.distribution=ball", "algo.draws=4"],  # the draws' generator
        ["ensemble=2", "algo=dhp_window", "algo.phase=2"],  # each member's ω, the drawn phases
        ["algo.uncertainty=null"],  # Example 1's sized mode (the clock, algo.phase=2): read, not re-sized
    ],
)
def test_interrupted_training_resumes_to_the_uninterrupted_numbers(
    compose_cfg, tmp_path, tmp_path_factory, monkeypatch, request, extra
):
    whole = cached_training(request, tmp_path_factory, [*SETTINGS, *extra])[0]  # [] is the finished run
    real = LogCallback.on_iteration_end

    def stop_after_three(self, trainer, rows):
        real(self, trainer, rows)
        if trainer.completed == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(LogCallback, "on_iteration_end", stop_after_three)
    with pytest.raises(KeyboardInterrupt):
        train.run(compose_cfg("train", [*SETTINGS, *extra]), out_dir=tmp_path / "run")
    left = json.loads((tmp_path / "run" / "training.json").read_text())
    assert left["status"] == "interrupted" and left["iterations"] == 3
    monkeypatch.setattr(LogCallback, "on_iteration_end", real)
    resumed = train.run(compose_cfg("train", [*SETTINGS, *extra, "resume=true"]), out_dir=tmp_path / "run")
    assert _numbers(resumed) == pytest.approx(_numbers(whole), rel=1e-9, abs=0)
    record = json.loads((tmp_path / "run" / "training.json").read_text())
    history = record["members"][0]["history"] if "members" in record else record["history"]
    assert [h["i"] for h in history] == list(range(8))  # no iteration lost or repeated


def test_killed_process_resumes(tmp_path, finished):
    """SIGKILL in the middle of the iteration: training.json still says 'running'; resume finishes it,
    to the numbers of the module's uninterrupted run of the same settings."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "dhp_torch.train", *SETTINGS, f"hydra.run.dir={run}"]
    proc = apps.popen(cmd, cwd=tmp_path, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        training = run / "training.json"
        if training.is_file() and json.loads(training.read_text() or "{}").get("iterations", 0) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    left = json.loads((run / "training.json").read_text())
    assert left["status"] == "running" and 3 <= left["iterations"] < 8
    done = apps.run([*cmd, "resume=true"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    a = json.loads((run / "metrics.json").read_text())
    b = json.loads((finished[1] / "metrics.json").read_text())
    assert _numbers(a) == pytest.approx(_numbers(b), rel=1e-9, abs=0)


def test_resuming_a_finished_run_says_so(compose_cfg, finished, tmp_path, capsys):
    first = finished[0]
    _copy(finished, tmp_path)
    again = train.run(compose_cfg("train", [*SETTINGS, "resume=true"]), out_dir=tmp_path)
    assert again == first
    assert "already finished (stopped_at_i_max); nothing to resume" in capsys.readouterr().err


def test_resuming_with_another_config_names_the_keys(compose_cfg, finished, tmp_path):
    _copy(finished, tmp_path)
    with pytest.raises(ConfigError, match=r"trainer\.i_max \(8 → 9\)") as info:
        train.run(compose_cfg("train", [*SETTINGS, "trainer.i_max=9", "resume=true"]), out_dir=tmp_path)
    assert info.value.key == "resume"


def test_resuming_an_empty_folder_is_an_error(compose_cfg, tmp_path):
    with pytest.raises(ConfigError, match="holds no training to resume"):
        train.run(compose_cfg("train", [*SETTINGS, "resume=true"]), out_dir=tmp_path)
