"""Reliability, third wave: no stale result is counted, no untrained network is used unsaid, the cache
follows content, a reused run stands alone, and every size is bounded before any work."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
import torch

from dhp_torch import ConfigError, load, train
from dhp_torch.api import DHP
from dhp_torch.runs.cache import training_key
from tests.test_reliability4_lock import held_elsewhere
from tests.test_security import TINY, TINY_CLI


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny training saved as a run folder (module scope: one training for several tests)."""
    agent = DHP("example1", 2, seed=0, **TINY).learn()
    return agent, agent.save(tmp_path_factory.mktemp("trained") / "run")


# Failed 2: the cache follows model.checkpoint's content, not its path -------------------------------
def test_the_cache_key_follows_the_checkpoint_content(trained, tmp_path, compose_cfg):
    _, run = trained
    checkpoint = tmp_path / "model.pt"
    shutil.copyfile(run / "model.pt", checkpoint)
    cfg = compose_cfg("train", [*TINY_CLI, f"model.checkpoint={checkpoint}"])
    before = training_key(cfg)
    payload = torch.load(checkpoint, weights_only=True)
    payload["model"]["state"]["w"] += 0.01  # another identified model under the same path
    torch.save(payload, checkpoint)
    assert training_key(cfg) != before


# Failed 7: a run reused from the cache is a run folder of its own -----------------------------------
def test_a_run_reused_from_the_cache_loads_and_resumes(tmp_path, compose_cfg, capsys):
    overrides = [*TINY_CLI, f"train_cache={tmp_path / 'cache'}"]
    first = train.run(compose_cfg("train", overrides), out_dir=tmp_path / "first")
    second = train.run(compose_cfg("train", overrides), out_dir=tmp_path / "second")
    assert "reused_from" in second["training"] and second["cost"] == first["cost"]
    loaded = load(tmp_path / "second")
    np.testing.assert_array_equal(
        loaded.predict([1.0, -1.0], [1.0, -1.0], unverified=True),
        load(tmp_path / "first").predict([1.0, -1.0], [1.0, -1.0], unverified=True),
    )
    again = train.run(compose_cfg("train", [*overrides, "resume=true"]), out_dir=tmp_path / "second")
    assert "already finished" in capsys.readouterr().err and again["cost"] == second["cost"]


# Failed 3: a new training into an old folder starts by marking itself incomplete ----------------------
def test_a_killed_new_training_leaves_no_earlier_result_standing(trained, tmp_path, monkeypatch):
    _, run = trained
    folder = tmp_path / "run"
    shutil.copytree(run, folder)  # a finished run of seed 0: metrics.json, networks.pt, training.json
    assert json.loads((folder / "metrics.json").read_text())["seed"] == 0

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # the process dies during the identification of the new run

    monkeypatch.setattr("dhp_torch.pipeline.identify.identify_model", killed)
    with pytest.raises(KeyboardInterrupt):
        DHP("example1", 2, seed=5, **TINY).learn(folder)
    left = {p.name for p in folder.iterdir()}
    assert not left & {"metrics.json", "trajectory.csv", "states.png", "networks.pt", "model.pt", "resume.pt"}
    assert json.loads((folder / "training.json").read_text())["status"] == "running"
    assert json.loads((folder / "run_config.json").read_text())["seed"] == 5  # the new run's, not the old


def test_two_trainings_into_one_folder_are_refused(tmp_path):
    with held_elsewhere(tmp_path / "run"):  # another process's training, as far as flock is concerned
        with pytest.raises(ConfigError) as info:
            DHP("example1", 2, seed=0, **TINY).learn(tmp_path / "run")
        assert info.value.key == "hydra.run.dir" and "another run is writing" in str(info.value)
    DHP("example1", 2, seed=0, **TINY).learn(tmp_path / "run")  # free again: trains


# Failed 5: a training stopped after iteration 0 never fitted its action network ---------------------
def test_a_training_stopped_after_iteration_0_is_evaluated_as_u0_and_says_so():
    agent = DHP("example1", 2, seed=0, **{**TINY, "i_max": 1, "true_rollout": True}).learn()
    metrics, traj = agent.evaluate(unverified=True)
    assert metrics["action_fitted"] is False and "eq. (8)" in metrics["controller_info"]["policy"]
    V_true = agent._record["history"][0]["V_true"]  # the iteration's value of u_0 = 0 on the true plant
    assert metrics["cost"] == pytest.approx(V_true, rel=1e-12)
    assert np.all(agent.predict([1.0, -1.0], [1.0, -1.0], unverified=True) == 0.0) and bool(
        (traj.u == 0).all()
    )


def test_a_fitted_action_network_is_evaluated_as_itself(trained):
    agent, _ = trained
    metrics, _ = agent.evaluate(unverified=True)
    assert metrics["action_fitted"] is True and metrics["controller_info"] == {}
    assert np.any(agent.predict([1.0, -1.0], [1.0, -1.0], unverified=True) != 0.0)


# Failed 6: evaluate() and predict() before learn() ---------------------------------------------------
@pytest.mark.parametrize("call", ["evaluate", "predict"])
def test_evaluate_and_predict_before_learn_are_errors(call):
    agent = DHP("example1", 2, seed=0, **TINY)
    with pytest.raises(RuntimeError, match=r"call learn\(\) first"):
        agent.evaluate() if call == "evaluate" else agent.predict([1.0, -1.0], [1.0, -1.0])


# Failed 8 and the Loose sizes: every size is bounded before any work, naming its own key ------------
@pytest.mark.parametrize(
    ("settings", "key"),
    [
        ({"rollout_steps": 1e30}, "trainer.rollout_steps"),  # hung
        ({"critic": {"hidden": 100_000_000}}, "algo.critic.hidden"),  # a memory traceback
        ({"model": {"net": {"hidden": 1_000_000}}}, "model.net.hidden"),
        ({"k_max": 1e30}, "model.k_max"),  # an overflow traceback
        ({"samples": 2000, "ensemble": 10_000}, "ensemble"),  # blamed model.samples
        ({"seed": 2**64 - 1, "ensemble": 2}, "seed"),  # blamed ensemble
        ({"ensemble": 1e30}, "ensemble"),
    ],
)
def test_every_size_is_bounded_in_one_line_naming_its_key(settings, key):
    settings = {**TINY, **settings}
    seed = settings.pop("seed", 0)
    with pytest.raises(ConfigError) as info:
        DHP("example1", 2, seed=seed, **settings)
    assert info.value.key == key and "\n" not in str(info.value)


# Loose: a mistyped key gets the API's advice, not Hydra's "+key" ------------------------------------
@pytest.mark.parametrize(
    ("override", "advice"),
    [
        ("trainer.i_maks=3", "did you mean trainer.i_max?"),
        ("sed=3", "did you mean seed?"),
        ("trainer.zzzq=3", "+"),
    ],
)
def test_a_mistyped_key_is_one_line_with_the_nearest_keys(compose_cfg, override, advice):
    from dhp_torch.config import hydra_error_line

    with pytest.raises(Exception) as info:
        compose_cfg("train", [override])
    line = hydra_error_line(info.value)
    assert line is not None and "\n" not in line and advice in line
    assert ("+" in line) == (advice == "+")  # Hydra's "+key" would add the typo


# Loose: every bad input is one line ------------------------------------------------------------------
def test_save_onto_a_file_is_one_line(trained, tmp_path):
    agent, _ = trained
    (tmp_path / "taken").write_text("a file")
    with pytest.raises(ConfigError, match="is a file, not a folder") as info:
        agent.save(tmp_path / "taken")
    assert info.value.key == "path" and (tmp_path / "taken").read_text() == "a file"


@pytest.mark.parametrize(
    ("x", "x_del", "words"),
    [([np.nan, 1.0], [1.0, 1.0], "non-finite"), (np.ones((2, 2, 2)), np.ones((2, 2, 2)), "(batch, 2)")],
)
def test_predict_refuses_nan_and_a_3d_state(trained, x, x_del, words):
    agent, _ = trained
    with pytest.raises(ValueError, match=re.escape(words)):
        agent.predict(x, x_del)


def test_simulate_checks_its_inputs():
    from dhp_torch import make_plant
    from dhp_torch.dynamics import simulate

    plant = make_plant("example1")
    with pytest.raises(ConfigError, match="≥ 0") as info:
        simulate(plant, lambda k, x, x_del: 0.0, 2, horizon=-1)
    assert info.value.key == "horizon"
    with pytest.raises(ConfigError, match="expected 2 entries") as info:
        simulate(plant, lambda k, x, x_del: 0.0, 2, x0=[1.0, 2.0, 3.0])
    assert info.value.key == "x0"
    with pytest.raises(ValueError, match="returned no numbers at k=0"):
        simulate(plant, lambda k, x, x_del: None, 2, horizon=3)


@pytest.mark.parametrize(
    ("action", "words"), [(None, "got None"), ([np.nan], "finite"), ([1.0, 2.0], "shape (2,)")]
)
def test_an_env_refuses_a_bad_action(action, words):
    from dhp_torch.envs import DelayedPlantEnv

    env = DelayedPlantEnv("example1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(words)):
        env.step(action)


def test_a_val_fraction_that_leaves_nothing_to_train_on_is_refused():
    with pytest.raises(ConfigError, match=r"leaves 0 of model\.samples=100") as info:
        DHP("example1", 2, **{**TINY, "val_fraction": 0.995})
    assert info.value.key == "model.val_fraction"


def test_a_numpy_seed_is_a_seed():
    agent = DHP("example1", 2, seed=np.int64(3), **TINY)
    assert agent.seed == 3 and type(agent.cfg.seed) is int


def test_a_rejected_config_leaves_no_run_folder(tmp_path, monkeypatch, capsys):
    from tests.test_bad_input import _main

    code, err, _ = _main(
        "dhp_torch.train", ["trainer.i_max=-1", f"hydra.run.dir={tmp_path / 'run'}"], monkeypatch, capsys
    )
    assert (
        code == 2 and err.startswith("error: config key 'trainer.i_max'") and not (tmp_path / "run").exists()
    )
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "metrics.json").write_text("{}")  # an earlier run's folder is left as it is
    code, _, _ = _main(
        "dhp_torch.train", ["trainer.i_max=-1", f"hydra.run.dir={tmp_path / 'old'}"], monkeypatch, capsys
    )
    assert code == 2 and (tmp_path / "old" / "metrics.json").is_file()


def test_a_run_folder_that_cannot_be_written_is_one_line(tmp_path, monkeypatch, capsys):
    import errno

    from dhp_torch.config import os_error_line
    from tests.test_bad_input import _main

    (tmp_path / "file").write_text("")
    code, err, _ = _main("dhp_torch.train", [f"hydra.run.dir={tmp_path / 'file'}"], monkeypatch, capsys)
    assert code == 2 and err.count("\n") == 1 and "cannot write" in err and "File exists" in err
    full = OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "networks.pt"))
    assert os_error_line(full).endswith("networks.pt: No space left on device")
    assert os_error_line(OSError(errno.EIO, "I/O error")) is None  # not the user's folder: a traceback


def test_evaluate_takes_threads(compose_cfg, tmp_path):
    from dhp_torch import evaluate

    metrics = evaluate.run(compose_cfg("evaluate", ["threads=1", "controller=zero"]), out_dir=tmp_path)
    assert metrics["provenance"]["torch_threads"] == 1


# Resume from the run folder alone --------------------------------------------------------------------
def test_resume_from_the_run_folder_alone_reads_its_own_config(compose_cfg, tmp_path, monkeypatch):
    from dhp_torch.runs.resume import resumed_config
    from dhp_torch.training.callbacks import LogCallback

    original = [*TINY_CLI, "seed=3", "trainer.i_max=3", "trainer.eps=0", "delay.tau=1"]
    whole = train.run(compose_cfg("train", original), out_dir=tmp_path / "whole")
    real = LogCallback.on_iteration_end

    def stop_after_one(self, trainer, rows):
        real(self, trainer, rows)
        if trainer.completed == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(LogCallback, "on_iteration_end", stop_after_one)
    with pytest.raises(KeyboardInterrupt):
        train.run(compose_cfg("train", original), out_dir=tmp_path / "run")
    monkeypatch.setattr(LogCallback, "on_iteration_end", real)
    bare = compose_cfg("train", ["resume=true", "logger.enabled=false", "threads=1"])  # no original override
    with pytest.raises(ConfigError, match="another configuration"):
        train.run(bare, out_dir=tmp_path / "run")  # what resume did without the run's own config
    cfg = resumed_config(
        bare, tmp_path / "run", explicit=["resume=true", "logger.enabled=false", "threads=1"]
    )
    resumed = train.run(cfg, out_dir=tmp_path / "run")
    assert resumed["cost"] == pytest.approx(whole["cost"], rel=1e-9) and resumed["seed"] == 3
    clashing = compose_cfg("train", ["resume=true", "seed=4"])
    with pytest.raises(ConfigError, match=r"seed \(3 → 4\)"):
        resumed_config(clashing, tmp_path / "run", explicit=["resume=true", "seed=4"])


def test_a_classical_design_into_a_used_folder_leaves_no_earlier_training(compose_cfg, tmp_path):
    """algo=lqr into a folder that held a training: the old training's files and results go first, and
    no training.json says "running" (a design trains nothing), so the report sees one complete job."""
    from dhp_torch.report import build_report

    train.run(compose_cfg("train", TINY_CLI), out_dir=tmp_path / "job")
    train.run(compose_cfg("train", ["algo=lqr"]), out_dir=tmp_path / "job")
    assert not any((tmp_path / "job" / name).exists() for name in ("training.json", "networks.pt"))
    report = build_report(tmp_path, figures=False)
    assert not report["incomplete"] and any("lqr" in key for key in report["cells"])
