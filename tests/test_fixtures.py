"""The session's shared trainings and composed configs (tests/conftest.py): reused only while their
content (their arguments) is unchanged, and every caller gets its own copy."""

from __future__ import annotations

import gc
import json
import sys

import torch

from dhp_torch import train
from tests import apps, conftest
from tests.test_reliability4_lock import timeless


def test_the_cache_key_follows_the_settings_the_package_code_and_the_configs(tmp_path, monkeypatch):
    (tmp_path / "package").mkdir()
    (tmp_path / "configs").mkdir()
    (tmp_path / "package" / "trainer.py").write_text("eps = 1e-3\n")
    (tmp_path / "configs" / "trainer.yaml").write_text("eps: 1e-3\n")
    monkeypatch.setattr(conftest, "PACKAGE_DIR", tmp_path / "package")
    monkeypatch.setattr(conftest, "CONFIG_DIR", tmp_path / "configs")  # beside the package, not in it
    key = conftest.content_key({"seed": 0})
    assert conftest.content_key({"seed": 0}) == key != conftest.content_key({"seed": 1})
    (tmp_path / "package" / "trainer.py").write_text("eps = 1e-4\n")  # the same file name, other code
    assert conftest.content_key({"seed": 0}) != key
    key = conftest.content_key({"seed": 0})
    (tmp_path / "configs" / "trainer.yaml").write_text("eps: 1e-4\n")  # a default the training reads
    assert conftest.content_key({"seed": 0}) != key


def test_a_cached_training_is_what_train_run_returned_and_its_folder(request, tmp_path_factory):
    overrides = ["model.samples=100", "model.iterations=1", "trainer.i_max=1", "trainer.states=32"]
    overrides += ["trainer.eval_states=4", "trainer.progress=false", "logger.enabled=false", "threads=1"]
    overrides += ["algo.uncertainty=none"]  # the fixture's cache, not the planning mode, is under test
    first, folder = conftest.cached_training(request, tmp_path_factory, overrides)
    again, other = conftest.cached_training(request, tmp_path_factory, overrides)
    assert folder != other and (folder / "metrics.json").read_bytes() == (other / "metrics.json").read_bytes()
    torch.manual_seed(0)
    fresh = train.run(conftest.compose_config("train", overrides), out_dir=folder.parent / "new")
    assert first == again and timeless(first) == timeless(fresh)  # the same numbers but wall-clock times


def test_each_caller_gets_its_own_copy(trained_copy, tiny_run):
    first, second = trained_copy(), trained_copy()
    assert first != second != tiny_run
    assert (first / "training.json").read_bytes() == (tiny_run / "training.json").read_bytes()
    (first / "training.json").write_text(json.dumps({"changed": True}))  # as a tampering test does
    assert (second / "training.json").read_bytes() == (tiny_run / "training.json").read_bytes()


def test_a_composed_config_is_the_callers_own_and_follows_its_arguments(monkeypatch, tmp_path):
    first = conftest.compose_config("train", ["plant=example2", "seed=3"])
    first.seed = 99  # as a test that edits its config does
    second = conftest.compose_config("train", ["plant=example2", "seed=3"])
    assert second.seed == 3 and second.plant.name == "example2"
    assert conftest.compose_config("train", ["plant=example2", "seed=4"]).seed == 4
    hydra = conftest.compose_config("train", ["seed=3"], return_hydra_config=True)
    monkeypatch.chdir(tmp_path)  # hydra.runtime.cwd is composed from the working folder
    moved = conftest.compose_config("train", ["seed=3"], return_hydra_config=True)
    assert moved.hydra.runtime.cwd == str(tmp_path) != hydra.hydra.runtime.cwd


def test_the_session_and_the_app_helper_keep_their_imports_out_of_the_collector():
    assert gc.get_freeze_count() > 0 and gc.get_threshold()[0] == conftest.YOUNG_GENERATION
    code = "import gc; print(gc.get_freeze_count())"
    proc = apps.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and int(proc.stdout) > 0, proc.stderr
