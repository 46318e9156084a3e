"""Reliability, fourth wave: one run per folder for its whole life, and a killed run that resumes to the
uninterrupted run's metrics.json in every key but wall-clock times."""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import dhp_torch.analyze as analyze_app
from dhp_torch import train
from dhp_torch.api import DHP
from dhp_torch.artifacts import LOCK_FILE
from dhp_torch.config import ConfigError
from tests.test_security import TINY, TINY_CLI

REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
SMALL_ANALYSIS = ["histories=1", "F_values=2", "F_sequences=1", "schedules=1", "restarts=1", "iterations=30"]
HOLD = (
    "import sys; from dhp_torch.artifacts import RunLock; "
    "RunLock(sys.argv[1]); print('held', flush=True); sys.stdin.read()"
)


@contextlib.contextmanager
def held_elsewhere(folder: Path) -> Iterator[None]:
    """``folder``'s lock held by another process (a training, as far as flock is concerned) until the end
    of the block: the process says when it holds the lock, so nothing races."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert proc.stdout.readline().strip() == "held"
        yield
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)


def locked(folder: Path) -> bool:
    """Does an open file hold ``folder``'s lock? (flock refuses a second open file, also in this process.)"""
    with open(folder / LOCK_FILE, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
    return False


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    """A tiny Example 1 training saved as a run folder (copied by every test that changes it)."""
    return DHP("example1", 2, seed=0, **TINY).learn().save(tmp_path_factory.mktemp("trained") / "run")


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
    train.run(compose_cfg("train", [*TINY_CLI, *extra]), out_dir=run)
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
        proc = subprocess.run(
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
