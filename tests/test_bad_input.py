"""A user's mistake fails before any simulation with one clear line naming the key."""

from __future__ import annotations

import subprocess
import sys

import pytest
from hydra.errors import MissingConfigException

from dhp_torch import evaluate
from dhp_torch.config import ConfigError

CASES = [
    # (overrides, key named in the error, a word of what is allowed)
    (["delay.tau=-1"], "delay.tau", "≥ 0"),
    (["delay=random", "delay.b=-1", "delay.a=0"], "delay.b", "≥ 0"),
    (["delay=random", "delay.a=6", "delay.b=5"], "delay.a", "≤ delay.b"),
    (["delay=time_varying", "delay.a=5", "delay.b=2"], "delay.a", "≤ delay.b"),
    (["delay.unit=hours"], "delay.unit", "allowed: steps, time"),
    (["plant.B=[[1.0, 0.0]]"], "plant.B", "expected 2×any"),
    (["plant.Ad=[[1.0]]"], "plant.Ad", "expected 2×2"),
    (["plant.E1=[[1.0, 1.0]]"], "plant.E1", "expected 3×2"),
    (["plant.x0=[1.0]"], "plant.x0", "expected 2 entries"),
    (["plant.Q=[[1.0, 0.0], [0.0, -1.0]]"], "plant.Q", "positive definite"),
    (["plant.R=[[0.0]]"], "plant.R", "positive definite"),
    (["plant.horizon=0"], "plant.horizon", "≥ 1"),
    (["plant.gamma2=-0.1"], "plant.gamma2", "≥ 0"),
    (["plant=reactor", "plant.rho=-0.1"], "plant.rho", "≥ 0"),
    (["plant.history=[[1.0, -1.0], [1.0, -1.0]]"], "plant.history", "b+1=3"),
    (["plant.uncertainty.kind=tan"], "plant.uncertainty.kind", "allowed: cos, sin"),
    (["plant.f=cubic"], "plant.f", "allowed: zero, example2"),
    (["+plant.Aq=1"], "plant.Aq", "is not a setting"),
    (["controller=output_feedback", "controller.outputs=[5]"], "controller.outputs", "0…1"),
    (["controller=lqr", "controller.tau=-1"], "controller.tau", "≥ 0"),
    (["plant.gamma2=2.0"], "plant.gamma2", "Q − γ²I"),
]


@pytest.mark.parametrize(("overrides", "key", "allowed"), CASES, ids=[c[1] + ":" + c[0][-1] for c in CASES])
def test_bad_value_names_its_key(compose_cfg, tmp_path, overrides, key, allowed):
    cfg = compose_cfg("evaluate", overrides)
    with pytest.raises(ConfigError) as info:
        evaluate.run(cfg, out_dir=tmp_path)
    assert info.value.key == key
    assert allowed in str(info.value)
    assert "\n" not in str(info.value)
    assert not list(tmp_path.iterdir())  # nothing simulated, nothing written


def test_unknown_group_option_lists_the_allowed_ones(compose_cfg):
    with pytest.raises(MissingConfigException, match="plant/exampel1") as info:
        compose_cfg("evaluate", ["plant=exampel1"])
    assert "example1" in str(info.value.options)


def test_cli_prints_one_line_and_exits_2(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "dhp_torch.evaluate", "delay.tau=-3", f"hydra.run.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: config key 'delay.tau': must be ≥ 0, got -3"
