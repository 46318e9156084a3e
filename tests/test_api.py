"""The Python API (dhp_torch.api, docs/api.md): the docs' example, save/load, plain policies, one path."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dhp_torch import DHP, HDP, ConfigError, Controller, linear_plant, load, make_delay, make_plant, train
from dhp_torch.dynamics import simulate
from dhp_torch.runs.checkpoint import load_networks
from tests import apps
from tests.test_train import TINY as TINY_CLI

ROOT = Path(__file__).resolve().parent.parent
TINY = {  # the budget of tests/test_train.py, as agent settings
    "samples": 400,
    "iterations": 3,
    "i_max": 2,
    "states": 64,
    "newton_steps": 2,
    "fit_iterations": 5,
    "eval_states": 16,
    "progress": False,
    "uncertainty": "none",  # certainty equivalence as given: the sized mode has tests/test_spread.py
}
TINY_OVERRIDES = TINY_CLI  # the same budget as TINY above, as CLI overrides
K = torch.tensor([[-0.4, 0.4]], dtype=torch.float64)
K_DEL = torch.tensor([[0.1, -0.2]], dtype=torch.float64)


def small_f(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """A module-level f of eq. (1): a saved run records it as tests.test_api:small_f."""
    return 0.05 * torch.sin(x_del)


def first_python_block(path: Path) -> str:
    match = re.search(r"^```python\n(.*?)^```", path.read_text(), re.S | re.M)
    assert match, f"{path} has no python code block"
    return match.group(1)


def test_docs_example_runs_as_written_from_an_empty_folder(tmp_path):
    code = first_python_block(ROOT / "docs" / "api.md")
    script = tmp_path / "example.py"
    script.write_text(code)
    proc = apps.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "J = " in proc.stdout
    metrics = json.loads((tmp_path / "run_example1" / "metrics.json").read_text())
    assert metrics["plant"] == "example1" and metrics["training"]["iterations"] >= 1


def test_docs_have_a_table_of_contents_that_resolves():
    text = (ROOT / "docs" / "api.md").read_text()
    anchors = re.findall(r"\]\(#([a-z0-9-]+)\)", text)
    headings = {
        re.sub(r"[^a-z0-9 -]", "", h.lower()).replace(" ", "-") for h in re.findall(r"^## (.+)$", text, re.M)
    }
    assert anchors and set(anchors) <= headings, set(anchors) - headings


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny DHP agent trained in memory and saved (its evaluation without figures)."""
    torch.manual_seed(0)
    agent = DHP(make_plant("example1"), 2, seed=3, **TINY, **{"eval.figures": False}).learn()
    run = agent.save(tmp_path_factory.mktemp("api") / "run")
    return agent, run


def test_save_writes_the_clis_artifacts_and_load_reproduces_the_actions(trained):
    agent, run = trained
    for name in (
        "networks.pt",
        "model.pt",
        "training.json",
        "run_config.json",
        "metrics.json",
        "trajectory.csv",
    ):
        assert (run / name).is_file(), name
    assert not list(run.glob("*.png"))  # eval.figures=False
    loaded = load(run)  # no Plant object: rebuilt from run_config.json
    assert loaded.plant.name == "example1" and loaded.delay.label() == "tau=2" and loaded.seed == 3
    assert torch.equal(loaded.plant.A, agent.plant.A) and loaded.plant.F.kind == "cos"
    states = torch.Generator().manual_seed(1)
    x = (2 * torch.rand(32, 2, generator=states, dtype=torch.float64) - 1).numpy()
    x_del = (2 * torch.rand(32, 2, generator=states, dtype=torch.float64) - 1).numpy()
    u = agent.predict(x, x_del)
    assert u.shape == (32, 1) and np.abs(u).max() > 1e-3  # a controller that acts
    np.testing.assert_array_equal(loaded.predict(x, x_del), u)
    np.testing.assert_allclose(loaded.predict(x[0], x_del[0]), u[0], rtol=1e-12)  # batch 1: rounding
    np.testing.assert_array_equal(loaded.predict(np.concatenate([x, x_del], 1)), u)  # the env's observation
    # the same closed loop, and the metrics save() wrote are those evaluate() returns
    metrics, traj = agent.evaluate()
    again, traj_loaded = loaded.evaluate()
    torch.testing.assert_close(traj_loaded.x, traj.x, rtol=0, atol=0, equal_nan=True)
    on_disk = json.loads((run / "metrics.json").read_text())
    on_disk.pop("provenance")
    assert on_disk == json.loads(json.dumps(metrics)) and again["cost"] == metrics["cost"]
    assert again["training"] == metrics["training"]


def test_a_finished_training_whose_evaluation_was_killed_is_evaluated_on_resume(trained, tmp_path):
    """training.json says finished but metrics.json is missing (killed in the evaluation): resume=true
    evaluates the trained networks instead of reporting a finished run."""
    _, run = trained
    folder = shutil.copytree(run, tmp_path / "run")
    expected = json.loads((folder / "metrics.json").read_text())
    (folder / "metrics.json").unlink()
    metrics = DHP(make_plant("example1"), 2, seed=3, resume=True, **TINY).run(folder)
    assert metrics["cost"] == expected["cost"] and (folder / "metrics.json").is_file()


def test_window_view_predicts_from_the_window(tmp_path):
    agent = DHP("example1", 2, seed=0, state="window", **TINY).learn(tmp_path)  # files as the CLI's
    assert agent.view.kind == "window" and (tmp_path / "networks.pt").is_file()
    window = torch.tensor([[1.0, -1.0], [0.8, -0.5], [0.2, 0.3]], dtype=torch.float64)  # x(k), x(k−1), x(k−2)
    u = agent.predict(window.numpy())
    expected = agent.controller(0, window[2:3], window.unsqueeze(0))[0].numpy()
    np.testing.assert_array_equal(u, expected)
    np.testing.assert_array_equal(agent.predict(window.flatten().numpy()), u)  # the window env's observation
    shifted = window.clone()
    shifted[2] += 0.5
    assert not np.array_equal(agent.predict(shifted.numpy()), u)  # it reads x(k−2)
    np.testing.assert_array_equal(load(tmp_path).predict(window.numpy()), u)


def test_an_ensemble_predicts_per_member_and_loads_back(tmp_path):
    agent = HDP("example1", 2, seed=0, ensemble=2, **TINY).learn()
    x, x_del = np.array([[1.0, -1.0], [0.5, 0.2]]), np.array([[1.0, -1.0], [0.1, 0.3]])
    u = agent.predict(x, x_del, unverified=True)
    assert u.shape == (2, 2, 1) and not np.allclose(u[0], u[1])  # members of seeds 0 and 1 differ
    single = HDP("example1", 2, seed=1, **TINY).learn()  # member 1 is the run of seed 1
    np.testing.assert_allclose(u[1], single.predict(x, x_del, unverified=True), rtol=1e-9, atol=1e-12)
    loaded = load(agent.save(tmp_path / "ensemble"))
    assert type(loaded) is HDP and loaded.members == 2
    np.testing.assert_array_equal(loaded.predict(x, x_del, unverified=True), u)
    metrics, _ = loaded.evaluate(unverified=True)
    assert metrics["ensemble"] == 2 and [m["seed"] for m in metrics["members"]] == [0, 1]


class LinearLaw(Controller):
    """u = K x(k) + K_del x(k−τ(k)) as a Controller."""

    name = "linear"

    def __call__(self, k, x_del, window):
        return window[:, 0] @ K.T + x_del @ K_DEL.T


def linear_policy(k, x, x_del):
    return x @ K.T + x_del @ K_DEL.T


@pytest.mark.parametrize("delay", [2, {"a": 1, "b": 4, "seed": 5}])
def test_a_plain_policy_simulates_as_the_equivalent_controller(delay):
    plant = make_plant("example1")
    schedule = make_delay(delay, plant)
    reference = simulate(plant, LinearLaw(), schedule)
    for law in (linear_policy, lambda k, x, x_del: (x @ K.T + x_del @ K_DEL.T).numpy()):  # tensor or numpy
        traj = simulate(plant, law, delay)
        torch.testing.assert_close(traj.x, reference.x, rtol=0, atol=0)
        torch.testing.assert_close(traj.u, reference.u, rtol=0, atol=0)
    assert reference.metrics(plant)["cost"] is not None
    # a scalar u (m = 1) and a batch of histories
    scalar = simulate(plant, lambda k, x, x_del: 0.0, delay)
    torch.testing.assert_close(scalar.u, torch.zeros_like(scalar.u))
    phi = torch.randn(
        3, schedule.bound + 1, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0)
    )
    batch = simulate(plant, linear_policy, schedule, phi=phi)
    torch.testing.assert_close(batch.x, simulate(plant, LinearLaw(), schedule, phi=phi).x, rtol=0, atol=0)


def test_x0_and_history_set_the_initial_history():
    plant = make_plant("example1")
    x0 = [0.5, 0.25]
    phi = torch.tensor(x0, dtype=torch.float64).expand(1, 3, 2)
    torch.testing.assert_close(
        simulate(plant, linear_policy, 2, x0=x0).x,
        simulate(plant, linear_policy, 2, phi=phi).x,
        rtol=0,
        atol=0,
    )
    history = [[0.1, 0.2], [0.3, 0.4], [0.5, 0.25]]  # oldest first, as plant.history
    traj = simulate(plant, linear_policy, 2, history=history)
    assert traj.x[0, 0].tolist() == [0.5, 0.25]
    assert traj.x_del[0, 0].tolist() == [0.1, 0.2]  # x(0 − 2) = φ(−2), the oldest
    with pytest.raises(ValueError, match="shape"):
        simulate(plant, lambda k, x, x_del: torch.zeros(2, 2), 2)


@pytest.mark.parametrize(
    ("algo", "agent_cls", "extra", "settings"),
    [
        ("dhp", DHP, [], {}),
        ("hdp", HDP, ["algo.state=window"], {"state": "window"}),
        ("dhp", DHP, ["algo.state=window", "ensemble=2"], {"state": "window", "ensemble": 2}),
    ],
    ids=["dhp", "hdp-window", "dhp-window-ensemble"],
)
def test_cli_and_api_train_the_same_networks(compose_cfg, tmp_path, algo, agent_cls, extra, settings):
    cfg = compose_cfg("train", [f"algo={algo}", "seed=4", "logger.enabled=false", *TINY_OVERRIDES, *extra])
    cli = train.run(cfg, out_dir=tmp_path / "cli")
    agent = agent_cls("example1", 2, seed=4, **TINY, **settings).learn()
    metrics, _ = agent.evaluate(unverified=True)
    nets, meta = load_networks(tmp_path / "cli" / "networks.pt")
    assert meta["algo"] == algo
    for name in ("model", "critic", "action"):
        expected, got = nets[name].state_dict(), getattr(agent, name).state_dict()
        assert expected.keys() == got.keys()
        for key in expected:
            torch.testing.assert_close(got[key], expected[key], rtol=0, atol=0, msg=f"{name}.{key}")
    wall = ("seconds",)

    def val_mse(model: dict | list) -> float | list:  # an ensemble's identification is one per member
        return [m["val_mse"] for m in model] if isinstance(model, list) else model["val_mse"]

    assert metrics["cost"] == cli["cost"] and val_mse(metrics["model"]) == val_mse(cli["model"])
    assert {k: v for k, v in metrics["training"].items() if k not in wall} == {
        k: v for k, v in cli["training"].items() if k not in wall
    }
    from_cli = load(tmp_path / "cli")  # a CLI run directory loads as an agent
    assert type(from_cli) is agent_cls and from_cli.view.kind == agent.view.kind
    window = np.array([[1.0, -1.0], [0.5, 0.5], [0.2, -0.1]])
    if agent.view.kind == "window":
        np.testing.assert_array_equal(
            from_cli.predict(window, unverified=True), agent.predict(window, unverified=True)
        )
    else:
        x, x_del = window[0], window[2]
        np.testing.assert_array_equal(
            from_cli.predict(x, x_del, unverified=True), agent.predict(x, x_del, unverified=True)
        )
    recorded = json.loads((tmp_path / "cli" / "run_config.json").read_text())
    saved = agent.save(tmp_path / "api")
    assert json.loads((saved / "run_config.json").read_text()) == recorded  # the same configuration


@pytest.mark.parametrize(
    ("settings", "key", "text"),
    [
        ({"i_maks": 3}, "i_maks", "did you mean i_max (trainer.i_max)"),
        ({"trainer.i_maks": 3}, "trainer.i_maks", "is not a setting of the trainer"),
        ({"trainer": {"i_maks": 3}}, "trainer.i_maks", "is not a setting of the trainer"),
        ({"model": {"sample": 3}}, "model.sample", "is not a setting of the identification"),
        ({"offset": False}, "offset", "is not a setting of DHP"),  # an HDP setting
        ({"critic": {"hiden": 4}}, "algo.critic.hiden", "is not a setting"),
    ],
)
def test_a_bad_setting_key_is_a_config_error_naming_it(settings, key, text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as info:
        DHP("example1", 2, **settings)
    assert info.value.key == key and text in str(info.value)
    assert not list(tmp_path.iterdir())  # nothing written before the error


@pytest.mark.parametrize(
    ("settings", "override"),
    [
        ({"i_max": 0}, "trainer.i_max=0"),
        ({"state": "windo"}, "algo.state=windo"),
        ({"samples": -1}, "model.samples=-1"),
    ],
)
def test_a_bad_value_has_the_clis_message(compose_cfg, tmp_path, settings, override):
    with pytest.raises(ConfigError) as cli:
        train.run(compose_cfg("train", [override]), out_dir=tmp_path)
    with pytest.raises(ConfigError) as api:
        DHP("example1", 2, **settings)
    assert str(api.value) == str(cli.value)


def test_plant_from_matrices_is_checked_trained_saved_and_rebuilt(tmp_path):
    matrices = dict(A=[[0.0, 1.0], [-1.0, 1.0]], Ad=[[0.3, 0.2], [0.2, 0.3]], B=[[0.0], [1.0]])
    common = dict(H=[[0.1], [0.1]], E1=[[1.0, 1.0]], E2=[[1.0]], Ed=[[0.0, 0.0]], x0=[1.0, -1.0], gamma2=0.1)
    with pytest.raises(ConfigError) as info:
        linear_plant(**{**matrices, "Ad": [[0.3]]}, x0=[1.0, -1.0])
    assert info.value.key == "plant.Ad"
    with pytest.raises(ConfigError) as info:
        linear_plant(**matrices, x0=[1.0, -1.0], gamma2=5.0)  # γ² ≥ λ_min(Q) = 1
    assert info.value.key == "plant.gamma2"
    plant = linear_plant(**matrices, **common, f=small_f, uncertainty={"kind": "cos"}, name="custom")
    assert plant.config["f"] == "tests.test_api:small_f"
    agent = DHP(plant, 2, seed=0, **TINY).learn()
    run = agent.save(tmp_path / "custom")
    with pytest.raises(ConfigError, match=r"trust=\['tests.test_api:small_f'\]") as info:
        load(run)  # a run folder is data: its user code is imported only when trusted
    assert info.value.key == "plant.f"
    loaded = load(run, trust=["tests.test_api:small_f"])
    batch = [torch.randn(8, 2, dtype=torch.float64), torch.randn(8, 2, dtype=torch.float64)]
    u, k = torch.randn(8, 1, dtype=torch.float64), torch.arange(8)
    torch.testing.assert_close(loaded.plant.step(*batch, u, k), plant.step(*batch, u, k), rtol=0, atol=0)
    # a lambda f cannot be rebuilt: load says so, and takes the plant
    lam = linear_plant(**matrices, **common, f=lambda x, x_del: 0.05 * torch.sin(x_del), name="custom2")
    run = DHP(lam, 2, seed=0, **TINY).learn().save(tmp_path / "lambda")
    with pytest.raises(ConfigError, match=r"plant=…"):
        load(run)
    assert load(run, plant=lam).plant is lam


def test_import_is_cheap_and_selects_no_backend():
    code = (
        "import sys, dhp_torch\n"
        "names = ('hydra', 'omegaconf', 'matplotlib', 'gymnasium', 'tensorboard')\n"
        "heavy = [m for m in names if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "import matplotlib\n"
        "before = matplotlib.rcParams._get_backend_or_none()\n"
        "from dhp_torch import DHP, simulate\n"
        "import dhp_torch.analysis.figures, dhp_torch.train, dhp_torch.evaluate\n"
        "import dhp_torch.analyze, dhp_torch.export\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        # the apps start without what they import on first use (a figure, an LMI, TensorBoard, an LQR)
        "late = ('matplotlib.figure', 'cvxpy', 'torch.utils.tensorboard', 'control', 'scipy', 'pandas')\n"
        "loaded = [m for m in late if m in sys.modules]\n"
        "assert not loaded, loaded\n"
        "after = matplotlib.rcParams._get_backend_or_none()\n"
        "assert after == before, (before, after)\n"
        "assert callable(simulate) and DHP.__module__ == 'dhp_torch.api'\n"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k != "MPLBACKEND"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
