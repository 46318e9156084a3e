"""metrics.json says which code and libraries produced it."""

from __future__ import annotations

import json
import platform
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

import dhp_torch
from dhp_torch import evaluate, train
from dhp_torch.core import provenance

from .test_cache import TINY

SOURCE = Path(dhp_torch.__file__).resolve().parent
HAS_GIT = shutil.which("git") is not None


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


def test_versions_and_threads():
    p = provenance.provenance()
    assert p["dhp_torch"] == dhp_torch.__version__ and p["torch"] == torch.__version__
    assert p["numpy"] == np.__version__ and p["python"] == platform.python_version()
    assert p["hydra"] and p["omegaconf"] and p["torch_threads"] == torch.get_num_threads()
    json.dumps(p)  # JSON-ready


@pytest.mark.skipif(not HAS_GIT, reason="needs git")
def test_commit_and_dirty_of_a_checkout(tmp_path):
    pkg = tmp_path / "repo" / "pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    repo = pkg.parent
    _git(repo, "init", "-q")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    assert provenance.git_state(pkg) == (_git(repo, "rev-parse", "HEAD"), False)
    (pkg / "__init__.py").write_text("X = 1\n")
    assert provenance.git_state(pkg)[1] is True


@pytest.mark.skipif(not HAS_GIT, reason="needs git")
def test_not_a_checkout_is_none(tmp_path):
    assert provenance.git_state(tmp_path) == (None, None)
    # a copy inside another repository, not tracked by it (a venv inside a project): not its commit
    _git(tmp_path, "init", "-q")
    (tmp_path / "README").write_text("a project\n")
    _git(tmp_path, "add", "README")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    (tmp_path / "venv" / "pkg").mkdir(parents=True)
    (tmp_path / "venv" / "pkg" / "__init__.py").write_text("")
    assert provenance.git_state(tmp_path / "venv" / "pkg") == (None, None)


def test_no_git_never_fails(monkeypatch):
    monkeypatch.setenv("PATH", "")
    p = provenance.provenance()
    assert p["git_commit"] is None and p["git_dirty"] is None


@pytest.mark.skipif(not HAS_GIT, reason="needs git")
def test_runs_store_provenance(compose_cfg, tmp_path):
    m = train.run(compose_cfg("train", TINY), out_dir=tmp_path / "t")
    e = evaluate.run(compose_cfg("evaluate", ["controller=zero"]), out_dir=tmp_path / "e")
    for run, metrics in (("t", m), ("e", e)):
        on_disk = json.loads((tmp_path / run / "metrics.json").read_text())["provenance"]
        assert on_disk == metrics["provenance"] and on_disk["torch"] == torch.__version__
        commit, dirty = provenance.git_state(SOURCE)
        assert (on_disk["git_commit"], on_disk["git_dirty"]) == (commit, dirty)
    lqr = train.run(compose_cfg("train", ["algo=lqr"]), out_dir=tmp_path / "l")
    assert lqr["provenance"]["dhp_torch"] == dhp_torch.__version__
