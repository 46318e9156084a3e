"""python -m dhp_torch.evaluate: artifacts for every plant and classical controller, the summary line."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from dhp_torch import evaluate
from tests import apps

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
    assert rows[-1]["k"] == str(cfg.plant.horizon) and rows[-1]["tau"] == "" and rows[-1]["u_1"] == ""
    assert rows[-2]["tau"] == "2" and rows[-2]["u_1"] != ""
    assert (tmp_path / "states.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "delay.png").exists()  # τ(k) = 2 throughout: nothing to draw
    if not on_disk["diverged"]:
        assert on_disk["cost"] is not None and on_disk["steady_state_error_pct"] is not None


def test_settling_time_is_an_integer_on_disk(compose_cfg, tmp_path):
    evaluate.run(compose_cfg("evaluate", ["plant=example2", "controller=lqr"]), out_dir=tmp_path)
    text = (tmp_path / "metrics.json").read_text()
    t_s = json.loads(text)["settling_time"]
    assert type(t_s) is int and f'"settling_time": {t_s},' in text


def test_delay_figure_only_where_tau_varies(compose_cfg, tmp_path):
    cfg = compose_cfg("evaluate", ["plant=reactor", "controller=output_feedback", "delay=random"])
    evaluate.run(cfg, out_dir=tmp_path)
    assert (tmp_path / "delay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(tmp_path / "trajectory.csv") as fh:
        taus = {row["tau"] for row in csv.DictReader(fh)}
    assert taus == {"", "1", "2", "3", "4", "5"}


def test_lqr_settles_example2(compose_cfg, tmp_path):
    m = evaluate.run(compose_cfg("evaluate", ["plant=example2", "controller=lqr"]), out_dir=tmp_path)
    assert m["settled"] and m["steady_state_error_pct"] < 0.01


def test_cli_summary_line(tmp_path):
    args = ["plant=example2", "controller=lqr", "delay=constant", "delay.tau=2", f"hydra.run.dir={tmp_path}"]
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.evaluate", *args], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    line = proc.stdout.strip().splitlines()[-1]
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert line == evaluate.summary_line(m, tmp_path)
    assert line.startswith(f"example2 | lqr | eval tau=2 | t_s={m['settling_time']} e_ss=")
    assert line.endswith(f" | {tmp_path}")
    assert line in (tmp_path / "evaluate.log").read_text()  # the job's log is not empty
    assert (tmp_path / ".hydra" / "config.yaml").exists()


EVAL = {
    "plant": "example1",
    "controller": "dhp",
    "delay": "tau=3",
    "settling_time": 15,
    "steady_state_error_pct": 1.23456e-5,
    "cost": 9.01234,
    "diverged": False,
}


def test_summary_line_of_a_classical_controller():
    m = {**EVAL, "controller": "lqr", "training": None, "train_delay": None}
    assert evaluate.summary_line(m) == "example1 | lqr | eval tau=3 | t_s=15 e_ss=0.0000% J=9.0123"


@pytest.mark.parametrize(
    ("training", "status"),
    [
        ({"status": "converged", "iterations": 8}, "converged after 8 iterations"),
        ({"status": "stopped_at_i_max", "iterations": 40}, "stopped at i_max=40, not converged"),
        ({"status": "diverged", "iterations": 3, "reason": "non-finite\ncritic loss"}, None),
        (
            {"converged": True, "diverged": False, "iterations": 8},
            "converged after 8 iterations",
        ),  # no status yet
        ({"converged": False, "diverged": False, "iterations": 40}, "stopped at i_max=40, not converged"),
        (
            {"converged": False, "diverged": True, "iterations": 3, "reason": "x"},
            "diverged after 3 iterations: x",
        ),
        (
            {"status": "converged", "iterations": 8, "reused_from": "c"},
            "converged after 8 iterations (reused from cache)",
        ),
    ],
)
def test_summary_line_of_a_trained_controller(tmp_path, monkeypatch, training, status):
    monkeypatch.chdir(tmp_path)
    run_dir = tmp_path / "outputs" / "train" / "2024-01-01" / "12-00-00"
    m = {**EVAL, "training": training, "train_delay": "tau=2"}
    line = evaluate.summary_line(m, run_dir)
    status = status or "diverged after 3 iterations: non-finite critic loss"
    assert line == (
        "example1 | dhp | train tau=2 → eval tau=3 | t_s=15 e_ss=0.0000% J=9.0123 | "
        f"{status} | {Path('outputs/train/2024-01-01/12-00-00')}"
    )
    assert "\n" not in line


def test_summary_line_of_a_diverged_run():
    m = {**EVAL, "settling_time": None, "steady_state_error_pct": None, "cost": None, "diverged": True}
    line = evaluate.summary_line(m, "/elsewhere/run")
    assert line == "example1 | dhp | eval tau=3 | t_s=n/a e_ss=n/a J=n/a diverged | /elsewhere/run"
