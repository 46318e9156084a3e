"""A run folder, a checkpoint and a cache entry are data: reading one runs no code and writes nothing.

Each attack is a file that anyone with write access to a shared folder could leave there. It must be
refused in one line naming the key, before anything is built or written (the whole temporary tree is
compared byte for byte before and after).
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from pathlib import Path

import pytest
import torch

from dhp_torch import ConfigError, load, train
from dhp_torch.api import DHP
from dhp_torch.runs.checkpoint import MODEL_FILE, NETWORKS_FILE, load_networks, trained_controller
from dhp_torch.runs.resume import RUN_CONFIG

TINY = {
    "samples": 100,
    "iterations": 1,
    "i_max": 2,
    "states": 16,
    "rollout_steps": 16,
    "newton_steps": 1,
    "fit_iterations": 2,
    "eval_states": 4,
    "progress": False,
    "uncertainty": "none",  # certainty equivalence as given: the sized mode has tests/test_spread.py
}
TINY_CLI = [
    f"{'model' if k in ('samples', 'iterations') else 'algo' if k == 'uncertainty' else 'trainer'}.{k}={v}"
    for k, v in TINY.items()
]
TINY_CLI = [s.replace("=False", "=false") for s in TINY_CLI]
TINY_CLI += ["logger.enabled=false", "threads=1", "eval.figures=false"]


@pytest.fixture
def trained_run(tiny_run) -> Path:
    """The session's tiny Example 1 run folder (copied by every test that changes it)."""
    return tiny_run


def snapshot(root: Path) -> dict[str, str]:
    """Every entry under ``root`` (links as their target, files by content): what 'nothing written' means."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "link:" + str(p.readlink())
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[rel] = "dir"
    return out


def tamper(run: Path, dotted: str, value: object, name: str = RUN_CONFIG) -> None:
    """Set ``dotted`` (``algo.critic.init``) in the run's JSON file ``name`` to ``value``."""
    data = json.loads((run / name).read_text())
    *parents, last = dotted.split(".")
    node = data
    for key in parents:
        node = node[key]
    node[last] = value
    (run / name).write_text(json.dumps(data))


def _call(target: str, *args: object) -> dict:
    return {"_target_": target, "_args_": list(args)}


ATTACKS = {  # the review's cases, and the ways around a naive check
    "open truncates": ("algo.critic.init", lambda v: _call("builtins.open", str(v / "victim.txt"), "w")),
    "copyfile": ("algo.action.init", lambda v: _call("shutil.copyfile", str(v / "victim.txt"), str(v / "c"))),
    "symlink": ("model.net.hidden", lambda v: _call("os.symlink", str(v / "victim.txt"), str(v / "link"))),
    "makedirs": ("plant.x0", lambda v: _call("os.makedirs", str(v / "made"))),
    "torch.save": ("delay.tau", lambda v: _call("torch.save", [1], str(v / "t.pt"))),
    "numpy.save": ("algo.critic.bias", lambda v: _call("numpy.save", str(v / "n.npy"), [1])),
    "foreign plant class": ("plant._target_", lambda v: "collections.OrderedDict"),
    "own class, wrong place": ("algo._target_", lambda v: "dhp_torch.plants.DelayedLinearPlant"),
    "a delay in the critic": ("algo.critic._target_", lambda v: "dhp_torch.dynamics.delays.ConstantDelay"),
    "Hydra key without _target_": ("algo.critic._args_", lambda v: [str(v / "victim.txt"), "w"]),
    "interpolation builds a target": (
        "algo.critic.init",
        lambda v: "${oc.create:{_target_: builtins.open, _args_: [" + str(v / "victim.txt") + ", w]}}",
    ),
    "environment read": ("plant.name", lambda v: "${oc.env:HOME}"),
    "foreign f": ("plant.f", lambda v: "os:getcwd"),
    "f from the folder": ("plant.f", lambda v: "evil:f"),
    "a key that is not a name": ("algo.critic._target_ ", lambda v: "builtins.open"),
}


@pytest.mark.parametrize("attack", list(ATTACKS))
def test_load_refuses_a_tampered_run_config_and_writes_nothing(trained_run, tmp_path, attack, monkeypatch):
    where, payload = ATTACKS[attack]
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    (tmp_path / "victim.txt").write_text("precious")
    evil = f"open({str(tmp_path / 'imported')!r}, 'w').close()\ndef f(x, x_del): return x\n"
    (run / "evil.py").write_text(evil)
    monkeypatch.syspath_prepend(str(run))  # the folder's own module would be importable
    tamper(run, where, payload(tmp_path))
    before = snapshot(tmp_path)
    with pytest.raises(ConfigError) as info:
        load(run)
    assert snapshot(tmp_path) == before
    assert "\n" not in str(info.value)
    assert info.value.key.startswith(where.rpartition("._")[0] if "._" in where else where)


def test_load_names_the_trusted_way_out_and_rebuilds_own_classes(trained_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    tamper(run, "plant._target_", "dhp_torch.plants.delayed_linear.DelayedLinearPlant")  # the module's name
    assert load(run).plant.name == "example1"
    tamper(run, "plant.f", "dhp_torch.plants.nonlinearities:zero")  # dhp_torch's own function
    assert load(run).plant.name == "example1"


def test_resume_refuses_a_tampered_run_config(trained_run, tmp_path, compose_cfg):
    """resume reads run_config.json to compare (and, with the run folder alone, to rebuild)."""
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    (tmp_path / "victim.txt").write_text("precious")
    tamper(run, "algo.critic.init", _call("builtins.open", str(tmp_path / "victim.txt"), "w"))
    before = snapshot(tmp_path)
    with pytest.raises(ConfigError) as info:
        train.run(compose_cfg("train", [*TINY_CLI, "resume=true"]), out_dir=run)
    assert info.value.key == "algo.critic.init._target_"
    assert snapshot(tmp_path) == before


def _payload(run: Path, name: str = NETWORKS_FILE) -> dict:
    return torch.load(run / name, weights_only=True)


DAMAGE = {
    "huge hidden": lambda p: p["action"]["spec"].update(hidden=10**12),
    "huge members": lambda p: p["action"]["spec"].update(members=10**10),
    "negative size": lambda p: p["action"]["spec"].update(in_dim=-4),
    "size as text": lambda p: p["action"]["spec"].update(hidden="8"),
    "weights of another size": lambda p: p["action"]["state"].update(v=torch.zeros(1, 4, 3).double()),
    "NaN weights": lambda p: p["action"]["state"]["w"].fill_(float("nan")),
    "float32 weights": lambda p: p["action"]["state"].update(w=p["action"]["state"]["w"].float()),
    "a spec that is a list": lambda p: p["action"].update(spec=[1, 2]),
    "meta that is a list": lambda p: p.update(meta=[1]),
    "a damaged view": lambda p: p["meta"].update(state={"kind": "window"}),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_controller_trained_refuses_a_damaged_but_loadable_networks_pt(trained_run, tmp_path, damage):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    payload = _payload(run)
    DAMAGE[damage](payload)
    torch.save(payload, run / NETWORKS_FILE)
    from dhp_torch.dynamics.builders import make_plant

    with pytest.raises(ConfigError) as info:
        trained_controller(make_plant("example1"), run_dir=str(run))
    assert info.value.key == "controller.run_dir" and "\n" not in str(info.value)


def test_a_checkpoint_that_is_not_a_dict_is_refused(tmp_path):
    torch.save([1, 2, 3], tmp_path / NETWORKS_FILE)
    with pytest.raises(ConfigError, match="holds a list"):
        load_networks(tmp_path / NETWORKS_FILE)


def test_model_checkpoint_with_a_huge_spec_is_one_line(trained_run, tmp_path):
    payload = _payload(trained_run, MODEL_FILE)
    payload["model"]["spec"]["hidden"] = 10**12
    torch.save(payload, tmp_path / MODEL_FILE)
    with pytest.raises(ConfigError) as info:
        DHP("example1", 2, checkpoint=str(tmp_path / MODEL_FILE), **TINY)
    assert info.value.key == "model.checkpoint" and "memory" in str(info.value)


def test_a_cache_entry_with_matching_checksums_but_damaged_networks_is_trained_again(
    tmp_path, compose_cfg, caplog
):
    """Whoever can write a shared cache can rewrite its key file too: the content itself is checked."""
    overrides = [*TINY_CLI, f"train_cache={tmp_path / 'cache'}"]
    first = train.run(compose_cfg("train", overrides), out_dir=tmp_path / "first")
    (entry,) = [p for p in (tmp_path / "cache").iterdir() if p.is_dir()]
    payload = _payload(entry)
    payload["action"]["spec"]["hidden"] = 10**12
    torch.save(payload, entry / NETWORKS_FILE)
    key = json.loads((entry / "key").read_text())
    key["files"][NETWORKS_FILE] = hashlib.sha256((entry / NETWORKS_FILE).read_bytes()).hexdigest()
    (entry / "key").write_text(json.dumps(key))
    with caplog.at_level(logging.WARNING, logger="dhp_torch.runs.cache"):
        again = train.run(compose_cfg("train", overrides), out_dir=tmp_path / "again")
    assert any("discarding" in r.getMessage() and "memory" in r.getMessage() for r in caplog.records)
    assert "reused_from" not in again["training"] and again["cost"] == first["cost"]
