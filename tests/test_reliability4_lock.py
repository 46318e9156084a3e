"""Reliability, fourth wave: one run per folder for its whole life, and a killed run that resumes to the
uninterrupted run's metrics.json in every key but wall-clock times."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import sys
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path

import pytest

import dhp_torch.analyze as analyze_app
import dhp_torch.evaluate as evaluate_app
import dhp_torch.export as export_app
from dhp_torch import train
from dhp_torch.api import DHP
from dhp_torch.config import ConfigError
from dhp_torch.core.artifacts import LOCK_FILE
from dhp_torch.data import record_plant, to_table, write_table
from dhp_torch.dynamics.builders import make_delay, make_plant
from dhp_torch.runs.resume import resumed_config
from tests import apps
from tests.conftest import cached_folder
from tests.test_security import TINY, TINY_CLI

REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
SMALL_ANALYSIS = ["histories=1", "F_values=2", "F_sequences=1", "schedules=1", "restarts=1", "iterations=3"]
HOLD = (
    "import sys, time; from dhp_torch.core.artifacts import RunLock; "
    "RunLock(sys.argv[1]); print('held', flush=True); time.sleep(600)"
)


@contextlib.contextmanager
def held_elsewhere(folder: Path) -> Iterator[None]:
    """``folder``'s lock held by another process (a training, as far as flock is concerned) until the end
    of the block: the process says when it holds the lock, so nothing races."""
    proc = apps.popen([sys.executable, "-c", HOLD, str(folder)], env=ENV, text=True)
    try:
        deadline = time.monotonic() + 60
        while proc.output()[0] != "held\n" and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.output()[0] == "held\n", proc.output()[1][-2000:]
        yield
    finally:
        proc.kill()  # the kernel lets go of the lock with the process
        proc.wait(timeout=60)


def locked(folder: Path) -> bool:
    """Does an open file hold ``folder``'s lock? (flock refuses a second open file, also in this process.)"""
    with open(folder / LOCK_FILE, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
    return False


@pytest.fixture
def trained_run(tiny_run) -> Path:
    """The session's tiny Example 1 run folder (copied by every test that changes it)."""
    return tiny_run


@pytest.fixture
def writes(monkeypatch):
    """Every atomic write (a temporary file renamed into place) as (file name, folder locked?)."""
    seen: list[tuple[Path, bool]] = []
    real = os.replace

    def replace(src, dst, *args, **kwargs):
        dst = Path(dst)
        seen.append((dst, (dst.parent / LOCK_FILE).is_file() and locked(dst.parent)))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", replace)
    return seen


# Failed 2: one training per folder, from its first write to its last ----------------------------------
@pytest.mark.parametrize("extra", [[], ["algo=lqr"]], ids=["dhp", "classical"])
def test_every_write_of_a_training_is_made_under_the_lock(compose_cfg, tmp_path, writes, extra):
    run = tmp_path / "run"
    budget = [o for o in TINY_CLI if not (extra and o.startswith("algo."))]  # a classical algo plans nothing
    train.run(compose_cfg("train", [*budget, *extra]), out_dir=run)
    into_run = [(p.name, held) for p, held in writes if p.parent == run]
    assert [name for name, _ in into_run][-1] == "metrics.json"  # the provenance stamp, the last write
    assert [name for name, held in into_run if not held] == []
    assert not locked(run)  # released at the end


def test_every_write_of_analyze_is_made_under_the_lock(compose_cfg, trained_run, tmp_path, writes):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    analyze_app.run(compose_cfg("analyze", [f"run={run}", *SMALL_ANALYSIS, "threads=1"]))
    into_run = [(p.name, held) for p, held in writes if p.parent == run]
    assert {"analysis.json", "analysis.md"} <= {name for name, _ in into_run}
    assert [name for name, held in into_run if not held] == []


def test_save_into_a_busy_folder_is_refused(tmp_path):
    agent = DHP("example1", 2, seed=0, **TINY).learn()
    with held_elsewhere(tmp_path / "run"), pytest.raises(ConfigError) as info:
        agent.save(tmp_path / "run")
    assert info.value.key == "path" and str(tmp_path / "run") in str(info.value)
    assert {p.name for p in (tmp_path / "run").iterdir()} == {LOCK_FILE}  # nothing written


@pytest.mark.parametrize("app", ["train", "analyze"])
def test_a_second_run_on_a_busy_folder_is_refused_in_one_line(trained_run, tmp_path, app):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir() if p.name != LOCK_FILE}
    args = (
        [*TINY_CLI, f"hydra.run.dir={run}"]
        if app == "train"
        else [f"run={run}", *SMALL_ANALYSIS, "threads=1"]
    )
    with held_elsewhere(run):
        proc = apps.run(
            [sys.executable, "-m", f"dhp_torch.{app}", *args],
            cwd=tmp_path,
            env=ENV,
            capture_output=True,
            text=True,
        )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.strip().count("\n") == 0 and f"another run is writing into {run}" in proc.stderr
    after = {p.name: p.stat().st_mtime_ns for p in run.iterdir() if p.name != LOCK_FILE}
    if app == "analyze":  # the analysis writes nothing, not even its log
        assert after == before
    else:  # the training's own files are untouched (Hydra writes .hydra/ and train.log before any app runs)
        assert {k: v for k, v in after.items() if k not in (".hydra", "train.log")} == {
            k: v for k, v in before.items() if k not in (".hydra", "train.log")
        }


# Failed 3: a run killed at any moment resumes to the uninterrupted run's metrics.json ------------------
KILL = """
import os, runpy, signal, sys

point = sys.argv.pop(1)
kill = lambda *args, **kwargs: os.kill(os.getpid(), signal.SIGKILL)
if point == "identification":  # where the pipeline calls it (an app's process may have imported it)
    import dhp_torch.pipeline.identify as module

    module.identify_model = kill
elif point == "evaluation":
    import dhp_torch.pipeline.save as module

    module.write_evaluation = kill
else:  # right after the checkpoint of iteration `point`
    from dhp_torch.training.callbacks import CheckpointCallback

    saved = CheckpointCallback.on_iteration_end

    def after(self, trainer, rows):
        saved(self, trainer, rows)
        if trainer.completed == int(point):
            kill()

    CheckpointCallback.on_iteration_end = after
runpy.run_module("dhp_torch.train", run_name="__main__", alter_sys=True)
"""
LONGER = [*TINY_CLI, "trainer.i_max=4", "trainer.eps=0"]  # all 4 iterations run: a kill at 1 is mid-way
WALL_CLOCK = ("seconds",)  # durations: the only keys a resumed run may change


def killed(run: Path, point: str, overrides: list[str]) -> None:
    """A training into ``run`` that SIGKILLs itself at ``point`` (an iteration, the identification, the
    evaluation): a kill at a known moment, no race."""
    cmd = [sys.executable, "-c", KILL, point, *overrides, f"hydra.run.dir={run}"]
    proc = apps.run(cmd, cwd=run.parent, env=ENV, capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr[-2000:]


def resumed(compose_cfg, run: Path, overrides: list[str]) -> dict:
    """``resume=true`` of the app on ``run`` with these overrides (the run folder gives the rest)."""
    explicit = ["resume=true", "threads=1", *overrides]
    return train.run(resumed_config(compose_cfg("train", explicit), run, explicit=explicit), out_dir=run)


def timeless(tree):
    """``tree`` without wall-clock times."""
    if isinstance(tree, dict):
        return {k: timeless(v) for k, v in tree.items() if k not in WALL_CLOCK}
    if isinstance(tree, list):
        return [timeless(v) for v in tree]
    return tree


def assert_same_metrics(run: Path, whole: Path) -> None:
    a, b = (timeless(json.loads((p / "metrics.json").read_text())) for p in (run, whole))
    assert list(a) == list(b)
    for key in b:  # key by key, so that a failure names the key
        assert (key, a[key]) == (key, b[key])


@pytest.fixture(scope="module")
def recorded_csv(tmp_path_factory) -> Path:
    """Example 1 recorded under random inputs at τ = 2: 30 episodes of 12 steps."""
    rec = record_plant(make_plant("example1"), make_delay(2), episodes=30, steps=12, seed=0, box_x=0.5)
    return write_table(to_table(rec), tmp_path_factory.mktemp("data") / "run.csv")


def data_run(csv: Path) -> list[str]:
    return [*LONGER, "plant=from_data", f"plant.data={csv}", "delay=estimate", "delay.max=3"]


def _train_app(out: Path, overrides: list[str]) -> None:
    cmd = [sys.executable, "-m", "dhp_torch.train", *overrides, f"hydra.run.dir={out}"]
    apps.run(cmd, env=ENV, cwd=out.parent, check=True, capture_output=True)


@pytest.fixture(scope="module")
def whole(request, tmp_path_factory, recorded_csv) -> dict[str, Path]:
    """The uninterrupted runs, in the app's own process as ``python -m dhp_torch.train`` runs them,
    trained once per content key (tests/conftest.py)."""
    runs = {"equation": LONGER, "ensemble": [*LONGER, "ensemble=2"], "data": data_run(recorded_csv)}
    return {
        name: cached_folder(
            request,
            tmp_path_factory,
            {"python -m dhp_torch.train": overrides},
            partial(_train_app, overrides=overrides),
        )
        for name, overrides in runs.items()
    }


@pytest.mark.parametrize(
    "kind, point, command",
    [
        ("equation", "1", "alone"),
        ("ensemble", "1", "alone"),
        ("data", "1", "alone"),  # resume=true hydra.run.dir=<run>: the data file is not needed
        ("data", "0", "original"),  # the command that started it, resume=true added
        ("data", "evaluation", "alone"),  # trained, killed while it was being evaluated
    ],
)
def test_a_killed_run_resumes_to_the_uninterrupted_metrics(
    compose_cfg, whole, recorded_csv, tmp_path, kind, point, command
):
    overrides = {"equation": LONGER, "ensemble": [*LONGER, "ensemble=2"], "data": data_run(recorded_csv)}
    run = tmp_path / "run"
    killed(run, point, overrides[kind])
    resumed(compose_cfg, run, overrides[kind] if command == "original" else ["logger.enabled=false"])
    assert_same_metrics(run, whole[kind])


def test_a_data_run_killed_in_its_identification_resumes_from_its_data_given_again(
    compose_cfg, whole, recorded_csv, tmp_path
):
    run = tmp_path / "run"
    killed(run, "identification", data_run(recorded_csv))
    assert not (run / "model.pt").exists() and (run / "source.json").is_file()
    with pytest.raises(ConfigError) as info:  # its model is identified again: from what?
        resumed(compose_cfg, run, ["logger.enabled=false"])
    assert info.value.key == "plant.data" and "give its data again" in str(info.value)
    other = write_table(
        to_table(record_plant(make_plant("example1"), make_delay(2), 30, 12, seed=1)), tmp_path / "o.csv"
    )
    with pytest.raises(ConfigError, match=r"plant\.data \(.* other data"):
        resumed(compose_cfg, run, data_run(other))
    same = tmp_path / "same.csv"  # the same data under another name
    shutil.copyfile(recorded_csv, same)
    resumed(compose_cfg, run, data_run(same))
    assert_same_metrics(run, whole["data"])


# Loose: folders and run state ------------------------------------------------------------------------
def test_a_refused_train_leaves_no_folder_not_even_its_date(tmp_path):
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.train", "delay.tau=-3"], cwd=tmp_path, env=ENV, capture_output=True
    )
    assert proc.returncode == 2 and list(tmp_path.iterdir()) == []
    (tmp_path / "outputs" / "train" / "mine").mkdir(parents=True)  # a folder that holds something stays
    apps.run([sys.executable, "-m", "dhp_torch.train", "delay.tau=-3"], cwd=tmp_path, env=ENV, check=False)
    assert [p.relative_to(tmp_path).as_posix() for p in sorted(tmp_path.rglob("*"))] == [
        "outputs",
        "outputs/train",
        "outputs/train/mine",
    ]


def test_analyze_on_a_foreign_folder_writes_nothing_there(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.analyze", f"run={tmp_path}"],
        cwd=tmp_path,
        env=ENV,
        capture_output=True,
    )
    assert proc.returncode == 2 and [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def _interrupted(trained_run: Path, tmp_path: Path, status: str) -> Path:
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    record = json.loads((run / "training.json").read_text())
    (run / "training.json").write_text(json.dumps({**record, "status": status}))
    return run


@pytest.mark.parametrize("tool", ["export", "evaluate", "analyze"])
@pytest.mark.parametrize("status", ["interrupted", "stopped_at_i_max"])
def test_tools_that_read_a_run_say_when_its_training_never_finished(
    compose_cfg, trained_run, tmp_path, capsys, tool, status
):
    run = _interrupted(trained_run, tmp_path, status)  # tiny: never verified, so unverified=true below
    if tool == "export":
        export_app.run(
            compose_cfg(
                "export", [f"run={run}", f"out={tmp_path / 'u.pt'}", "format=torchscript", "unverified=true"]
            )
        )
    elif tool == "evaluate":
        overrides = [
            "controller=trained",
            f"controller.run_dir={run}",
            "controller.unverified=true",
            "threads=1",
        ]
        evaluate_app.run(compose_cfg("evaluate", overrides), out_dir=tmp_path / "eval")
    else:
        analyze_app.run(compose_cfg("analyze", [f"run={run}", *SMALL_ANALYSIS, "threads=1"]))
    lines = [line for line in capsys.readouterr().err.splitlines() if "never finished" in line]
    if status == "stopped_at_i_max":  # finished (not converged): its metrics say so, no warning here
        assert lines == []
    else:
        assert lines == [
            f"warning: the training in {run} never finished (status {status}): these are the networks of "
            f"its last complete iteration; resume=true hydra.run.dir={run} finishes it"
        ]
