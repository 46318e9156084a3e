"""python -m dhp_torch.evaluate: artifacts for every plant and classical controller."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from dhp_torch import evaluate

KEYS = {"settling_time", "steady_state_error_pct", "cost", "diverged", "horizon"}


@pytest.mark.parametrize("plant", ["example1", "example2", "reactor"])
@pytest.mark.parametrize("controller", ["zero", "output_feedback", "lqr"])
def test_evaluate_writes_artifacts(compose_cfg, tmp_path, plant, controller):
    cfg = compose_cfg("evaluate", [f"plant={plant}", f"controller={controller}"])
    metrics = evaluate.run(cfg, out_dir=tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert KEYS <= set(on_disk) and on_disk == json.loads(json.dumps(metrics))
    assert on_disk["horizon"] == cfg.plant.horizon
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    n = len(cfg.plant.x0)
    assert list(rows[0]) == ["k", "tau", *(f"x_{i + 1}" for i in range(n)), "u_1"]
    assert len(rows) == cfg.plant.horizon + 1 and rows[0]["tau"] == "2"
    assert float(rows[0]["x_1"]) == cfg.plant.x0[0]
    for png in ("states.png", "delay.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    if not on_disk["diverged"]:
        assert on_disk["cost"] is not None and on_disk["steady_state_error_pct"] is not None


def test_lqr_settles_example2(compose_cfg, tmp_path):
    m = evaluate.run(compose_cfg("evaluate", ["plant=example2", "controller=lqr"]), out_dir=tmp_path)
    assert m["settled"] and m["steady_state_error_pct"] < 0.01


def test_cli_summary_line(tmp_path):
    args = ["plant=example2", "controller=lqr", "delay=constant", "delay.tau=2", f"hydra.run.dir={tmp_path}"]
    proc = subprocess.run(
        [sys.executable, "-m", "dhp_torch.evaluate", *args], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().startswith("example2 | lqr | tau=2 | t_s=")
    assert (tmp_path / "metrics.json").exists() and (tmp_path / ".hydra" / "config.yaml").exists()
