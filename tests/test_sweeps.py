"""Sweeps through -m (basic and submitit_local launchers), the training cache, and the report."""

from __future__ import annotations

import json
import os
import re
import statistics
import sys
from pathlib import Path

from dhp_torch.report import build_report
from tests import apps

REPO = Path(__file__).resolve().parent.parent
TINY = [
    "ensemble=1",  # one job per seed here (the experiments train 5 seeds as one ensemble)
    "model.samples=300",
    "model.iterations=2",
    "trainer.i_max=2",
    "trainer.states=32",
    "trainer.newton_steps=2",
    "trainer.fit_iterations=3",
    "trainer.eval_states=8",
    "logger.enabled=false",
    "eval.figures=false",  # the tests read the jobs' metrics, not their figures
]


def _sweep(tmp_path: Path, *overrides: str, status: int = 0) -> Path:
    out = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "dhp_torch.train",
        "-m",
        "experiment=table1",
        *overrides,
        *TINY,
        f"hydra.sweep.dir={out}",
        f"train_cache={tmp_path / 'cache'}",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO)}  # tests.helpers for plant.f, from a clean cwd
    proc = apps.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert proc.returncode == status, proc.stderr[-3000:]
    (out / "stderr.txt").write_text(proc.stderr)
    return out


def _jobs(root: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in root.glob("*/metrics.json")]


def test_tiny_sweep_table_matches_its_runs(tmp_path):
    """2 seeds × 2 delays × DHP, with one f that makes identification fail: a real diverged run."""
    root = _sweep(
        tmp_path,
        "hydra/launcher=basic",
        "algo=dhp",
        "seed=0,1",
        "delay@eval.delay=tau1,tau2",
        "plant.f=zero,tests.helpers:nan_nonlinearity",
    )
    jobs = _jobs(root)
    assert len(jobs) == 8
    # one training per (seed, f): the other delay reused it
    assert len(list((tmp_path / "cache").glob("example1-dhp-*/key"))) == 4
    assert sum("reused_from" in j["training"] for j in jobs) == 4
    report = build_report(root, figures=False)
    assert report["settings"]["plant.f"] == ["tests.helpers:nan_nonlinearity", "zero"]
    assert len(report["rows"]) == 4  # never pooled: a row per (delay, f)
    for delay in ("tau=1", "tau=2"):
        for f in ("zero", "tests.helpers:nan_nonlinearity"):
            runs = [
                json.loads((p.parent / "metrics.json").read_text())
                for p in root.glob("*/.hydra")
                if _override(p.parent, "plant.f") == f
            ]
            runs = [j for j in runs if j["delay"] == delay]
            assert len(runs) == 2
            cell = report["cells"][f"{delay} plant.f={f}|dhp"]
            settled = [j["settling_time"] for j in runs if j["settled"]]
            assert cell["runs"] == 2 and cell["settled"] == len(settled) and cell["seeds"] == 2
            assert cell["success_rate"] == len(settled) / 2
            if f != "zero":  # identification fails: diverged runs, counted as failures
                assert all(j["diverged"] for j in runs) and cell["settled"] == 0
                continue
            assert cell["t_s_median"] == statistics.median(settled)
            assert (cell["t_s_min"], cell["t_s_max"]) == (min(settled), max(settled))
            assert cell["J_median"] == statistics.median(j["cost"] for j in runs)
    assert (root / "report" / "table.md").exists() and (root / "report" / "table.csv").exists()


def test_submitit_local_sweep(tmp_path):
    root = _sweep(
        tmp_path,
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=5",
        "algo=lqr",
        "seed=0",
        "delay@eval.delay=tau1,rand1_5",
    )
    jobs = _jobs(root)
    assert sorted(j["delay"] for j in jobs) == ["Rand[1,5]", "tau=1"]
    assert all(j["controller"] == "lqr" and j["settled"] for j in jobs)
    report = build_report(root, figures=False)
    assert report["cells"]["tau=1|lqr"]["t_s_median"] == next(
        j["settling_time"] for j in jobs if j["delay"] == "tau=1"
    )


def _override(job: Path, key: str) -> str:
    """A job's override value, unescaped (Hydra writes ``a\\:b`` for ``a:b``)."""
    listed = (job / ".hydra" / "overrides.yaml").read_text().splitlines()
    value = next(line.split("=", 1)[1] for line in listed if line.startswith(f"- {key}="))
    return re.sub(r"\\(.)", r"\1", value)


def test_a_bad_config_does_not_stop_the_sweep(tmp_path):
    """The joblib launcher of the experiments (one worker process: the test shares the cores with
    another); the bad jobs come first. Exit status 2 at the end."""
    root = _sweep(
        tmp_path,
        "algo=lqr",
        "seed=0",
        "plant.gamma2=-1,0.1",
        "delay@eval.delay=tau1,tau2",
        "hydra.launcher.n_jobs=1",
        status=2,
    )
    errors = sorted(root.glob("*/error.json"))
    assert sorted(_override(p.parent, "delay@eval.delay") for p in errors) == ["tau1", "tau2"]
    for p in errors:
        error = json.loads(p.read_text())
        assert error["key"] == "plant.gamma2" and "must be ≥ 0" in error["message"]
        assert _override(p.parent, "plant.gamma2") == "-1" and not (p.parent / "metrics.json").exists()
    assert sorted(j["delay"] for j in _jobs(root)) == ["tau=1", "tau=2"]  # the good jobs ran
    stderr = (root / "stderr.txt").read_text()
    assert "error: 2 job(s) of the sweep" in stderr and "Traceback" not in stderr


def test_every_job_has_its_own_folder(tmp_path):
    """plant.name=a/b,a_b: two folders (the first a config error), not one shared by both."""
    root = _sweep(
        tmp_path,
        "hydra/launcher=basic",
        "algo=lqr",
        "seed=0",
        "delay@eval.delay=tau1",
        "plant.name=a/b,a_b",
        status=2,
    )
    jobs = {_override(p, "plant.name"): p for p in root.iterdir() if (p / ".hydra").is_dir()}
    assert sorted(jobs) == ["a/b", "a_b"] and "a%2Fb" in jobs["a/b"].name
    assert json.loads((jobs["a/b"] / "error.json").read_text())["key"] == "plant.name"
    assert json.loads((jobs["a_b"] / "metrics.json").read_text())["plant"] == "a_b"
    assert not (jobs["a/b"] / "metrics.json").exists()


def test_an_earlier_sweeps_error_file_does_not_fail_this_one(tmp_path):
    """A job that now runs removes its old error.json; an old one elsewhere in the folder is not counted."""
    out = tmp_path / "sweep"
    for name in ("algo=lqr,plant.gamma2=0.1", "algo=lqr,plant.gamma2=-1"):
        (out / name).mkdir(parents=True)
        (out / name / "error.json").write_text('{"key": "plant.gamma2", "message": "old"}')
        os.utime(out / name / "error.json", (1e9, 1e9))  # 2001
    cmd = [sys.executable, "-m", "dhp_torch.train", "-m", "hydra/launcher=basic", "algo=lqr"]
    cmd += ["plant.gamma2=0.1", "eval.figures=false", f"hydra.sweep.dir={out}"]  # no figure in the name
    proc = apps.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not (out / "algo=lqr,plant.gamma2=0.1" / "error.json").exists()
    assert (out / "algo=lqr,plant.gamma2=0.1" / "metrics.json").exists()


def test_run_directories_name_their_folders(tmp_path):
    """evaluate -m controller.run_dir=A,B: two jobs, two folders (both refused: no networks.pt there)."""
    out = tmp_path / "sweep"
    runs = ",".join(str(tmp_path / name) for name in ("A", "B"))
    cmd = [sys.executable, "-m", "dhp_torch.evaluate", "-m", "hydra/launcher=basic", "controller=trained"]
    cmd += [f"controller.run_dir={runs}", f"hydra.sweep.dir={out}"]
    proc = apps.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-3000:]
    errors = sorted(out.glob("*/error.json"))
    assert len(errors) == 2 and all(json.loads(p.read_text())["key"] == "controller.run_dir" for p in errors)
