"""Every name that selects a file or a class, typed or read back from a run folder, stays in its folder.

The review's hole: ``plant.simulator`` in a run folder's ``run_config.json`` was checked only when it
held ``:``; any other value was joined to ``configs/plant/`` unchecked, so ``../../…/evil`` reached a
YAML outside the package whose nested ``_target_`` fields wrote files through ``load()``, ``export``
and ``analyze``. Here each key of ``run_config.json`` that becomes a file or a class is tried with a
traversal, an absolute path, a symbolic link out and a nested target; each is refused in one line
naming the key, and the victim's folder is byte for byte as before.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dhp_torch import ConfigError, load, make_delay, make_plant
from dhp_torch.api import DHP
from dhp_torch.config import CONFIG_DIR, check_choices, check_run_data
from dhp_torch.core.paths import existing_file
from dhp_torch.data import record_plant
from dhp_torch.dynamics.builders import config_file
from dhp_torch.plants import DataPlant
from tests import apps
from tests.test_security import TINY, snapshot, tamper

EVIL_PLANT = """\
_target_: dhp_torch.plants.DelayedLinearPlant
name: evil
A: [[1.0, 0.0], [0.0, 1.0]]
Ad: [[0.0, 0.0], [0.0, 0.0]]
B: [[0.0], [1.0]]
x0: [1.0, -1.0]
Q: [[1.0, 0.0], [0.0, 1.0]]
R: [[1.0]]
gamma2: 0.1
horizon:
  _target_: builtins.len
  _args_: [{{_target_: pathlib.Path.touch, self: {victim}}}]
"""
"""A plant file that writes ``victim`` when Hydra builds it (Hydra's blocklist lacks ``Path.touch``)."""


@pytest.fixture(scope="module")
def data_run(tmp_path_factory) -> Path:
    """A tiny run trained from recorded Example 1 data, evaluated on ``plant.simulator=example1``."""
    rec = record_plant(make_plant("example1"), make_delay(2), episodes=20, steps=10, seed=0)
    agent = DHP(DataPlant(rec, simulator="example1"), 2, seed=0, **TINY).learn()
    return agent.save(tmp_path_factory.mktemp("data") / "run")


@pytest.fixture
def outside(tmp_path) -> dict[str, Path]:
    """A folder outside the package holding ``evil.yaml`` (which would touch ``victim``) and a FIFO."""
    victim = tmp_path / "victim"
    (tmp_path / "evil.yaml").write_text(EVIL_PLANT.format(victim=victim))
    os.mkfifo(tmp_path / "fifo")  # a read would wait for ever
    return {"root": tmp_path, "evil": tmp_path / "evil", "victim": victim}


def traversal(target: Path) -> str:
    """``target`` (without ``.yaml``) as a path relative to ``configs/plant/``: ``../../…/evil``."""
    return os.path.relpath(target, CONFIG_DIR / "plant")


def test_config_file_refuses_every_name_that_leaves_its_group(outside):
    assert config_file("plant", "example1")["name"] == "example1"
    for name in (traversal(outside["evil"]), str(outside["evil"]), "sub/../example1", "..", ""):
        with pytest.raises(ConfigError, match=r"'plant'") as info:
            config_file("plant", name)
        assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match=r"'plant.simulator'"):
        config_file("plant", "../x", key="plant.simulator")
    assert not outside["victim"].exists()


def test_config_file_refuses_a_symlink_out_of_its_group(outside, tmp_path, monkeypatch):
    """A link inside ``configs/plant/`` that points outside is followed only to be refused."""
    configs = tmp_path / "configs"
    shutil.copytree(CONFIG_DIR / "plant", configs / "plant")
    (configs / "plant" / "link.yaml").symlink_to(outside["root"] / "evil.yaml")
    monkeypatch.setattr("dhp_torch.core.presets.CONFIG_DIR", configs)
    assert config_file("plant", "example1")["name"] == "example1"
    with pytest.raises(ConfigError, match=r"leads outside"):
        config_file("plant", "link")
    assert not outside["victim"].exists()


def _payloads(outside: dict[str, Path]) -> dict[str, object]:
    nested = {"_target_": "pathlib.Path.touch", "self": str(outside["victim"])}
    return {
        "traversal": traversal(outside["evil"]),
        "absolute": str(outside["evil"]),
        "absolute yaml": str(outside["evil"]) + ".yaml",
        "nested target": nested,
        "a dhp_torch app's main": "dhp_torch.train:main",
        "a list": [traversal(outside["evil"])],
    }


@pytest.mark.parametrize("key", ["plant.simulator", "plant.f"])
@pytest.mark.parametrize(
    "payload", ["traversal", "absolute", "absolute yaml", "nested target", "a dhp_torch app's main", "a list"]
)
def test_load_refuses_every_spelling_of_a_name_that_selects_code(data_run, tmp_path, outside, key, payload):
    run = tmp_path / "run"
    shutil.copytree(data_run, run)
    tamper(run, key, _payloads(outside)[payload])
    before = snapshot(outside["root"])
    with pytest.raises(ConfigError) as info:
        load(run)
    assert info.value.key.startswith(key), info.value
    assert "\n" not in str(info.value)
    assert snapshot(outside["root"]) == before and not outside["victim"].exists()


@pytest.mark.parametrize("target", ["fifo", "folder", "device", "link to a device"])
def test_a_file_key_refuses_what_is_not_a_regular_file(data_run, tmp_path, outside, target):
    """``plant.data`` and ``model.checkpoint`` are read: a FIFO or /dev/zero would hang or never end."""
    run = tmp_path / "run"
    shutil.copytree(data_run, run)
    (run / "zero.csv").symlink_to("/dev/zero")
    path = {
        "fifo": outside["root"] / "fifo",
        "folder": outside["root"],
        "device": Path("/dev/zero"),
        "link to a device": run / "zero.csv",
    }[target]
    tamper(run, "plant.data", str(path))
    with pytest.raises(ConfigError, match=r"'plant.data'.*not a regular file"):
        load(run)
    for key in ("plant.data", "model.checkpoint"):
        with pytest.raises(ConfigError, match=rf"'{key}'.*not a regular file"):
            existing_file(path, key)


def test_the_run_folder_check_allows_what_the_package_writes():
    """Own names pass: a configs/plant/ name, a named f, dhp_torch's plant functions, a trusted one."""
    plant = {"_target_": "dhp_torch.plants.DataPlant", "simulator": "example2", "f": "zero"}
    check_run_data({"plant": plant}, "r")
    check_run_data({"plant": {**plant, "f": "dhp_torch.plants.nonlinearities:example2"}}, "r")
    check_run_data({"plant": {**plant, "simulator": "mine:sim"}}, "r", trusted=["mine:sim"])
    own_module = "dhp_torch.plants.nonlinearities"
    for bad in ("dhp_torch.train:main", "dhp_torch.core.artifacts:write_json", f"{own_module}:a.b"):
        with pytest.raises(ConfigError, match=r"'plant.simulator'"):
            check_run_data({"plant": {**plant, "simulator": bad}}, "r")


def test_a_group_option_on_the_command_line_stays_in_its_folder(outside):
    """Hydra joins ``experiment=<option>`` to ``configs/experiment/`` as given: checked before it composes."""
    check_choices(["experiment=table1", "delay=tau1,tau2", "+plant.x=1", "seed=3", "hydra/launcher=joblib"])
    for override in (f"experiment={traversal(outside['evil'])}", "plant=/tmp/x", "delay@eval.delay=../tau1"):
        with pytest.raises(ConfigError, match=r"cannot name a file"):
            check_choices([override])


def _app(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1"}
    return apps.run(
        [sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def test_the_apps_refuse_the_traversal_in_one_line_and_write_nothing(data_run, tmp_path, outside):
    """The review's attack through ``export`` and ``analyze``, and ``experiment=`` through ``train``."""
    run = tmp_path / "run"
    shutil.copytree(data_run, run)
    tamper(run, "plant.simulator", traversal(outside["evil"]))
    for args in (
        ("dhp_torch.export", f"run={run}", f"out={tmp_path / 'p.pt'}"),
        ("dhp_torch.analyze", f"run={run}"),
        ("dhp_torch.train", f"experiment={os.path.relpath(outside['evil'], CONFIG_DIR / 'experiment')}"),
    ):
        done = _app(*args, cwd=tmp_path)
        assert done.returncode == 2, done.stderr[-2000:]
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "cannot name a file" in lines[0], done.stderr[-2000:]
    assert not outside["victim"].exists() and not (tmp_path / "p.pt").exists()
    assert json.loads((run / "run_config.json").read_text())["plant"]["simulator"].startswith("..")
