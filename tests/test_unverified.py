"""A training no iterate of which passed the verification does not hand out its controller silently.

One real training that ends so: ``i_max=1`` from V_0 = 0 fits only the critic (u_0 = 0 is never
verified), so the member stops at i_max with no verified iterate. predict(), evaluate(), export and
``controller=trained`` refuse it in one line; ``unverified`` uses it and says so once.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from dhp_torch import ConfigError, load
from dhp_torch.api import DHP
from dhp_torch.core.verdict import require_verified, unverified_members
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.exporting.policy import export_agent
from dhp_torch.runs.checkpoint import trained_controller
from tests import apps
from tests.test_security import TINY


@pytest.fixture(scope="module")
def never_verified(tmp_path_factory) -> Path:
    agent = DHP("example1", 2, seed=0, **{**TINY, "i_max": 1}).learn()
    assert agent.training["status"] == "stopped_at_i_max" and not agent.training["verified"]
    return agent.save(tmp_path_factory.mktemp("unverified") / "run")


def test_predict_and_evaluate_refuse_then_use_it_when_asked(never_verified, capsys):
    agent = load(never_verified)
    x = np.array([0.5, -0.5])
    for call in (lambda **kw: agent.predict(x, x, **kw), lambda **kw: agent.evaluate(**kw)):
        with pytest.raises(ConfigError, match=r"'unverified'.*seed 0: stopped at i max") as info:
            call()
        assert "\n" not in str(info.value) and "unverified=true" in str(info.value)
    capsys.readouterr()
    u = agent.predict(x, x, unverified=True)
    agent.predict(x, x, unverified=True)
    assert u.shape == (1,)
    assert capsys.readouterr().err.count("never passed the verification") == 1  # said once
    metrics, _ = agent.evaluate(unverified=True)
    assert metrics["training"]["status"] == "stopped_at_i_max"


def test_export_and_controller_trained_refuse_it(never_verified, tmp_path):
    agent = load(never_verified)
    out = tmp_path / "p.pt"
    with pytest.raises(ConfigError, match=r"'unverified': export refused"):
        export_agent(agent, out, format="torchscript")
    assert not out.exists()
    assert export_agent(agent, out, format="torchscript", unverified=True)["path"] == str(out)
    plant = agent.plant
    with pytest.raises(ConfigError, match=r"'controller.unverified'"):
        trained_controller(plant, ConstantDelay(2), str(never_verified))
    assert trained_controller(plant, ConstantDelay(2), str(never_verified), unverified=True).name == "dhp"


def test_the_export_app_refuses_in_one_line(never_verified, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1"}
    out = tmp_path / "p.pt"
    args = [
        sys.executable,
        "-m",
        "dhp_torch.export",
        f"run={never_verified}",
        f"out={out}",
        "format=torchscript",
    ]
    done = apps.run(args, env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1 and "export refused" in lines[0], done.stderr[-1500:]
    assert not out.exists()
    # asked for, it exports, and says first what it will do and how long it usually takes (issue 37)
    done = apps.run([*args, "unverified=true"], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and out.exists(), done.stderr[-1500:]
    first = done.stderr.splitlines()[0]
    assert first.startswith("export: ") and "torchscript" in first and "usually a few seconds" in first


def test_a_switched_off_verification_is_the_users_choice():
    agent = DHP("example1", 2, seed=0, **{**TINY, "i_max": 2}, enabled=False).learn()
    assert agent.training["status"] in ("unverified", "stopped_at_i_max")
    assert agent.predict([0.5, -0.5], [0.5, -0.5]).shape == (1,)


def test_which_members_count():
    members = [
        {"seed": 3, "status": "converged", "verified": True},
        {"seed": 4, "status": "diverged", "verified": False},
        {"seed": 5, "status": "diverged", "verified": True},  # diverged later, kept a verified iterate
        {"seed": 6, "status": "unverified", "verified": False},  # verify.enabled=false
        {"seed": 7, "status": "stopped_at_i_max", "verified": False},
    ]
    training = {"members": members}
    assert unverified_members(training) == ["seed 4: diverged", "seed 7: stopped at i max"]
    assert unverified_members(training, member=0) == [] and unverified_members(training, member=4)
    assert require_verified({"members": members[:1]}, "predict()") is None
    note = require_verified(training, "predict()", unverified=True)
    assert note.startswith("warning:") and "seed 4" in note and "seed 3" not in note


def test_evaluate_run_refuses_it_unless_asked(never_verified, compose_cfg, tmp_path):
    from dhp_torch import evaluate

    given = [f"run={never_verified}", "threads=1"]
    with pytest.raises(ConfigError, match=r"'unverified': evaluate\(\) refused"):
        evaluate.run(compose_cfg("evaluate", given), out_dir=tmp_path / "a", overrides=given)
    given.append("unverified=true")
    metrics = evaluate.run(compose_cfg("evaluate", given), out_dir=tmp_path / "b", overrides=given)
    assert metrics["training"]["status"] == "stopped_at_i_max" and (tmp_path / "b" / "metrics.json").exists()
