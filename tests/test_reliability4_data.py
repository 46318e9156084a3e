"""Reliability, fourth wave, data and inputs: a recording is read one way or refused, every mistake
is one line naming its key before any work, and a message blames the right thing and quotes little."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest
import torch
from omegaconf import OmegaConf

from dhp_torch import analyze, export, load, train
from dhp_torch.analysis import stage as analysis
from dhp_torch.analysis.closed_loop import AnalysisSettings
from dhp_torch.api import DHP
from dhp_torch.config import ConfigError
from dhp_torch.data import (
    EXCERPT,
    MAX_STATES,
    load_recording,
    record_plant,
    recording,
    transitions,
    write_table,
)
from dhp_torch.dynamics.builders import config_file, make_delay, make_plant
from dhp_torch.models.delay_estimate import estimate_delay
from dhp_torch.models.identification import IdentificationSettings, identify_model
from dhp_torch.models.networks import ModelNet
from dhp_torch.plants import DataPlant
from tests.helpers import assert_refused_before_work
from tests.test_security import TINY, TINY_CLI, snapshot


@pytest.fixture
def trained_run(tiny_run):
    """The session's tiny Example 1 run folder (copied by every test that changes it)."""
    return tiny_run


def _columns(episodes: int = 2, rows: int = 8, n: int = 2, seed: int = 0) -> dict[str, np.ndarray]:
    """``episodes`` × ``rows`` steps of random states and inputs (every column varies)."""
    g = np.random.default_rng(seed)
    table = {"episode": np.repeat(np.arange(episodes), rows), "k": np.tile(np.arange(rows), episodes)}
    table.update({f"x{i + 1}": g.normal(size=episodes * rows) for i in range(n)})
    table["u1"] = g.normal(size=episodes * rows)
    return table


def _refused(path, match: str, key: str = "plant.data", columns=None) -> str:
    with pytest.raises(ConfigError) as info:
        load_recording(path, columns)
    message = str(info.value)
    assert info.value.key == key and "\n" not in message, message
    assert match in message, message
    return message


# Failed 4: silent wrong data -------------------------------------------------------------------------
def test_an_npz_column_that_reads_two_ways_is_refused(tmp_path):
    """A 2-D ``x`` is read as x1, x2; a 1-D ``x1`` beside it is another x1: which one is meant?"""
    t = _columns()
    path = tmp_path / "two.npz"
    np.savez(path, episode=t["episode"], k=t["k"], x=np.stack((t["x1"], t["x2"]), 1), x1=-t["x1"], u1=t["u1"])
    message = _refused(path, "column 'x1' can be read two ways")
    assert "as column 1 of the 2-D array 'x' and as the 1-D array 'x1'" in message and "renaming" in message


def test_two_columns_numbered_alike_are_refused(tmp_path):
    t = _columns()
    t["x01"] = t.pop("x2")  # x1 and x01 both read as state 1
    path = write_table(t, tmp_path / "alike.csv")
    _refused(path, "columns 'x1' and 'x01' both read as x1", key="plant.columns.state")
    rec = load_recording(path, {"state": ["x1", "x01"]})  # named, it is one reading
    assert rec.state_names == ["x1", "x01"]


def test_episode_labels_beyond_2_53_stay_apart(tmp_path):
    """Two episodes labelled 2⁵³ and 2⁵³ + 1 whose k run on: as float64 they would be one episode,
    and a transition would cross from one to the other."""
    t = _columns(episodes=2, rows=6)
    t["episode"] = np.repeat(np.array([2**53, 2**53 + 1], dtype=np.int64), 6)
    t["k"] = np.arange(12)  # the second episode's k go on where the first's stop
    path = tmp_path / "big.npz"
    np.savez(path, **t)
    rec = load_recording(path)
    assert rec.episodes == 2 and rec.episode.tolist() == t["episode"].tolist()
    samples = transitions(rec, 0, min_count=1)
    assert len(samples) == 10  # 5 per episode; none from row 5 (episode 2⁵³'s last) to row 6
    floats = {**t, "episode": t["episode"].astype(np.float64)}
    with pytest.raises(ConfigError, match=r"2⁵³ = 9007199254740992 or more, .* store it as integers"):
        recording(floats, "floats.csv")


# Tracebacks that are now one line ----------------------------------------------------------------------
def test_an_npz_of_ragged_columns_is_one_line(tmp_path):
    t = _columns()
    t["x2"] = t["x2"][:-3]
    path = tmp_path / "ragged.npz"
    np.savez(path, **t)
    _refused(path, "columns of different lengths: 'episode' has 16 rows, 'x2' has 13")


def test_from_data_without_its_file_is_one_line_and_writes_nothing(tmp_path, compose_cfg):
    cfg = compose_cfg("train", ["plant=from_data", *TINY_CLI])
    with pytest.raises(ConfigError, match=r"is required: plant.data=<a CSV") as info:
        train.run(cfg, out_dir=tmp_path / "run")
    assert info.value.key == "plant.data" and snapshot(tmp_path) == {}


def _delay_estimate(table: dict, max_tau: int):
    net = OmegaConf.create(config_file("model", "default").net)
    return estimate_delay(recording(table, "rec.csv"), max_tau, net, IdentificationSettings(iterations=1))


def test_next_states_all_zero_are_one_line_not_a_division_by_zero():
    """x(k) ≠ 0 only at an episode's first row: every compared x(k+1) is 0, nothing to explain."""
    t = _columns(episodes=4, rows=12)
    for c in ("x1", "x2"):
        t[c] = np.where(t["k"] == 0, t[c], 0.0)
    with pytest.raises(ConfigError, match=r"plant.data.*x\(k\+1\) is 0 on every validation row"):
        _delay_estimate(t, 2)


def test_too_large_a_delay_max_is_blamed_on_delay_max():
    with pytest.raises(ConfigError, match=r"delay.max.*is 100000000, .* has 12 rows: delay.max ≤ 10") as info:
        _delay_estimate(_columns(episodes=4, rows=12), 10**8)
    assert info.value.key == "delay.max"


def test_an_estimated_evaluation_delay_is_refused_before_training(tmp_path, compose_cfg, monkeypatch):
    data = write_table(_columns(episodes=4, rows=12), tmp_path / "rec.csv")

    def never(*args, **kwargs):
        raise AssertionError("trained before refusing")

    monkeypatch.setattr("dhp_torch.pipeline.identify.identify_model", never)
    cfg = compose_cfg(
        "train", ["plant=from_data", f"plant.data={data}", "delay@eval.delay=estimate", *TINY_CLI]
    )
    with pytest.raises(ConfigError, match=r"estimate is a training delay") as info:
        train.run(cfg, out_dir=tmp_path / "run")
    assert info.value.key == "eval.delay" and not (tmp_path / "run").exists()


def test_a_huge_analysis_seed_is_one_line(compose_cfg, tmp_path):
    with pytest.raises(ConfigError, match=r"seed.*must be ≤ 18446744073709551615"):
        AnalysisSettings(seed=10**23)
    with pytest.raises(ConfigError, match=r"seed"):
        analyze.run(compose_cfg("analyze", [f"run={tmp_path}", f"seed={10**23}"]))


def test_more_analysis_histories_than_memory_holds_are_one_line(trained_run):
    with pytest.raises(ConfigError, match=r"histories.*closed loops would take .* of memory"):
        analysis.analyze(load(trained_run), AnalysisSettings(histories=10**12))


def test_a_run_whose_config_disagrees_with_its_networks_is_one_line(trained_run, tmp_path, compose_cfg):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    config = json.loads((run / "run_config.json").read_text())
    config["algo"]["critic"]["hidden"] += 1  # the recorded size no longer that of networks.pt's critic
    (run / "run_config.json").write_text(json.dumps(config))
    before = snapshot(tmp_path)
    with pytest.raises(ConfigError, match=r"the critic network of networks.pt does not fit its run_config"):
        load(run)
    out = tmp_path / "p.onnx"
    for app, name in ((export, "export"), (analyze, "analyze")):
        with pytest.raises(ConfigError, match=r"does not fit its run_config.json \(plant n=2, m=1\)"):
            app.run(compose_cfg(name, [f"run={run}", f"out={out}"] if name == "export" else [f"run={run}"]))
    assert snapshot(tmp_path) == before


# Messages that blame the right thing and quote little ------------------------------------------------
def test_an_error_quotes_at_most_an_excerpt_of_the_file(tmp_path):
    """A link to a file of one long NUL-separated line (as /proc/self/environ is): the line names the
    file and quotes a few of its column names, cut short, never the whole file."""
    target = tmp_path / "environ"
    target.write_bytes(b"".join(b"SECRET_%d=%s\x00" % (i, b"s" * 40) for i in range(200)) + b"\n1\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    message = _refused(link, "missing columns")
    assert len(message) < 4 * EXCERPT + 200 and "\x00" not in message and "SECRET_199" not in message
    proc = tmp_path / "maps.csv"
    proc.symlink_to("/proc/self/maps")  # a real /proc file: whatever it holds, an excerpt on one line
    with pytest.raises(ConfigError) as info:
        load_recording(proc)
    assert len(str(info.value)) < 4 * EXCERPT + 200 and "\n" not in str(info.value)


def test_datetimes_are_refused_as_the_datas_not_as_x0(tmp_path):
    t = _columns()
    path = tmp_path / "dates.npz"
    np.savez(path, **{**t, "x2": np.datetime64("2024-01-01") + np.arange(16).astype("timedelta64[D]")})
    _refused(path, "column 'x2' holds dates or times")


def test_a_state_column_given_as_a_string_is_one_column(tmp_path):
    t = _columns(n=1)
    t["pos"] = t.pop("x1")
    path = write_table(t, tmp_path / "one.csv")
    rec = load_recording(path, {"state": "pos"})  # plant.columns.state=pos, not [p, o, s]
    assert rec.state_names == ["pos"] and rec.n == 1
    with pytest.raises(ConfigError, match=r"plant.columns.state.*a column name or a non-empty list"):
        load_recording(path, {"state": 3})
    with pytest.raises(ConfigError, match=r"plant.columns'.*a mapping\), got pos"):
        load_recording(path, "pos")  # plant.columns=pos: the mapping itself a string


# Bad data that was accepted silently -------------------------------------------------------------------
def test_a_repeated_column_name_is_refused(tmp_path):
    t = _columns()
    frame = pd.DataFrame(t)
    frame.columns = ["episode", "k", "x1", "x1", "u1"]  # pandas would read the second as x1.1
    path = tmp_path / "twice.csv"
    frame.to_csv(path, index=False)
    _refused(path, "column 'x1' appears twice")


def test_complex_numbers_are_refused(tmp_path):
    t = _columns()
    path = tmp_path / "complex.npz"
    np.savez(path, **{**t, "x1": t["x1"] + 1j})
    _refused(path, "column 'x1' holds complex numbers")


@pytest.mark.parametrize(
    ("columns", "key", "match"),
    [
        ({"state": ["x1", "x1"]}, "plant.columns.state", "column 'x1' is used twice as a state"),
        ({"state": ["x1", "k"]}, "plant.columns.state", "column 'k' is used as the k and as the state"),
        ({"input": ["episode"]}, "plant.columns.input", "as the episode and as the input"),
        ({"k": "episode"}, "plant.columns.k", "as the episode and as the k"),
    ],
)
def test_a_column_in_two_parts_is_refused(tmp_path, columns, key, match):
    path = write_table(_columns(), tmp_path / "parts.csv")
    _refused(path, match, key=key, columns=columns)


@pytest.mark.parametrize("column", ["x2", "u1"])
def test_a_constant_state_or_input_is_refused(tmp_path, column):
    t = _columns()
    t[column] = np.full(16, 0.5)
    path = write_table(t, tmp_path / "constant.csv")
    what = "state" if column.startswith("x") else "input"
    _refused(path, f"the {what} column '{column}' is constant (0.5 on every row)")


def test_all_zero_data_is_refused_before_the_delay_estimate(tmp_path):
    t = _columns()
    t.update({c: np.zeros(16) for c in ("x1", "x2", "u1")})
    path = write_table(t, tmp_path / "zeros.csv")
    with pytest.raises(ConfigError, match=r"plant.data.*'x1' is constant \(0 on every row\)"):
        DataPlant(str(path), x0=[1.0, 1.0])


def test_more_states_than_the_limit_are_refused_by_their_count(tmp_path):
    t = _columns(n=MAX_STATES + 1)
    with pytest.raises(ConfigError, match=rf"plant.columns.state.*{MAX_STATES + 1} state columns; at most"):
        recording(t, "wide.csv")


def test_a_validation_share_that_leaves_fewer_equations_than_weights_is_warned_of(caplog):
    lines = {}
    for fraction in (0.99, 0.2):
        caplog.clear()
        net = ModelNet(2, 1, hidden=8)  # v 5·8, its bias 8, w 8·2: 64 weights
        settings = IdentificationSettings(samples=1000, val_fraction=fraction, iterations=1)
        identify_model(make_plant("example1"), net, torch.Generator().manual_seed(0), settings)
        lines[fraction] = [r.getMessage() for r in caplog.records if "underdetermined" in r.getMessage()]
    assert lines[0.2] == [] and len(lines[0.99]) == 1
    want = "leaves 10 training transitions (20 equations) for the model network's 64 weights"
    assert want in lines[0.99][0]


# The apps' own keys ------------------------------------------------------------------------------------
def test_export_and_analyze_refuse_unknown_keys(trained_run, tmp_path, compose_cfg):
    out = tmp_path / "p.onnx"
    with pytest.raises(ConfigError, match=r"is not a setting of export; allowed: run, out") as info:
        export.run(compose_cfg("export", [f"run={trained_run}", f"out={out}", "+foo=1"]))
    assert info.value.key == "foo" and not out.exists()
    with pytest.raises(ConfigError, match=r"is not a setting of analyze; allowed: run, histories") as info:
        analyze.run(compose_cfg("analyze", [f"run={trained_run}", "+foo=1"]))
    assert info.value.key == "foo"


def test_export_into_a_file_as_if_it_were_a_folder_is_one_line(trained_run, tmp_path, compose_cfg):
    (tmp_path / "afile").write_text("")
    out = tmp_path / "afile" / "p.onnx"
    with pytest.raises(ConfigError, match=r"afile is a file, not a folder to write into") as info:
        export.run(compose_cfg("export", [f"run={trained_run}", f"out={out}"]))
    assert info.value.key == "out"


def test_a_key_of_another_option_is_not_suggested_as_its_own_fix(compose_cfg, tmp_path):
    """``algo=hdp algo.costate=current``: HDP has no costate (a research key of DHP's, which the train app
    adds as ``++algo.costate``): refused before any work in one line naming it, not "did you mean"."""
    (tmp_path / "run").mkdir()
    cfg = compose_cfg("train", ["algo=hdp", "algo.costate=current"])
    problem = "is not a setting of dhp_torch.algorithms.hdp.HDP"
    assert_refused_before_work(cfg, tmp_path / "run", "algo.costate", problem)


# Results that say what they are of --------------------------------------------------------------------
QUICK = AnalysisSettings(histories=1, F_values=1, F_sequences=1, schedules=1, restarts=1, iterations=2)


def test_the_bound_of_a_data_run_is_said_to_be_the_models_not_the_plants(tmp_path):
    rec = record_plant(make_plant("example1"), make_delay(2), episodes=8, steps=12, seed=0)
    agent = DHP(DataPlant(rec, x0=[1.0, -1.0]), 2, seed=0, **TINY).learn()
    record = analysis.analyze(agent, QUICK)
    knows = record["bound"]["knows"]
    assert "identified model" in knows and "not the true plant" in knows and "A, Ad, B" not in knows
    text = analysis.summary_markdown(record)
    assert "## Robustness (the identified model, not the true plant;" in text


@pytest.fixture(scope="module")
def ensemble_run(trained_copy):
    """A tiny two-member training whose member 1 is recorded as diverged in training.json."""
    run = trained_copy(ensemble=2)
    training = json.loads((run / "training.json").read_text())
    training["members"][1].update(status="diverged", diverged=True, reason="exploding critic target")
    (run / "training.json").write_text(json.dumps(training))
    return run


def test_analyze_flags_a_diverged_member(ensemble_run):
    record = analysis.analyze(load(ensemble_run), QUICK)
    assert record["training"]["diverged_members"] == [1]
    assert record["training"]["members"][1]["reason"] == "exploding critic target"
    assert "**Member 1 (seed 1) diverged**: exploding critic target." in analysis.summary_markdown(record)
    assert "| member 1 (seed 1) diverged |" in analyze.summary(record)


def test_export_of_a_diverged_member_says_so_and_carries_its_own_status(ensemble_run, tmp_path, caplog):
    onnx = pytest.importorskip("onnx")
    agent = load(ensemble_run)
    record = export.export_agent(agent, tmp_path / "m1.onnx", member=1)
    assert record["member_status"] == {
        "status": "diverged",
        "diverged": True,
        "reason": "exploding critic target",
        "seed": 1,
    }
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "m1.onnx")).metadata_props}
    assert meta["status"] == "diverged" and meta["run_status"] == agent.training["status"] != "diverged"
    assert "member 1 diverged (exploding critic target)" in export.summary(record)
    assert any("member 1 diverged" in r.getMessage() for r in caplog.records)
    fine = export.export_agent(agent, tmp_path / "m0.onnx", member=0, unverified=True)  # seed 0: unverified
    assert fine["member_status"]["status"] == agent.training["members"][0]["status"]
    assert "member 0 diverged" not in export.summary(fine)
