"""train_cache: keyed on code as well as config; a damaged entry is discarded and trained again."""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from dhp_torch import train
from dhp_torch.config import CONFIG_DIR
from dhp_torch.config.schema import research_overrides
from dhp_torch.runs import cache
from dhp_torch.runs.checkpoint import load_networks

TINY = [
    "model.samples=300",
    "model.iterations=2",
    "trainer.i_max=2",
    "trainer.states=32",
    "trainer.newton_steps=2",
    "trainer.fit_iterations=3",
    "trainer.eval_states=8",
    "trainer.progress=false",
    "logger.enabled=false",
    "eval.figures=false",
    "algo.uncertainty=none",  # certainty equivalence as given: the sized mode has tests/test_spread.py
]


def _cfg(overrides: list[str]):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("train", overrides=research_overrides(overrides))
    GlobalHydra.instance().clear()
    return cfg


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> tuple[Path, dict]:
    """One tiny training stored in a cache: (the cache folder, that run's metrics)."""
    tmp = tmp_path_factory.mktemp("stored")
    metrics = train.run(_cfg([*TINY, f"train_cache={tmp / 'cache'}"]), out_dir=tmp / "first")
    return tmp / "cache", metrics


def _entry(cache_root: Path) -> Path:
    (entry,) = [p for p in cache_root.iterdir() if p.is_dir()]
    return entry


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


CORRUPTIONS = {
    "networks.pt truncated": lambda e: _truncate(e / "networks.pt"),
    "training.json truncated": lambda e: _truncate(e / "training.json"),
    "model.pt missing": lambda e: (e / "model.pt").unlink(),
    "key file missing": lambda e: (e / "key").unlink(),
    "key file garbage": lambda e: (e / "key").write_text("{not json"),
    "networks.pt replaced": lambda e: (e / "networks.pt").write_bytes(b"\x00" * 64),
}


def test_intact_entry_is_reused(stored, tmp_path):
    root, first = stored
    shutil.copytree(root, tmp_path / "cache")
    second = train.run(_cfg([*TINY, f"train_cache={tmp_path / 'cache'}"]), out_dir=tmp_path / "run")
    assert second["training"]["reused_from"] == str(_entry(tmp_path / "cache"))
    assert second["cost"] == first["cost"]


def test_a_model_ensemble_is_reused_from_the_cache(tmp_path):
    """algo.uncertainty=ensemble: the entry's networks.pt holds the model ensemble, and it loads."""
    overrides = [*TINY, "algo.uncertainty=ensemble", "algo.models=2", f"train_cache={tmp_path / 'cache'}"]
    first = train.run(_cfg(overrides), out_dir=tmp_path / "first")
    second = train.run(_cfg(overrides), out_dir=tmp_path / "second")
    assert second["training"]["reused_from"] == str(_entry(tmp_path / "cache"))
    assert second["cost"] == first["cost"]
    assert load_networks(tmp_path / "second" / "networks.pt")[0]["model"].K == 2


def test_a_phase_aware_training_is_reused_from_the_cache(tmp_path):
    """algo.phase: the reused run's controller reads the clock of the cached model's ω (it was left
    without one, and its evaluation stopped, when a sweep's jobs shared one training)."""
    overrides = [*TINY, "algo=dhp_window", "algo.phase=1", f"train_cache={tmp_path / 'cache'}"]
    first = train.run(_cfg(overrides), out_dir=tmp_path / "first")
    second = train.run(_cfg([*overrides, "delay@eval.delay=tau1"]), out_dir=tmp_path / "second")
    assert second["training"]["reused_from"] == str(_entry(tmp_path / "cache"))
    assert second["cost"] is not None and second["cost"] != first["cost"]  # another evaluation delay
    third = train.run(_cfg(overrides), out_dir=tmp_path / "third")
    assert third["cost"] == first["cost"]


@pytest.mark.parametrize("damage", list(CORRUPTIONS))
def test_damaged_entry_is_discarded_and_trained_again(stored, tmp_path, caplog, damage):
    root, first = stored
    shutil.copytree(root, tmp_path / "cache")
    CORRUPTIONS[damage](_entry(tmp_path / "cache"))
    with caplog.at_level(logging.WARNING, logger="dhp_torch.runs.cache"):
        metrics = train.run(_cfg([*TINY, f"train_cache={tmp_path / 'cache'}"]), out_dir=tmp_path / "run")
    warnings = [
        r.getMessage()
        for r in caplog.records
        if r.levelno == logging.WARNING and r.name == "dhp_torch.runs.cache"
    ]
    assert len(warnings) == 1 and "discarding" in warnings[0] and "training again" in warnings[0]
    assert "reused_from" not in metrics["training"]  # trained, not restored
    assert metrics["cost"] == first["cost"]  # the same seeded training
    nets, _ = load_networks(tmp_path / "run" / "networks.pt")  # the run's files are whole
    assert {"critic", "action"} <= set(nets) and (tmp_path / "run" / "model.pt").is_file()
    # the new entry is whole again, and the next job reuses it
    assert cache.TrainingCache(tmp_path / "cache", _cfg([*TINY]), "dhp").problem() is None
    again = train.run(_cfg([*TINY, f"train_cache={tmp_path / 'cache'}"]), out_dir=tmp_path / "again")
    assert "reused_from" in again["training"]


def test_key_changes_with_the_package_source(monkeypatch):
    cfg = _cfg(TINY)
    before = cache.training_key(cfg)
    monkeypatch.setattr(cache, "package_source_hash", lambda: "another source tree")
    assert cache.training_key(cfg) != before
    monkeypatch.undo()
    monkeypatch.setattr(cache, "VERSION", "9.9.9")
    assert cache.training_key(cfg) != before


def test_package_source_hash_sees_every_module(tmp_path):
    pkg = tmp_path / "pkg"
    shutil.copytree(Path(cache.__file__).parents[1], pkg, ignore=shutil.ignore_patterns("__pycache__"))
    h = cache.package_source_hash.__wrapped__  # uncached
    base = h(pkg)
    (pkg / "training" / "trainer.py").write_text(
        (pkg / "training" / "trainer.py").read_text() + "\n# an edit\n"
    )
    edited = h(pkg)
    (pkg / "plants" / "new_plant.py").write_text("X = 1\n")  # a new, untracked module
    assert len({base, edited, h(pkg)}) == 3


def test_key_changes_with_user_code(tmp_path, monkeypatch):
    """plant.f=module:function and a _target_ outside dhp_torch: their module's source is in the key."""
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "user_f.py").write_text("import torch\n\ndef f(x, x_del):\n    return torch.zeros_like(x)\n")
    (tmp_path / "user_plant.py").write_text(
        "from dhp_torch.plants import DelayedLinearPlant\n\nclass MyPlant(DelayedLinearPlant):\n    pass\n"
    )
    cfg = _cfg([*TINY, "plant.f=user_f:f", "plant._target_=user_plant.MyPlant"])
    k0 = cache.training_key(cfg)
    assert cache.training_key(cfg) == k0  # deterministic
    (tmp_path / "user_f.py").write_text("import torch\n\ndef f(x, x_del):\n    return 0.1 * x\n")
    k1 = cache.training_key(cfg)
    (tmp_path / "user_plant.py").write_text((tmp_path / "user_plant.py").read_text() + "    n_extra = 1\n")
    k2 = cache.training_key(cfg)
    assert len({k0, k1, k2}) == 3
    assert set(cache.user_code(dict(cfg.plant))) == {"user_f:f", "user_plant.MyPlant"}


def test_entry_folder_mode_follows_umask(tmp_path):
    old = os.umask(0o022)
    try:
        train.run(_cfg([*TINY, "seed=1", f"train_cache={tmp_path / 'cache'}"]), out_dir=tmp_path / "run")
    finally:
        os.umask(old)
    entry = _entry(tmp_path / "cache")
    assert oct(entry.stat().st_mode & 0o777) == oct(0o755)
    for f in entry.iterdir():
        assert oct(f.stat().st_mode & 0o777) == oct(0o644), f.name
    listed = json.loads((entry / "key").read_text())["files"]
    assert listed.keys() == {"networks.pt", "model.pt", "training.json"}
