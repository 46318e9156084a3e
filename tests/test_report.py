"""python -m dhp_torch.report on synthetic job directories with known metrics (no training)."""

from __future__ import annotations

import csv
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from dhp_torch.core.labels import DUAL_MODE_CHOICE
from dhp_torch.report import build_report, convergence_curves, find_jobs, load_job, main, row_key
from dhp_torch.report.records import SAMPLES_AND_CLOCK, SAMPLES_CLOCK_AND_DELAY

CHOSEN = "(h chosen on the reported plant)"

TARGET = {
    "dhp": "dhp_torch.algorithms.dhp.DHP",
    "hdp": "dhp_torch.algorithms.hdp.HDP",
    "output_feedback": "dhp_torch.algorithms.classical.OutputFeedback",
    "lqr": "dhp_torch.algorithms.classical.AugmentedLQR",
    "clairvoyant": "dhp_torch.analysis.clairvoyant.Clairvoyant",
    "stochastic_lqr": "dhp_torch.algorithms.stochastic_lqr.StochasticLQR",
}


def tables(root, out=None, **kwargs):
    """build_report without the PNG figures, for the tests of the tables and cells (rendering the
    figures is most of a report's time; the figures' own tests call build_report)."""
    return build_report(root, out, figures=False, **kwargs)


def delay_cfg(label: str) -> dict:
    if label.startswith("tau="):
        return {"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": int(label[4:]), "unit": "steps"}
    a, b = label[5:-1].split(",")
    return {
        "_target_": "dhp_torch.dynamics.delays.RandomDelay",
        "a": int(a),
        "b": int(b),
        "seed": 0,
        "unit": "steps",
    }


def write_hydra(
    job: Path,
    controller: str,
    delay: str,
    seed: int,
    plant: str = "example1",
    rho=None,
    overrides=(),
    algo: dict | None = None,
    plant_cfg: dict | None = None,
    ensemble: int | None = None,
) -> None:
    """A .hydra/ folder as Hydra writes it: the composed config (training delay τ=2) and overrides.

    ``algo`` adds keys to the algo config (a ``critic`` makes it a trained one), ``plant_cfg`` to the
    plant config (its matrices), ``ensemble`` sets the members a training job trains."""
    (job / ".hydra").mkdir(parents=True)
    plant_cfg = {"name": plant, "dt": 0.05 if plant == "reactor" else None, **(plant_cfg or {})}
    if rho is not None:
        plant_cfg["rho"] = rho
    cfg = {
        "plant": plant_cfg,
        "delay": delay_cfg("tau=2"),
        "eval": {"delay": delay_cfg(delay)},
        "algo": {"_target_": TARGET[controller], **(algo or {})},
        "seed": seed,
        **({"ensemble": ensemble} if ensemble is not None else {}),
    }
    (job / ".hydra" / "config.yaml").write_text(json.dumps(cfg))  # JSON is YAML
    listed = [f"algo={controller}", f"seed={seed}", *overrides]
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in listed))


def write_job(
    root: Path,
    controller: str,
    delay: str,
    seed: int,
    t_s: float | None,
    e_ss: float | None = 0.0,
    J: float | None = 1.0,
    diverged: bool = False,
    plant: str = "example1",
    rho: float | None = None,
    history: list[dict] | None = None,
    overrides: tuple[str, ...] = (),
    algo: dict | None = None,
    plant_cfg: dict | None = None,
    **extra,
) -> Path:
    """A finished job: .hydra/, metrics.json, trajectory.csv and (for dhp/hdp) training.json."""
    job = root / ",".join((controller, delay, f"rho={rho}", f"seed={seed}", *overrides)).replace("/", "_")
    write_hydra(job, controller, delay, seed, plant, rho, overrides, algo=algo, plant_cfg=plant_cfg)
    plant_info = {"name": plant, "n": 2, "m": 1, "dt": None, **({"rho": rho} if rho is not None else {})}
    metrics = {
        "settling_time": t_s,
        "steady_state_error_pct": None if diverged else e_ss,
        "cost": None if diverged else J,
        "diverged": diverged,
        "settled": t_s is not None and not diverged,
        "horizon": 10,
        "plant": plant,
        "controller": controller,
        "delay": delay,
        "plant_info": plant_info,
        "seed": seed,
        **extra,
    }
    if controller in ("dhp", "hdp"):  # before metrics.json, as a run writes them
        hist = history or [{"i": i, "V_model": 3.0 - i, "V_true": 4.0 - i} for i in range(3)]
        (job / "training.json").write_text(json.dumps({"algo": controller, "history": hist}))
    (job / "metrics.json").write_text(json.dumps(metrics))
    taus = [seed % 3 + 1] * 10 if delay.startswith("Rand[") else [int(delay[4:])] * 10
    lines = ["k,tau,x_1,x_2,u_1"]
    lines += [f"{k},{taus[k]},{0.5**k},{-(0.5**k)},{-0.1 * k}" for k in range(10)] + ["10,,0.0,0.0,"]
    (job / "trajectory.csv").write_text("\n".join(lines) + "\n")
    return job


@pytest.fixture
def example1(tmp_path: Path) -> Path:
    """dhp at τ=1, τ=2 (with a diverged and a crashed run) and Rand[1,5]; hdp at Rand[1,5] never settles."""
    root = tmp_path / "multirun"
    write_job(root, "dhp", "tau=1", 0, t_s=20, e_ss=0.1, J=2.0)
    write_job(root, "dhp", "tau=1", 1, t_s=26, e_ss=0.3, J=4.0)
    write_job(root, "dhp", "tau=2", 0, t_s=30, e_ss=0.2, J=3.0)
    write_job(root, "dhp", "tau=2", 1, t_s=None, e_ss=5.0, J=9.0)
    write_job(root, "dhp", "tau=2", 2, t_s=None, diverged=True)
    write_hydra(root / "crashed", "dhp", "tau=2", 3)
    write_job(root, "dhp", "Rand[1,5]", 0, t_s=63, e_ss=0.4, J=5.0)
    write_job(root, "hdp", "Rand[1,5]", 0, t_s=None, e_ss=7.0, J=8.0)
    write_job(root, "hdp", "Rand[1,5]", 1, t_s=None, e_ss=9.0, J=10.0)
    return root


def md_cell(md: str, row: str, column: str) -> str:
    """The entry of a Markdown table at (row, column header)."""
    lines = [line for line in md.splitlines() if line.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    for line in lines[1:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == row:
            return cells[header.index(column)]
    raise KeyError(row)


def test_cells_match_metrics(example1, tmp_path):
    report = tables(example1, tmp_path / "out")
    assert report["jobs"] == 9 and report["rows"] == ["tau=1", "tau=2", "Rand[1,5]"]
    assert report["controllers"] == ["dhp", "hdp"]
    c = report["cells"]["tau=1|dhp"]
    assert (c["runs"], c["settled"], c["success_rate"], c["seeds"]) == (2, 2, 1.0, 2)
    assert (c["t_s_median"], c["t_s_min"], c["t_s_max"]) == (23.0, 20.0, 26.0)
    assert c["e_ss_median"] == pytest.approx(0.2) and c["J_median"] == 3.0
    # tau=2: one settled, one not settled, one diverged, one crashed: all four are runs
    c = report["cells"]["tau=2|dhp"]
    assert (c["runs"], c["settled"], c["success_rate"]) == (4, 1, 0.25)
    assert (c["t_s_median"], c["t_s_min"], c["t_s_max"]) == (30.0, 30.0, 30.0)
    assert c["e_ss_median"] == 2.6 and c["J_median"] == 6.0  # the two non-diverged runs
    assert report["failed"] == [str(example1 / "crashed")]
    md = (tmp_path / "out" / "table.md").read_text()
    assert md_cell(md, "tau=1", "dhp t_s") == "23 (20–26)"
    assert md_cell(md, "tau=2", "dhp success") == "1/4"
    assert md_cell(md, "tau=1", "dhp J") == "3"
    assert "## Failed jobs" in md and "`crashed`: tau=2, dhp" in md
    with open(tmp_path / "out" / "table.csv") as fh:
        rows = {(r["row"], r["controller"]): r for r in csv.DictReader(fh)}
    assert rows["tau=1", "dhp"]["t_s_median"] == "23.0" and rows["tau=2", "dhp"]["settled"] == "1"
    assert rows["Rand[1,5]", "hdp"]["t_s_median"] == ""


def test_no_settled_run_shows_dash(example1, tmp_path):
    tables(example1, tmp_path / "out")
    md = (tmp_path / "out" / "table.md").read_text()
    assert md_cell(md, "Rand[1,5]", "hdp t_s") == "—"
    assert md_cell(md, "Rand[1,5]", "hdp success") == "0/2"
    assert md_cell(md, "Rand[1,5]", "hdp e_ss %") == "8"  # median over non-diverged runs still shown
    assert md_cell(md, "tau=1", "hdp t_s") == ""  # no hdp job at τ=1


def test_paper_values_for_example1(example1, tmp_path):
    report = tables(example1, tmp_path / "out")
    assert report["paper"] == "table1"
    c = report["cells"]["tau=2|dhp"]
    assert (c["paper_t_s"], c["paper_e_ss"]) == (24, 0.0)
    assert report["cells"]["Rand[1,5]|hdp"]["paper_t_s"] == "—"
    md = (tmp_path / "out" / "table.md").read_text()
    assert md_cell(md, "tau=2", "dhp paper t_s / e_ss") == "24 / 0"
    assert md_cell(md, "Rand[1,5]", "dhp paper t_s / e_ss") == "63 / 0.37"
    none = tables(example1, tmp_path / "none", paper="none")
    assert none["paper"] is None and none["cells"]["tau=2|dhp"]["paper_t_s"] is None
    assert "paper" not in (tmp_path / "none" / "table.md").read_text().split("## Failed")[0].split("| row")[1]


def test_rows_by_rho(tmp_path):
    root = tmp_path / "reactor"
    for rho, t_s in ((0.3, None), (0.1, 25), (0.2, 33)):
        write_job(root, "dhp", "tau=2", 0, t_s=t_s, plant="reactor", rho=rho)
        write_job(root, "output_feedback", "tau=2", 0, t_s=50, plant="reactor", rho=rho)
    write_hydra(root / "crashed", "dhp", "tau=2", 1, plant="reactor", rho=0.2)
    report = build_report(root)
    assert report["rows"] == ["ρ=0.1", "ρ=0.2", "ρ=0.3"] and report["paper"] == "table3"
    assert report["controllers"] == ["dhp", "output_feedback"]
    c = report["cells"]["ρ=0.2|dhp"]
    assert (c["runs"], c["settled"], c["t_s_median"], c["paper_t_s"]) == (2, 1, 33.0, 31)
    assert report["cells"]["ρ=0.3|output_feedback"]["paper_t_s"] == "—"
    assert (root / "report" / "table.md").exists() and (root / "report" / "states_rho0.1.png").exists()
    by_delay = build_report(root, tmp_path / "by_delay", rows="delay")  # ρ still splits the rows
    assert by_delay["rows"] == ["tau=2 ρ=0.1", "tau=2 ρ=0.2", "tau=2 ρ=0.3"]
    c = by_delay["cells"]["tau=2 ρ=0.2|dhp"]
    assert (c["runs"], c["settled"], c["paper_t_s"]) == (2, 1, 31)


def test_several_plants_are_never_pooled(tmp_path):
    root = tmp_path / "runs"
    write_job(root / "a", "dhp", "tau=2", 0, t_s=20, plant="example1")
    write_job(root / "b", "dhp", "tau=2", 0, t_s=30, plant="example2")
    report = build_report(root)
    assert report["rows"] == ["example1 tau=2", "example2 tau=2"] and report["paper"] is None
    assert report["cells"]["example2 tau=2|dhp"]["t_s_median"] == 30.0
    assert (root / "report" / "states_example2_tau2.png").exists()


def test_unrecoverable_crash_is_unknown(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=1", 0, t_s=20)
    (root / "broken" / ".hydra").mkdir(parents=True)
    (root / "broken" / ".hydra" / "config.yaml").write_text("{not: [yaml")
    report = tables(root)
    assert report["rows"] == ["tau=1", "unknown"]
    c = report["cells"]["unknown|unknown"]
    assert (c["runs"], c["settled"]) == (1, 0)
    md = (root / "report" / "table.md").read_text()
    assert "`broken`: unknown, unknown" in md and md_cell(md, "unknown", "unknown success") == "0/1"


def test_crashed_setting_recovered_from_hydra(tmp_path):
    job = tmp_path / "job"
    write_hydra(job, "hdp", "Rand[4,8]", 7, plant="example2")
    j = load_job(job)
    assert (j.controller, j.delay, j.seed, j.plant, j.metrics) == ("hdp", "Rand[4,8]", 7, "example2", None)
    cfg = {
        "plant": {"name": "reactor", "dt": 0.05},
        "delay": {**delay_cfg("tau=2"), "unit": "time", "tau": 0.1},  # 0.1 / dt = 2 steps
        "eval": {"delay": None},  # null: the training delay
        "controller": {"_target_": "dhp_torch.algorithms.classical.AugmentedLQR"},
    }
    (job / ".hydra" / "config.yaml").write_text(json.dumps(cfg))
    j = load_job(job)
    assert (j.controller, j.delay, j.seed) == ("lqr", "tau=2", 7)  # seed from overrides.yaml


def test_row_order():
    rows = ["Rand[1,5]", "unknown", "tau=10", "sin[1,4]", "tau=2"]
    assert sorted(rows, key=row_key) == ["tau=2", "tau=10", "Rand[1,5]", "sin[1,4]", "unknown"]
    assert sorted(["ρ=0.5", "ρ=0.1", "ρ=0.25"], key=row_key) == ["ρ=0.1", "ρ=0.25", "ρ=0.5"]


def test_convergence_median_over_seeds_counts_shared_training_once(tmp_path):
    root = tmp_path / "runs"
    h0 = [{"i": i, "V_model": v, "V_true": None} for i, v in enumerate([3.0, 2.0, 1.0])]
    h1 = [{"i": i, "V_model": v, "V_true": None} for i, v in enumerate([5.0, 4.0])]
    write_job(root, "dhp", "tau=1", 0, t_s=20, history=h0)
    write_job(root, "dhp", "tau=2", 0, t_s=20, history=h0)  # evaluated elsewhere, same training
    write_job(root, "dhp", "tau=1", 1, t_s=20, history=h1)
    curves = convergence_curves([load_job(p) for p in find_jobs(root)])
    assert list(curves) == ["dhp V_model"]  # V_true is all null: no series
    np.testing.assert_allclose(curves["dhp V_model"], [4.0, 3.0, 1.0])
    h2 = [{"i": 0, "V_model": 10.0, "V_true": 1.0}]  # same seed, another training (another ρ)
    write_job(root, "dhp", "tau=1", 0, t_s=20, rho=0.3, history=h2)
    curves = convergence_curves([load_job(p) for p in find_jobs(root)])
    assert list(curves) == ["dhp V_model", "dhp ρ=0.3 V_model", "dhp ρ=0.3 V_true"]  # never pooled
    np.testing.assert_allclose(curves["dhp V_model"], [4.0, 3.0, 1.0])
    np.testing.assert_allclose(curves["dhp ρ=0.3 V_true"], [1.0])
    h3 = [{"i": 0, "V_model": 6.0, "V_true": 2.0}, {"i": 1, "V_model": 5.0, "V_true": 1.0}]
    write_job(root / "more", "dhp", "tau=1", 1, t_s=20, rho=0.3, history=h3)
    curves = convergence_curves([load_job(p) for p in find_jobs(root)])
    np.testing.assert_allclose(curves["dhp ρ=0.3 V_true"], [1.5, 1.0])  # at i, the runs reaching i


def test_cli_writes_table_and_figures(example1, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(example1), "--out", str(out)]) == 0
    assert "9 jobs (1 failed)" in capsys.readouterr().out
    pngs = {"states_tau2.png", "states_Rand1-5.png", "cost.png", "delay_draw.png", "convergence.png"}
    assert {name for name, _ in build_report(example1, tmp_path / "again")["figures"]} == pngs
    md = (out / "report.md").read_text()
    for name in pngs:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({name})" in md
    assert (out / "table.csv").exists() and f"`{example1}`" in md
    assert "t_s median (min–max), success k/n, e_ss median %, J median" in (out / "table.md").read_text()
    # a second report into the default folder ignores the first one's output
    assert main([str(example1)]) == 0 and build_report(example1)["jobs"] == 9


def test_cli_takes_key_value_as_the_other_apps(example1, tmp_path, capsys):
    out = tmp_path / "kv"
    assert main([f"root={example1}", f"out={out}", "rows=delay", "paper=none", "figures=false"]) == 0
    assert f"→ {out / 'report.md'}" in capsys.readouterr().out and (out / "table.csv").exists()
    assert not list(out.glob("*.png")) and "![" not in (out / "report.md").read_text()
    with pytest.raises(SystemExit) as refused:  # argparse's one line and exit 2, as for rows=…
        main([f"root={example1}", f"out={tmp_path / 'y'}", "figures=no"])
    assert refused.value.code == 2 and "--figures: invalid choice: 'no'" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()
    assert main([f"root={example1}", f"out={tmp_path / 'x'}", "colour=red"]) == 2
    err = capsys.readouterr().err
    allowed = "allowed: root, out, rows, paper, figures (key=value)"
    assert err == f"error: config key 'colour': is not a setting of report; {allowed}\n"
    assert not (tmp_path / "x").exists()


def test_one_report_path_pattern_in_the_readme_the_guide_and_the_help(capsys):
    from dhp_torch.report.cli import PATTERN

    docs = Path(__file__).resolve().parents[1]
    shown = {
        page: re.findall(
            r"python -m dhp_torch\.report (?:root=)?(outputs/multirun/table1/\S+)", (docs / page).read_text()
        )
        for page in ("README.md", "docs/sweeps.md")  # the sweeps section moved out of the guide
    }
    with pytest.raises(SystemExit):
        main(["--help"])
    shown["--help"] = re.findall(r"report root=(outputs/multirun/table1/\S+)", capsys.readouterr().out)
    expected = PATTERN.replace("<experiment>", "table1")
    assert all(found == [expected] for found in shown.values()), shown
    sweep = (docs / "configs/experiment/table1.yaml").read_text()  # where the sweeps are written
    assert "dir: outputs/multirun/table1/${now:%Y-%m-%d_%H-%M-%S}/table1" in sweep


def test_cli_errors(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "no job directories" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(tmp_path), "--rows", "seed"])
    with pytest.raises(ValueError, match="--paper"):
        tables(tmp_path, paper="table9")


# ------------------------------------------------------------------ grouping by every swept override
def test_a_swept_setting_is_never_pooled(tmp_path):
    """-m algo=lqr plant.gamma2=0.05,0.5 is two rows, not one median of both."""
    root = tmp_path / "runs"
    write_job(root, "lqr", "tau=2", 0, t_s=12, J=7.54, overrides=("plant.gamma2=0.05",))
    write_job(root, "lqr", "tau=2", 0, t_s=12, J=1.26, overrides=("plant.gamma2=0.5",))
    report = tables(root)
    assert report["rows"] == ["tau=2 plant.gamma2=0.05", "tau=2 plant.gamma2=0.5"]
    assert report["cells"]["tau=2 plant.gamma2=0.05|lqr"]["J_median"] == 7.54
    assert report["cells"]["tau=2 plant.gamma2=0.5|lqr"]["J_median"] == 1.26
    assert report["settings"] == {"plant.gamma2": ["0.05", "0.5"]}
    md = (root / "report" / "table.md").read_text()
    assert md_cell(md, "tau=2 plant.gamma2=0.5", "lqr J") == "1.26" and "`plant.gamma2`: 0.05, 0.5" in md


def test_new_keys_need_no_new_code(tmp_path):
    """Keys the package does not know yet split rows; they read in the row name, sorted naturally."""
    root = tmp_path / "runs"
    for seed in (0, 1):
        for state in ("current", "window"):
            for sampling in ("box", "trajectory", "mixed"):
                o = (f"algo.state={state}", f"trainer.sampling={sampling}", "algo.uncertainty=10")
                write_job(root, "dhp", "tau=2", seed, t_s=20 + seed, overrides=o)
        write_job(root, "dhp", "tau=2", seed, t_s=40, overrides=("algo.state=current", "algo.uncertainty=9"))
    report = tables(root)
    assert len(report["rows"]) == 7 and all(c["runs"] == 2 for c in report["cells"].values())
    assert report["rows"][0] == "tau=2 algo.state=current algo.uncertainty=9 trainer.sampling=(default)"
    assert "tau=2 algo.state=window algo.uncertainty=10 trainer.sampling=mixed" in report["rows"]
    c = report["cells"]["tau=2 algo.state=current algo.uncertainty=9 trainer.sampling=(default)|dhp"]
    assert (c["t_s_median"], c["seeds"]) == (40.0, 2)


def test_keys_that_cannot_change_a_result_do_not_split(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=2", 0, t_s=20, overrides=("threads=1", "trainer.progress=false"))
    write_job(root, "dhp", "tau=2", 1, t_s=30, overrides=("threads=2", "logger.enabled=false"))
    write_job(root, "dhp", "tau=2", 2, t_s=40, overrides=("train_cache=/c", "hydra/launcher=basic"))
    write_job(root, "dhp", "tau=2", 3, t_s=50, overrides=("++eval.figures=false",))
    report = tables(root)
    assert report["rows"] == ["tau=2"] and report["cells"]["tau=2|dhp"]["runs"] == 4


def test_paper_only_where_the_protocol_is_the_papers(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=2", 0, t_s=20, overrides=("experiment=table1",))
    write_job(root, "dhp", "tau=2", 0, t_s=21, overrides=("trainer.i_max=2",))  # not the paper's training
    write_job(root, "dhp", "tau=1", 0, t_s=22, overrides=("experiment=mine",))  # who knows what it sets
    write_job(root, "hdp", "tau=1", 0, t_s=23, train_delay="tau=3")  # trained at τ = 3
    write_job(root, "hdp", "tau=2", 0, t_s=24, train_delay="tau=2")
    write_job(root, "hdp", "tau=3", 0, t_s=25, train_delay="tau=2")  # the paper has no τ = 3 row
    report = tables(root)
    paper = {k: c["paper_t_s"] for k, c in report["cells"].items()}
    assert report["paper"] == "table1" and paper == {
        "tau=1 experiment=(default) trainer.i_max=(default)|hdp": None,
        "tau=1 experiment=mine trainer.i_max=(default)|dhp": None,
        "tau=2 experiment=(default) trainer.i_max=(default)|hdp": 40,
        "tau=2 experiment=(default) trainer.i_max=2|dhp": None,
        "tau=2 experiment=table1 trainer.i_max=(default)|dhp": 24,
        "tau=3 experiment=(default) trainer.i_max=(default)|hdp": None,
    }
    md = (root / "report" / "table.md").read_text()
    assert md_cell(md, "tau=2 experiment=(default) trainer.i_max=2", "dhp paper t_s / e_ss") == ""
    assert md_cell(md, "tau=2 experiment=table1 trainer.i_max=(default)", "dhp paper t_s / e_ss") == "24 / 0"


def test_rows_compare_controllers_in_one_setting(tmp_path):
    """algo=dhp,lqr × plant.gamma2: a row per γ², holding both controllers."""
    root = tmp_path / "runs"
    for g in ("0.05", "0.5"):
        for c in ("dhp", "lqr"):
            write_job(root, c, "tau=2", 0, t_s=10, overrides=(f"plant.gamma2={g}",))
    report = tables(root)
    assert report["rows"] == ["tau=2 plant.gamma2=0.05", "tau=2 plant.gamma2=0.5"]
    assert len(report["cells"]) == 4 and report["controllers"] == ["dhp", "lqr"]
    # a setting only one controller ran with is its own row, not beside the other's default
    root = tmp_path / "mixed"
    write_job(root, "dhp", "tau=2", 0, t_s=10, overrides=("trainer.i_max=2",))
    write_job(root, "lqr", "tau=2", 0, t_s=10)
    assert tables(root)["rows"] == ["tau=2 trainer.i_max=2", "tau=2 trainer.i_max=(default)"]


def test_paper_for_the_reactor_needs_tau2(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=2", 0, t_s=30, plant="reactor", rho=0.2, overrides=("plant.rho=0.2",))
    write_job(root, "dhp", "tau=3", 0, t_s=30, plant="reactor", rho=0.1, overrides=("plant.rho=0.1",))
    cells = tables(root, rows="rho")["cells"]
    assert cells["ρ=0.2|dhp"]["paper_t_s"] == 31 and cells["ρ=0.1|dhp"]["paper_t_s"] is None


def test_invalid_config_is_listed_not_failed(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "lqr", "tau=2", 0, t_s=12, overrides=("plant.gamma2=0.1",))
    bad = root / "bad"
    write_hydra(bad, "lqr", "tau=2", 0, overrides=("plant.gamma2=-1",))
    message = "config key 'plant.gamma2': must be ≥ 0.0, got -1.0"
    (bad / "error.json").write_text(json.dumps({"key": "plant.gamma2", "message": message}))
    report = tables(root)
    assert report["invalid"] == [str(bad)] and report["failed"] == []
    assert report["rows"] == ["tau=2"] and report["cells"]["tau=2|lqr"]["runs"] == 1  # in no cell
    md = (root / "report" / "table.md").read_text()
    assert "## Invalid config" in md and f"- `bad`: {message}" in md and "## Failed jobs" not in md
    assert "2 jobs (0 failed, 1 invalid config)" in md


def test_seed_ensemble_members_are_runs(tmp_path):
    """metrics.json of an ensemble job: members beside the setting; each member is one seed's run."""
    root = tmp_path / "runs"
    job = write_job(root, "dhp", "tau=2", 0, t_s=None)
    metrics = json.loads((job / "metrics.json").read_text())
    metrics.pop("seed")
    metrics["members"] = [
        {"seed": 0, "settling_time": 14, "steady_state_error_pct": 0.0, "cost": 9.0, "diverged": False,
         "settled": True},
        {"seed": 1, "settling_time": 20, "steady_state_error_pct": 0.1, "cost": 11.0, "diverged": False,
         "settled": True},
        {"seed": 2, "settling_time": None, "steady_state_error_pct": None, "cost": None, "diverged": True,
         "settled": False},
    ]  # fmt: skip
    (job / "metrics.json").write_text(json.dumps(metrics))
    write_job(root, "dhp", "tau=2", 3, t_s=16, J=10.0)  # a single run of another seed, beside it
    c = tables(root)["cells"]["tau=2|dhp"]
    assert (c["runs"], c["settled"], c["seeds"]) == (4, 3, 4)
    assert (c["t_s_median"], c["t_s_min"], c["t_s_max"], c["J_median"]) == (16.0, 14.0, 20.0, 10.0)


def test_figure_titles_say_what_was_aggregated(example1, tmp_path, monkeypatch):
    from matplotlib.ticker import MaxNLocator

    from dhp_torch.report import figures as report_module

    seen = {}
    real = report_module.save_figure

    def spy(fig, path):
        ax = fig.axes[0]
        locator = ax.xaxis.get_major_locator()
        integer = isinstance(locator, MaxNLocator) and locator._integer
        seen[Path(path).name] = (fig.get_suptitle() or ax.get_title() or ax.get_title(loc="left"), integer)
        return real(fig, path)

    monkeypatch.setattr(report_module, "save_figure", spy)
    report = build_report(example1, tmp_path / "out")
    assert seen["states_tau2.png"][0] == "example1, tau=2: one run per controller"
    captions = dict(report["figures"])
    assert "dhp seed 0 of 4" in captions["states_tau2.png"]  # the crashed seed 3 is a run too
    # dhp trained with seeds 0, 1 (τ=1), 0, 1, 2 (τ=2): the τ=1 and τ=2 histories are one training
    assert "median and range over 2–3 members per panel" in seen["convergence.png"][0]
    assert "over its 1–4 runs" in captions["cost.png"]
    assert all(integer for name, (_, integer) in seen.items() if name != "cost.png"), seen


def test_checkpoint_names_cannot_lead_a_figure_out(compose_cfg, tmp_path):
    """A crafted networks.pt (meta.algo='dhp/../../x') evaluated, then reported: every file stays inside."""
    from dhp_torch import evaluate
    from dhp_torch.models.networks import ActionNet
    from dhp_torch.runs.checkpoint import save_networks

    run = tmp_path / "crafted"
    save_networks(
        run / "networks.pt", action=ActionNet(4, 1, 4), meta={"algo": "dhp/../../x", "plant": "example1"}
    )
    sweep = tmp_path / "a" / "b" / "sweep"
    cfg = compose_cfg("evaluate", ["controller=trained", f"controller.run_dir={run}"])
    metrics = evaluate.run(cfg, out_dir=sweep / "job")
    assert metrics["controller"] == "dhp/../../x"
    before = {p for p in tmp_path.rglob("*")}
    report = build_report(sweep)
    created = {p for p in tmp_path.rglob("*")} - before
    assert created and all((sweep / "report") in p.parents or p == sweep / "report" for p in created)
    assert any(name.startswith("states_") for name, _ in report["figures"])


def test_damaged_files_are_failures_not_tracebacks(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=2", 0, t_s=20)
    for name, text in (("list", "[1, 2]"), ("truncated", '{"settling_time": 1')):
        job = write_job(root / name, "dhp", "tau=2", 1, t_s=20)
        (job / "metrics.json").write_text(text)
    (root / "refused").mkdir()
    (root / "refused" / "error.json").write_text("{half")
    report = tables(root)
    assert len(report["failed"]) == 2 and report["invalid"] == [str(root / "refused")]
    assert report["cells"]["tau=2|dhp"]["runs"] == 3 and report["cells"]["tau=2|dhp"]["settled"] == 1


# ------------------------------------------------------------------ honest tables: every run counts
def write_ensemble(root: Path, controller: str, delay: str, runs: list[tuple], **kwargs) -> Path:
    """An ensemble job whose members are ``runs``: (J, outcome) with outcome "settled", "unsettled"
    (bounded but not settled: a failure with a finite cost) or "diverged"; seeds 0, 1, …"""
    job = write_job(root, controller, delay, 0, t_s=None, **kwargs)
    metrics = json.loads((job / "metrics.json").read_text())
    metrics["members"] = [
        {"seed": i, "settling_time": 10 + i if how == "settled" else None, "steady_state_error_pct": 0.0,
         "cost": None if how == "diverged" else J, "diverged": how == "diverged", "settled": how == "settled"}
        for i, (J, how) in enumerate(runs)
    ]  # fmt: skip
    (job / "metrics.json").write_text(json.dumps(metrics))
    return job


def test_failures_count_as_infinite_cost(tmp_path):
    """IQM and median over ALL runs, a failure as +∞: the mean of the middle runs, by hand."""
    root = tmp_path / "runs"
    # tau=1: one diverged of five: sorted J = 1, 2, 3, 4, ∞; IQM cuts ⌊5/4⌋ = 1 each end: (2+3+4)/3
    write_ensemble(root, "dhp", "tau=1", [(4.0, "settled"), (1.0, "settled"), (None, "diverged"),
                                          (3.0, "settled"), (2.0, "settled")])  # fmt: skip
    # tau=2: two failures of five (one merely unsettled, with a finite cost 0.5): 1, 2, 3, ∞, ∞ → IQM ∞
    write_ensemble(root, "dhp", "tau=2", [(1.0, "settled"), (0.5, "unsettled"), (None, "diverged"),
                                          (3.0, "settled"), (2.0, "settled")])  # fmt: skip
    write_job(root, "lqr", "tau=2", 0, t_s=12, J=7.0)
    report = tables(root)
    c = report["cells"]["tau=1|dhp"]
    assert (c["n"], c["success"], c["success_rate"]) == (5, 4, 0.8)
    assert c["J_iqm"] == pytest.approx(3.0) and c["J_median_all"] == 3.0
    assert c["J_iqm_lo"] <= c["J_iqm"] <= c["J_iqm_hi"] and c["J_iqm_hi"] == np.inf  # resamples with 2 ∞
    assert c["J_median"] == 2.5  # the old statistic over the non-diverged runs, kept beside
    c = report["cells"]["tau=2|dhp"]
    assert (c["n"], c["success"], c["settled"]) == (5, 3, 3)
    assert c["J_iqm"] == np.inf and c["J_median_all"] == 3.0  # the unsettled 0.5 counts as ∞
    assert report["cells"]["tau=2|lqr"]["J_iqm_lo"] is None  # one run: no interval, its value
    md = (root / "report" / "table.md").read_text()
    assert md_cell(md, "tau=2", "dhp J") == "3" and md_cell(md, "tau=2", "dhp success") == "3/5"
    assert "| tau=1 | dhp | samples of the plant only | 4/5 | 3 [" in md and ", ∞] | 3 |" in md
    assert "| tau=2 | lqr | nominal A, Ad, B | 1/1 | 7 | 7 |" in md and "counts as J = +∞" in md
    with open(root / "report" / "table.csv") as fh:
        rows = {(r["row"], r["controller"]): r for r in csv.DictReader(fh)}
    assert {"J_iqm", "J_iqm_lo", "J_iqm_hi", "J_median_all", "success", "n"} <= set(rows["tau=1", "dhp"])
    assert rows["tau=2", "dhp"]["J_iqm"] == "inf" and rows["tau=2", "lqr"]["J_iqm_lo"] == ""
    again = tables(root, tmp_path / "again")  # seeded bootstrap: the same interval twice
    assert again["cells"]["tau=1|dhp"]["J_iqm_lo"] == report["cells"]["tau=1|dhp"]["J_iqm_lo"]


def test_bootstrap_interval_brackets_the_iqm():
    from dhp_torch.report.stats import iqm, iqm_interval

    x = np.array([3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0])
    assert iqm(x) == pytest.approx((2 + 3 + 4 + 5) / 4)  # sorted 1 1 2 3 4 5 6 9, middle four
    low, high = iqm_interval(x)
    assert 1.0 <= low < iqm(x) < high <= 9.0
    assert iqm_interval(np.array([2.0, 2.0, 2.0])) == (2.0, 2.0) and iqm_interval(x[:2]) is None


def test_gap_to_the_clairvoyant_bound_of_the_same_plant_and_delay(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "clairvoyant", "tau=2", 0, t_s=9, J=2.0)
    write_job(root, "clairvoyant", "tau=1", 0, t_s=8, J=1.0)  # another delay: another bound
    write_ensemble(root, "dhp", "tau=2", [(2.2, "settled"), (3.0, "settled"), (4.0, "settled"),
                                          (None, "diverged")])  # fmt: skip
    write_job(root, "dhp", "tau=1", 0, t_s=10, J=1.5)
    # a run elsewhere in the folder (another experiment) is compared with the same bound
    write_job(root / "other", "lqr", "tau=2", 0, t_s=12, J=2.5, overrides=("experiment=mine",))
    # a second, poorer bound there (fewer restarts): J* is the least cost found for that plant and delay
    write_job(root / "other", "clairvoyant", "tau=2", 0, t_s=9, J=2.4, overrides=("experiment=mine",))
    cells = tables(root)["cells"]
    c = cells["tau=2 experiment=(default)|dhp"]
    assert c["J_star"] == 2.0 and c["gap_values"] == pytest.approx([0.1, 0.5, 1.0, np.inf])
    assert c["gap_iqm"] == pytest.approx(0.75) and c["gap_median_all"] == pytest.approx(0.75)
    assert cells["tau=1 experiment=(default)|dhp"]["gap_median_all"] == pytest.approx(0.5)
    assert cells["tau=2 experiment=mine|lqr"]["gap_median_all"] == pytest.approx(0.25)
    assert cells["tau=2 experiment=(default)|clairvoyant"]["gap_median_all"] == 0.0
    assert cells["tau=2 experiment=mine|clairvoyant"]["gap_median_all"] == pytest.approx(0.2)
    md = (root / "report" / "table.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| tau=2 | dhp experiment=(default) |"))
    assert line.split(" | ")[-1] == "75 % |"
    bound = next(
        x for x in md.splitlines() if x.startswith("| tau=2 | clairvoyant bound J* (knows F(k), f, τ(k))")
    )
    assert "everything, incl. F(k), f, τ(k)" in bound


def test_comparators_say_what_they_know_and_stochastic_lqr_sits_beside_expected(tmp_path):
    root = tmp_path / "runs"
    trained = {"critic": {"hidden": 8}}
    write_job(root, "dhp", "tau=2", 0, t_s=20, algo={**trained, "uncertainty": "none"})
    write_job(root, "dhp", "tau=2", 0, t_s=21, algo={**trained, "uncertainty": "expected"},
              overrides=("algo.uncertainty=expected",))  # fmt: skip
    for law in ("uniform", "arcsine"):
        write_job(root, "stochastic_lqr", "tau=2", 0, t_s=15, algo={"distribution": law},
                  overrides=(f"algo.distribution={law}",))  # fmt: skip
    write_job(root, "lqr", "tau=2", 0, t_s=12)
    tables(root)
    md = (root / "report" / "table.md").read_text().split("## Cost over all runs")[1]
    lines = [x.split(" | ")[1:3] for x in md.splitlines() if x.startswith("| tau=2 |")]
    assert lines == [
        ["dhp algo.distribution=(default) algo.uncertainty=(default)", "samples of the plant only"],
        ["dhp algo.distribution=(default) algo.uncertainty=expected", "samples + H, E (+ law of F)"],
        ["stochastic_lqr (arcsine) algo.distribution=arcsine algo.uncertainty=(default)",
         "nominal A, Ad, B + H, E + law of F"],
        ["stochastic_lqr (uniform) algo.distribution=uniform algo.uncertainty=(default)",
         "nominal A, Ad, B + H, E + law of F"],
        ["lqr algo.distribution=(default) algo.uncertainty=(default)", "nominal A, Ad, B"],
    ]  # fmt: skip


def test_a_phase_aware_controller_says_it_knows_the_steps(tmp_path):
    """algo.phase ≥ 1 reads the step k: its row of "what each controller knows" is its own, beside the
    phase-blind row of the same algorithm (which knows samples only)."""
    root = tmp_path / "runs"
    trained = {"critic": {"hidden": 8}}
    write_job(root, "dhp", "tau=2", 0, t_s=20, algo={**trained, "phase": 0})
    write_job(root, "dhp", "tau=2", 0, t_s=13, algo={**trained, "phase": 3}, overrides=("algo.phase=3",))
    tables(root)
    md = (root / "report" / "table.md").read_text().split("## Cost over all runs")[1]
    lines = [x.split(" | ")[1:3] for x in md.splitlines() if x.startswith("| tau=2 |")]
    assert lines == [
        ["dhp algo.phase=(default)", "samples of the plant only"],
        ["dhp algo.phase=3", SAMPLES_AND_CLOCK],
    ]
    page = (root / "report" / "report.md").read_text().split("## What each controller knows")[1]
    assert "| dhp | samples of the plant only |" in page
    assert f"| dhp, algo.phase=3 {CHOSEN} | {SAMPLES_AND_CLOCK} |" in page


def test_a_run_that_sized_its_clock_says_it_knows_the_steps(tmp_path):
    """The default (algo.phase and algo.uncertainty null in .hydra/) records what it ran in
    run_config.json: a run that chose the clock knows the steps k and has a row of its own, one that kept
    the spread knows the samples only; without run_config.json a job reads as .hydra/ says."""
    root = tmp_path / "runs"
    sized = {"critic": {"hidden": 8}, "uncertainty": None}
    ran = {
        "clock": {**sized, "uncertainty": "none", "phase": 2},
        "spread": {**sized, "uncertainty": "ensemble"},
    }
    for seed, algo in enumerate(ran.values()):
        job = write_job(root, "dhp", "tau=2", seed, t_s=13, algo=sized, overrides=(f"model.samples={seed}",))
        (job / "run_config.json").write_text(json.dumps({"algo": algo}))
    write_job(root, "dhp", "tau=2", 2, t_s=13, algo=sized, overrides=("model.samples=2",))
    tables(root)
    page = (root / "report" / "report.md").read_text().split("## What each controller knows")[1]
    assert f"| dhp, phase h=2 (sized: the samples show a period of F(k)) | {SAMPLES_AND_CLOCK} |" in page
    assert "| dhp, ensemble | samples of the plant only |" in page
    assert "| dhp | samples of the plant only |" in page


def test_a_controller_scheduled_on_the_delay_says_it_knows_the_delay(tmp_path):
    """algo.action.per_delay=true reads τ(k) at run time: a row of its own in "what each controller knows",
    with the phase or without it."""
    root = tmp_path / "runs"
    phased = {"critic": {"hidden": 8}, "phase": 3}
    write_job(root, "dhp", "tau=2", 0, t_s=13, algo=phased, overrides=("algo.phase=3",))
    scheduled = {**phased, "action": {"hidden": 8, "per_delay": True}}
    write_job(
        root,
        "dhp",
        "tau=2",
        0,
        t_s=12,
        algo=scheduled,
        overrides=("algo.phase=3", "algo.action.per_delay=true"),
    )
    blind = {"critic": {"hidden": 8}, "phase": 0, "action": {"per_delay": True}}
    write_job(root, "dhp", "tau=2", 0, t_s=14, algo=blind, overrides=("algo.action.per_delay=true",))
    tables(root)
    page = (root / "report" / "report.md").read_text().split("## What each controller knows")[1]
    assert f"| dhp, algo.phase=3 {CHOSEN} | {SAMPLES_AND_CLOCK} |" in page
    both = SAMPLES_CLOCK_AND_DELAY
    assert f"| dhp, algo.phase=3 {CHOSEN}, algo.action.per_delay=true | {both} |" in page
    assert "| dhp, algo.action.per_delay=true | samples + τ(k) at run time |" in page


def test_a_dual_mode_evaluation_has_a_row_of_its_own_in_what_it_knows(tmp_path):
    """A trained run evaluated with eval.dual_mode is the action plus its model's local law: its own row
    of "what each controller knows" (samples only), beside the action's."""
    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=2", 0, t_s=20)
    job = write_job(root, "dhp", "tau=2", 0, t_s=12, overrides=("eval.dual_mode.weight=10",))
    metrics = json.loads((job / "metrics.json").read_text())
    (job / "metrics.json").write_text(json.dumps({**metrics, "controller": "dual_mode"}))
    tables(root)
    page = (root / "report" / "report.md").read_text().split("## What each controller knows")[1]
    assert "| dhp | samples of the plant only |" in page
    assert f"| dhp, eval.dual_mode | samples of the plant only ({DUAL_MODE_CHOICE}) |" in page


def test_unfinished_training_is_incomplete_never_a_success(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=2", 0, t_s=20)
    # still running (or killed): .hydra/ and training.json, no metrics.json; an ensemble of 3
    running = root / "running"
    write_hydra(running, "dhp", "tau=2", 1, algo={"critic": {}}, ensemble=3)
    members = [{"seed": s, "status": "running", "iterations": 2} for s in (1, 2, 3)]
    (running / "training.json").write_text(json.dumps({"status": "running", "members": members}))
    report = tables(root)
    assert report["incomplete"] == [str(running)] and report["failed"] == []
    c = report["cells"]["tau=2|dhp"]
    assert (c["n"], c["success"], c["incomplete"], c["J_median_all"]) == (4, 1, 3, np.inf)
    md = (root / "report" / "table.md").read_text()
    assert "## Incomplete jobs" in md and "- `running`: tau=2, dhp: training.json but no metrics.json" in md
    assert md_cell(md, "tau=2", "dhp success") == "1/4, 3 incomplete"


def test_stale_metrics_are_incomplete_a_copied_folder_is_not(tmp_path):
    root = tmp_path / "runs"
    record = {"seed": 0, "status": "converged", "iterations": 5}
    stale = write_job(root / "resumed", "dhp", "tau=2", 0, t_s=20, training={**record, "iterations": 3})
    copied = write_job(root / "copied", "dhp", "tau=2", 0, t_s=20, training=record)
    for job in (stale, copied):  # training.json rewritten after the evaluation (resume; cp -r)
        (job / "training.json").write_text(json.dumps(record))
        os.utime(job / "metrics.json", ns=(1_000_000_000, 1_000_000_000))
    report = tables(root)
    assert report["incomplete"] == [str(stale)]
    assert report["cells"]["tau=2|dhp"]["success"] == 1 and report["cells"]["tau=2|dhp"]["n"] == 2


def test_an_interrupted_member_is_incomplete_its_siblings_count(tmp_path):
    root = tmp_path / "runs"
    training = {"status": "converged", "members": [{"seed": 0, "status": "converged"},
                                                   {"seed": 1, "status": "interrupted"}]}  # fmt: skip
    write_ensemble(root, "dhp", "tau=2", [(1.0, "settled"), (1.0, "settled")], training=training)
    report = tables(root)
    c = report["cells"]["tau=2|dhp"]
    assert (c["n"], c["success"], c["incomplete"], c["settled"]) == (2, 1, 1, 1)
    assert len(report["incomplete"]) == 1


def test_a_stray_metrics_file_is_not_a_job(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "lqr", "tau=2", 0, t_s=12)
    (root / "notes").mkdir()
    (root / "notes" / "metrics.json").write_text(json.dumps({"cost": 1}))
    report = tables(root)
    assert report["jobs"] == 1 and report["rows"] == ["tau=2"] and report["controllers"] == ["lqr"]


def test_same_named_plants_with_different_matrices_are_not_pooled(tmp_path):
    root = tmp_path / "runs"
    for folder, A in (("a", [[0.5]]), ("b", [[0.9]]), ("c", [[0.9]])):
        write_job(root / folder, "dhp", "tau=2", 0, t_s=20, plant="mine", plant_cfg={"A": A})
    report = tables(root)
    assert len(report["rows"]) == 2 and all(r.startswith("mine [") for r in report["rows"])
    assert sorted(c["runs"] for c in report["cells"].values()) == [1, 2]
    one = tmp_path / "one"  # a single plant of that name: no hash in the row
    write_job(one, "dhp", "tau=2", 0, t_s=20, plant="mine", plant_cfg={"A": [[0.5]]})
    assert tables(one)["rows"] == ["tau=2"]


def test_a_crashed_ensemble_job_fails_every_member(tmp_path):
    root = tmp_path / "runs"
    write_job(root, "lqr", "tau=2", 0, t_s=12)
    write_hydra(root / "crashed", "dhp", "tau=2", 0, algo={"critic": {}}, ensemble=3)  # no training.json
    c = tables(root)["cells"]["tau=2|dhp"]
    assert (c["n"], c["success"], c["seeds"], c["incomplete"]) == (3, 0, 3, 0)


def test_convergence_of_an_ensemble_job_is_drawn_from_every_member(tmp_path):
    """An ensemble's training.json keeps each member's history under ``members`` (its top level is the
    ensemble's verdict): the curve is the median over the members, not member 0's."""
    root = tmp_path / "runs"
    job = write_job(root, "dhp", "tau=1", 0, t_s=20)
    members = [
        {"seed": s, "status": "converged", "history": [{"i": 0, "V_model": v, "V_true": None}]}
        for s, v in enumerate([1.0, 2.0, 9.0])
    ]
    (job / "training.json").write_text(json.dumps({"algo": "dhp", "status": "converged", "members": members}))
    (job / "metrics.json").write_text((job / "metrics.json").read_text())  # written last, as a run does
    curves = convergence_curves([load_job(p) for p in find_jobs(root)])
    np.testing.assert_allclose(curves["dhp V_model"], [2.0])


# ------------------------------------------------------------------ report.md: compact tables, figures
def _sweep_fixture(root: Path) -> None:
    """Two sweeps (experiment=a, b) of five evaluation delays: the paper's critic and the window
    critic with an uncertainty mode, 5 seeds each (one fails at τ=4; IQM ≠ median), and an LQR."""
    delays = ["tau=1", "tau=2", "tau=3", "tau=4", "Rand[1,5]"]
    override = {"tau=1": "tau1", "tau=2": "tau2", "tau=3": "tau3", "tau=4": "tau4", "Rand[1,5]": "rand1_5"}
    for d in delays:
        for seed in range(5):
            failed = d == "tau=4" and seed == 4
            for algo, mode, sweep in (("dhp", "none", "a"), ("dhp_window", "worst_case", "b")):
                given = (f"delay@eval.delay={override[d]}", f"experiment={sweep}", f"algo.uncertainty={mode}")
                state = "window" if algo == "dhp_window" else "current"
                write_job(
                    root / sweep, "dhp", d, seed, t_s=None if failed else 10 + seed, J=5.0 + seed**2,
                    overrides=given, algo={"critic": {}, "state": state, "uncertainty": mode},
                )  # fmt: skip
        write_job(
            root / "a",
            "lqr",
            d,
            0,
            t_s=12,
            J=9.0,
            overrides=(f"delay@eval.delay={override[d]}", "experiment=a"),
        )


def test_compact_tables_fit_a_120_column_screen_and_keep_the_trust_aggregates(tmp_path):
    from dhp_torch.report.page import WIDTH, compact_tables

    root = tmp_path / "runs"
    _sweep_fixture(root)
    md = compact_tables(_cells(root)[1])  # what report.md shows, without drawing its figures
    tables = [line for line in md.splitlines() if line.startswith("|")]
    assert tables and max(map(len, tables)) <= WIDTH == 120
    assert "### a" in md and "### b" in md  # one table per sweep
    # a row per method, named by its critic view (never plain "dhp" for the window critic); what every
    # trained row of a sweep shares (its uncertainty mode, its training delay) is said once, in the header
    assert any(line.startswith("| dhp/window | 5/5 ") for line in tables)
    assert any(line.startswith("| dhp | 5/5 ") for line in tables)
    assert "every trained row uncertainty=worst_case, trained tau=2" in md
    # success k/n, the IQM over all runs (a failure as ∞) and its 95 % interval, in one cell
    values = [5.0, 6.0, 9.0, 14.0, float("inf")]
    from dhp_torch.report.stats import iqm, iqm_interval

    lo, hi = iqm_interval(np.array(values))
    expected = f"4/5 {iqm(np.array(values)):.2f} [{lo:.2f},{'∞' if math.isinf(hi) else f'{hi:.2f}'}]"
    assert md_cell_in(md, "a", "dhp", "tau=4") == expected
    assert md_cell_in(md, "a", "lqr", "tau=1") == "1/1 9"
    assert "every trained row trained tau=2" in md and "tau=2 |" not in md.replace("| tau=2 |", "")


def test_a_setting_every_trained_row_shares_is_in_the_header_and_one_that_varies_in_the_rows(tmp_path):
    """A sweep whose every run reads x(k−τ(k)) says so once (the comparison says what each side knows);
    a setting that varies within a sweep names the rows instead, and is not claimed for all."""
    from dhp_torch.report.page import compact_tables

    root = tmp_path / "runs"
    for d, name in (("tau=1", "tau1"), ("tau=2", "tau2")):
        for seed in range(2):
            for sweep, extra in (
                ("c", ("algo.action_delayed=true",)),
                ("d", ("algo.critic.per_delay=false",)),
                ("d", ("algo.critic.per_delay=true",)),
            ):
                given = (f"delay@eval.delay={name}", f"experiment={sweep}", *extra)
                write_job(
                    root / sweep, "dhp", d, seed, t_s=10, J=5.0 + seed, overrides=given,
                    algo={"critic": {}, "state": "window"},
                )  # fmt: skip
    md = compact_tables(_cells(root)[1])
    c, d = md.split("### d")
    headers = [line for line in md.splitlines() if line.startswith("Columns:")]
    assert headers[0].endswith("every trained row trained tau=2, algo.action_delayed=true.")
    assert headers[1].endswith("every trained row trained tau=2.")  # per_delay varies: not claimed
    assert "| dhp/window | 2/2 " in c and "per_delay" not in c and "action_delayed" not in d
    assert "| dhp/window, algo.critic.per_delay=false | 2/2 " in d
    assert "| dhp/window, algo.critic.per_delay=true | 2/2 " in d


def _cells(root: Path):
    """The records and the report's cells of the jobs under ``root`` (no figure, no file written)."""
    from dhp_torch.report.records import records, table_cells

    jobs = [load_job(p) for p in find_jobs(root)]
    df = records(jobs)
    return df, table_cells(df, False, None).sort_values("order", kind="stable")


def md_cell_in(md: str, sweep: str, row: str, column: str) -> str:
    """The entry at (row, column) of the compact tables under ``### sweep`` (split tables searched)."""
    part = md.split(f"### {sweep}\n", 1)[1].split("\n### ", 1)[0]
    header: list[str] = []
    for line in part.splitlines():
        if not line.startswith("| "):
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == "controller":
            header = cells
        elif cells[0] == row and column in header:
            return cells[header.index(column)]
    raise KeyError((sweep, row, column))


def test_cost_figure_draws_each_cells_iqm_and_interval(tmp_path, monkeypatch):
    from dhp_torch.report import figures as report_figures

    root = tmp_path / "runs"
    _sweep_fixture(root)
    seen = {}
    real = report_figures.interval_figure

    def spy(panels, columns, *args, **kwargs):
        seen.update(panels=panels, columns=columns)
        return real(panels, columns, *args, **kwargs)

    monkeypatch.setattr(report_figures, "interval_figure", spy)
    _, cells = _cells(root)
    _, caption = report_figures._cost_figure(report_figures.sweeps(cells))
    assert (
        seen["columns"] == ["tau=1", "tau=2", "tau=3", "tau=4", "Rand[1,5]"]
        and "over its 1–5 runs" in caption
    )
    (cell,) = [c for c in cells.to_dict("records") if c["row"].startswith("tau=4") and c["row"].endswith(
        "experiment=a") and c["controller"] == "dhp"]  # fmt: skip
    centre, low, high = seen["panels"]["a (trained tau=2)"]["dhp"]
    assert (centre[3], low[3], high[3]) == (cell["J_iqm"], cell["J_iqm_lo"], cell["J_iqm_hi"])
    # what every trained row of sweep b shares is in its panel's title, the critic view in its legend
    assert "dhp/window" in seen["panels"]["b (uncertainty=worst_case, trained tau=2)"]


def test_convergence_band_spans_every_member(tmp_path):
    from dhp_torch.report.figures import _series, _trainings
    from dhp_torch.report.records import records

    root = tmp_path / "runs"
    job = write_job(root, "dhp", "tau=1", 0, t_s=20)
    members = [
        {"seed": s, "status": "converged", "history": [{"i": i, "V_model": v * (i + 1), "V_true": None}
                                                       for i in range(n)]}
        for s, (v, n) in enumerate([(1.0, 2), (2.0, 2), (9.0, 1)])
    ]  # fmt: skip
    (job / "training.json").write_text(json.dumps({"algo": "dhp", "status": "converged", "members": members}))
    (job / "metrics.json").write_text((job / "metrics.json").read_text())
    jobs = [load_job(p) for p in find_jobs(root)]
    (training,) = _trainings(jobs, records(jobs))
    median, low, high = _series(training["histories"], "V_model")
    np.testing.assert_allclose(median, [2.0, 3.0])  # at i = 1 over the two members that reached it
    np.testing.assert_allclose(low, [1.0, 2.0])
    np.testing.assert_allclose(high, [9.0, 4.0])


def test_convergence_panels_share_one_y_scale(tmp_path):
    """One panel whose V_i spans decades makes every panel logarithmic, never a mix of linear and log."""
    from dhp_torch.report.figures import convergence_figure
    from dhp_torch.report.records import records

    root = tmp_path / "runs"
    for algo, values in (("dhp", [1.0, 500.0, 2.0]), ("hdp", [3.0, 2.5, 2.4])):
        job = write_job(root, algo, "tau=2", 0, t_s=20)
        history = [{"i": i, "V_model": v, "V_true": v} for i, v in enumerate(values)]
        member = {"seed": 0, "status": "converged", "history": history}
        (job / "training.json").write_text(
            json.dumps({"algo": algo, "status": "converged", "members": [member]})
        )
        (job / "metrics.json").write_text((job / "metrics.json").read_text())  # written after the training
    jobs = [load_job(p) for p in find_jobs(root)]
    fig, caption = convergence_figure(jobs, records(jobs))
    scales = {ax.get_yscale() for ax in fig.axes if ax.has_data()}
    assert scales == {"log"} and "a log y axis on every panel" in caption


def test_the_t_s_table_shows_every_cell_of_the_sweep_and_the_papers_where_it_has_one(example1, tmp_path):
    """A sweep the paper covers in part (Table 1 has DHP at τ = 1, 2 and Rand[1,5], not at τ = 3) shows
    our t_s in every cell, with the paper's beside it only where the paper has the cell (issue 37: the
    table showed the paper's cells alone, one filled cell of a 3-job sweep)."""
    write_job(example1, "dhp", "tau=3", 0, t_s=40, J=6.0)
    tables(example1, tmp_path / "out")
    section = (tmp_path / "out" / "report.md").read_text().split("t_s beside the paper's")[1]
    lines = [line for line in section.split("\n\n#")[0].splitlines() if line.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    table = {cells[0]: cells for cells in ([c.strip() for c in line.strip("|").split("|")] for line in lines)}
    at = {column: table["dhp"][header.index(column)] for column in ("tau=2", "tau=3")}
    assert at["tau=2"].endswith("· 24") and at["tau=3"] == "40 1/1"  # ours alone where the paper has none
