"""Every file in every config group composes (Hydra compose API) and instantiates."""

from __future__ import annotations

import pytest

from dhp_torch.algorithms.base import build_controller
from dhp_torch.config import CONFIG_DIR, ConfigError
from dhp_torch.dynamics.delays import build_delay
from dhp_torch.plants import build_plant


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


RECORDED = "from_data"
"""The plant of recorded data: it needs a file (tested below and in tests/test_data.py)."""


def _equations() -> list[str]:
    return [p for p in _options("plant") if p != RECORDED]


def test_groups_are_not_empty():
    assert _options("plant") == ["example1", "example2", "from_data", "reactor"]
    assert {"constant", "random", "time_varying"} <= set(_options("delay"))
    assert {"zero", "output_feedback", "lqr"} <= set(_options("controller"))


@pytest.mark.parametrize("name", _equations())
def test_plant_configs(compose_cfg, name):
    plant = build_plant(compose_cfg("evaluate", [f"plant={name}"]).plant)
    assert plant.name == name and plant.x0.shape == (plant.n,)


def test_from_data_config(compose_cfg, tmp_path):
    """plant=from_data builds from a file; without plant.data it names the key."""
    from dhp_torch.data import record_plant, to_table, write_table
    from dhp_torch.dynamics.builders import make_delay, make_plant

    rec = record_plant(make_plant("example1"), make_delay(1), episodes=4, steps=6, seed=0)
    path = write_table(to_table(rec), tmp_path / "rec.csv")
    plant = build_plant(compose_cfg("evaluate", [f"plant={RECORDED}", f"plant.data={path}"]).plant)
    assert plant.name == RECORDED and (plant.n, plant.m) == (2, 1) and plant.x0.tolist() == rec.x[0].tolist()
    with pytest.raises(Exception, match=r"plant\.data"):
        build_plant(compose_cfg("evaluate", [f"plant={RECORDED}"]).plant)


@pytest.mark.parametrize("name", _options("delay"))
def test_delay_configs(compose_cfg, name):
    delay = build_delay(compose_cfg("evaluate", [f"delay={name}"]).delay)
    if name == "estimate":  # τ is chosen from recorded data; until then b = max
        assert delay.bound == delay.max and delay.tau is None
        delay.choose(1)
    assert all(0 <= delay(k) <= delay.bound for k in range(100))


@pytest.mark.parametrize("name", _options("controller"))
@pytest.mark.parametrize("plant_name", _equations())
def test_controller_configs(compose_cfg, name, plant_name):
    cfg = compose_cfg("evaluate", [f"controller={name}", f"plant={plant_name}"])
    plant = build_plant(cfg.plant)
    delay = build_delay(cfg.delay)
    if name in ("trained", "dual_mode"):  # need a training run (tests/test_train.py, test_terminal.py)
        with pytest.raises(ConfigError, match=r"controller\.run_dir"):
            build_controller(cfg.controller, plant, delay)
        return
    if name == "guaranteed_cost" and plant_name != "example2":
        # reactor: no eq.-(1) structure; Example 1: at F = −1, B + ΔB = 0 and the free delayed
        # loop is unstable for τ ≥ 3, so no delay-independent guarantee exists (a real answer).
        with pytest.raises(ConfigError, match="eq. \\(1\\)" if plant_name == "reactor" else "infeasible"):
            build_controller(cfg.controller, plant, delay)
        return
    ctrl = build_controller(cfg.controller, plant, delay)
    window = plant.initial_history(max(delay.bound, ctrl.history_len)).unsqueeze(0)
    assert ctrl(0, window[:, delay(0)], window).shape == (1, plant.m)


@pytest.mark.parametrize("name", _options("algo"))
def test_algo_configs(compose_cfg, tmp_path, name):
    """Every algorithm builds through train.run's own path (tiny settings)."""
    from dhp_torch import train

    tiny = [
        "model.samples=200",
        "model.iterations=1",
        "trainer.i_max=1",
        "trainer.states=16",
        "trainer.rollout_steps=16",  # ≤ states: a longer rollout is cut
        "trainer.newton_steps=2",
        "trainer.fit_iterations=2",
        "trainer.eval_states=4",
        "trainer.progress=false",
        "logger.enabled=false",
        "plant=example2",
    ]
    metrics = train.run(compose_cfg("train", [f"algo={name}", *tiny]), out_dir=tmp_path)
    assert metrics["controller"] == name.removesuffix("_window")  # dhp_window is DHP in the window view
    if name.endswith("_window"):
        assert metrics["training"]["state"]["kind"] == "window"


@pytest.mark.parametrize("group", ["model", "trainer", "logger"])
def test_single_file_groups(compose_cfg, group):
    for name in _options(group):
        cfg = compose_cfg("train", [f"{group}={name}"])
        assert cfg[group]


@pytest.mark.parametrize("name", _options("experiment"))
def test_experiment_configs(compose_cfg, name):
    cfg = compose_cfg("train", [f"experiment={name}"], return_hydra_config=True)
    params = cfg.hydra.sweeper.params
    assert cfg.ensemble == 5 and "seed" not in params and "algo" in params  # 5 seeds as one ensemble
    assert cfg.hydra.launcher._target_.endswith("JoblibLauncher")
    for algo in params["algo"].split(","):
        assert algo in _options("algo")
    key = next(k for k in ("delay@eval.delay", "delay", "plant.rho") if k in params)
    assert params[key]
    if key in ("delay@eval.delay", "delay"):
        for d in params[key].split(","):
            assert d in _options("delay")
            build_delay(compose_cfg("train", [f"delay@eval.delay={d}"]).eval.delay)


def test_slurm_launcher_config(compose_cfg):
    cfg = compose_cfg("train", ["experiment=table2", "hydra/launcher=slurm"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher") and cfg.hydra.launcher.cpus_per_task == 1
