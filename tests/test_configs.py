"""Every file in every config group composes (Hydra compose API) and instantiates."""

from __future__ import annotations

import pytest

from dhp_torch.algorithms.base import build_controller
from dhp_torch.config import CONFIG_DIR, ConfigError
from dhp_torch.delays import build_delay
from dhp_torch.plants import build_plant


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def test_groups_are_not_empty():
    assert _options("plant") == ["example1", "example2", "reactor"]
    assert {"constant", "random", "time_varying"} <= set(_options("delay"))
    assert {"zero", "output_feedback", "lqr"} <= set(_options("controller"))


@pytest.mark.parametrize("name", _options("plant"))
def test_plant_configs(compose_cfg, name):
    plant = build_plant(compose_cfg("evaluate", [f"plant={name}"]).plant)
    assert plant.name == name and plant.x0.shape == (plant.n,)


@pytest.mark.parametrize("name", _options("delay"))
def test_delay_configs(compose_cfg, name):
    delay = build_delay(compose_cfg("evaluate", [f"delay={name}"]).delay)
    assert all(0 <= delay(k) <= delay.bound for k in range(100))


@pytest.mark.parametrize("name", _options("controller"))
@pytest.mark.parametrize("plant_name", _options("plant"))
def test_controller_configs(compose_cfg, name, plant_name):
    cfg = compose_cfg("evaluate", [f"controller={name}", f"plant={plant_name}"])
    plant = build_plant(cfg.plant)
    delay = build_delay(cfg.delay)
    if name == "trained":  # needs a training run; tests/test_train.py evaluates one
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
