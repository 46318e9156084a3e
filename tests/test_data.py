"""Recorded trajectories: reading, checking, transitions at a delay, the plant from data."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dhp_torch.config import ConfigError, check_run_data
from dhp_torch.data import load_recording, record_plant, recording, to_table, transitions, write_table
from dhp_torch.dynamics.builders import make_delay, make_plant
from dhp_torch.plants import DataPlant


def _table(episodes: dict[int, int], n: int = 2, m: int = 1) -> dict[str, np.ndarray]:
    """Rows of ``episodes`` {label: rows}; x_i = 100·episode + 10·k + i, u = −(100·episode + k)."""
    ep = np.concatenate([np.full(r, e) for e, r in episodes.items()]).astype(float)
    k = np.concatenate([np.arange(r) for r in episodes.values()]).astype(float)
    table = {"episode": ep, "k": k}
    for i in range(n):
        table[f"x{i + 1}"] = 100 * ep + 10 * k + i
    for j in range(m):
        table[f"u{j + 1}"] = -(100 * ep + k) - j
    return table


def test_transitions_pair_each_row_with_its_own_episodes_past_and_next():
    """Hand-computed: at τ = 2, x_del is the row two steps back in the same episode, x_next the next row."""
    rec = recording(_table({0: 5, 1: 4}), "t.csv")
    t = transitions(rec, 2, min_count=1)
    # episode 0: rows k = 2, 3 give samples (k = 4 has no successor); episode 1: k = 2
    assert t.x[:, 0].tolist() == [20.0, 30.0, 120.0]
    assert t.x_del[:, 0].tolist() == [0.0, 10.0, 100.0]
    assert t.x_next[:, 1].tolist() == [31.0, 41.0, 131.0]
    assert t.u[:, 0].tolist() == [-2.0, -3.0, -102.0]
    assert t.dropped == 4  # k = 0, 1 of both episodes have a successor but no x(k−2)


def test_rows_are_sorted_by_episode_and_k():
    table = _table({3: 4, 1: 4})
    order = np.random.default_rng(0).permutation(8)
    rec = recording({c: v[order] for c, v in table.items()}, "shuffled.csv")
    assert rec.episode.tolist() == [1] * 4 + [3] * 4 and rec.k.tolist() == [0, 1, 2, 3] * 2
    assert (rec.x[:, 0] == 100 * rec.episode + 10 * rec.k).all()


@pytest.mark.parametrize("tau", [2, 3])
def test_recorded_example2_transitions_are_the_plants_steps(tau):
    """Known answer with every feature on (Ad ≠ 0, F = sin k ≠ 0, f(x(k−τ)), τ > 0): each sample is a step."""
    plant = make_plant("example2")
    rec = record_plant(plant, make_delay(tau), episodes=6, steps=8, seed=1)
    t = transitions(rec, tau)
    k = torch.as_tensor(rec.k[t.rows])
    assert torch.allclose(plant.step(t.x, t.x_del, t.u, k), t.x_next, rtol=0, atol=1e-12)
    assert len(t) == 6 * (8 - tau) and t.dropped == 6 * tau
    wrong = transitions(rec, tau - 1)  # the delayed state one step off does not explain the data
    k = torch.as_tensor(rec.k[wrong.rows])
    assert not torch.allclose(plant.step(wrong.x, wrong.x_del, wrong.u, k), wrong.x_next, atol=1e-3)


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".npz"])
def test_formats_round_trip(tmp_path, suffix):
    rec = record_plant(make_plant("example1"), make_delay(2), episodes=3, steps=5, seed=0)
    back = load_recording(write_table(to_table(rec), tmp_path / f"rec{suffix}"))
    assert np.array_equal(back.x, rec.x) and np.array_equal(back.episode, rec.episode)
    assert np.array_equal(back.u, rec.u, equal_nan=True)


def test_npz_with_an_x_matrix_and_named_columns(tmp_path):
    path = tmp_path / "m.npz"
    np.savez(path, run=np.zeros(4), step=np.arange(4), x=np.arange(8.0).reshape(4, 2), force=np.arange(4.0))
    cols = {"episode": "run", "k": "step", "input": ["force"]}
    rec = load_recording(path, cols)
    assert (rec.n, rec.m) == (2, 1) and rec.x[:, 1].tolist() == [1.0, 3.0, 5.0, 7.0]


def _bad(tmp_path, table, name="bad.csv"):
    return write_table(table, tmp_path / name)


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (lambda t: t.pop("u1"), "missing columns u1"),
        (lambda t: t["x2"].__setitem__(3, np.nan), "NaN or inf in the states"),
        (lambda t: t["x1"].__setitem__(2, np.inf), "NaN or inf in the states"),
        (lambda t: t["u1"].__setitem__(1, np.nan), "only an episode's last row may have no input"),
        (lambda t: t["k"].__setitem__(2, 7), "ragged episode 0: k goes 1 → 3"),
        (lambda t: t["k"].__setitem__(2, 1), "ragged episode 0"),
        (lambda t: t["k"].__setitem__(5, 4), "ragged episode 0: k goes 4 → 4"),  # a repeated step
        (lambda t: t["episode"].__setitem__(0, 0.5), "whole numbers"),
    ],
)
def test_bad_data_is_one_line_naming_the_file(tmp_path, change, problem):
    table = _table({0: 6, 1: 6})
    change(table)
    path = _bad(tmp_path, table)
    with pytest.raises(ConfigError, match=r"plant.data") as err:
        DataPlant(str(path))
    assert str(path) in str(err.value) and problem in str(err.value) and "\n" not in str(err.value)


def test_missing_file_unknown_format_short_episode_too_few(tmp_path):
    with pytest.raises(ConfigError, match=r"no such file: .*nowhere.csv"):
        DataPlant(str(tmp_path / "nowhere.csv"))
    (tmp_path / "a.json").write_text("{}")
    with pytest.raises(ConfigError, match=r"unknown format .json"):
        DataPlant(str(tmp_path / "a.json"))
    plant = DataPlant(str(_bad(tmp_path, _table({0: 30, 1: 3}))))
    with pytest.raises(ConfigError, match=r"episode 1 has 3 rows; at τ=2 .* at least τ\+2 = 4 rows"):
        plant.make_transitions(make_delay(2))
    plant = DataPlant(str(_bad(tmp_path, _table({0: 8, 1: 8}), "few.csv")))
    with pytest.raises(ConfigError, match=r"few.csv: too few transitions: 10"):
        plant.make_transitions(make_delay(2))


def test_npz_is_never_unpickled(tmp_path):
    path = tmp_path / "p.npz"
    np.savez(path, episode=np.zeros(3), k=np.arange(3), x1=np.array([object(), 1, 2], dtype=object))
    with pytest.raises(ConfigError, match=r"p.npz: cannot read it"):
        DataPlant(str(path))


def test_plant_from_data_box_x0_and_dynamics(tmp_path):
    rec = record_plant(make_plant("example2"), make_delay(2), episodes=5, steps=6, seed=3)
    plant = DataPlant(str(write_table(to_table(rec), tmp_path / "r.csv")))
    assert plant.box_x.tolist() == np.abs(rec.x).max(0).tolist()  # the data's range, per state
    assert plant.box_u.tolist() == np.nanmax(np.abs(rec.u), 0).tolist()
    assert plant.x0.tolist() == rec.x[0].tolist() and plant.gamma2 == 0.1
    assert plant.Q.equal(torch.eye(3, dtype=torch.float64))
    assert plant.evaluated_on == "model"
    x = torch.zeros(1, 3, dtype=torch.float64)
    with pytest.raises(ConfigError, match=r"plant.simulator.*no equations"):
        plant.step(x, x, torch.zeros(1, 1, dtype=torch.float64), torch.zeros(1))
    sim = DataPlant(rec, simulator="example2", box={"x": 1.5})
    true = make_plant("example2")
    u = torch.ones(1, 1, dtype=torch.float64)
    assert sim.evaluated_on == "simulator" and sim.box_x.tolist() == [1.5] * 3
    k = torch.tensor([4])
    assert sim.step(x + 0.3, x - 0.2, u, k).equal(true.step(x + 0.3, x - 0.2, u, k))


@pytest.mark.parametrize(
    ("spec", "problem"),
    [
        ("example1", "n=2, m=1; the data has n=3"),
        ("no_such_module_xyz:f", "cannot import"),
        ("math:pi", "is not a function"),
        ("builtins:dict", "returned a dict, not a dhp_torch Plant"),
        ("from_data", "a plant of equations"),
    ],
)
def test_simulator_is_checked(spec, problem):
    rec = record_plant(make_plant("example2"), make_delay(1), episodes=3, steps=4, seed=0)
    with pytest.raises(ConfigError, match=r"plant.simulator") as err:
        DataPlant(rec, simulator=spec)
    assert problem in str(err.value)


def test_a_run_folder_never_names_a_simulator_outside_dhp_torch():
    tree = {"plant": {"_target_": "dhp_torch.plants.DataPlant", "simulator": "os:system"}}
    with pytest.raises(ConfigError, match=r"plant.simulator.*not one of dhp_torch's plant functions"):
        check_run_data(tree, "run_config.json")
    check_run_data({"plant": {"_target_": "dhp_torch.plants.DataPlant", "simulator": "example2"}}, "r")


def test_the_recorded_config_needs_no_data_file():
    rec = record_plant(make_plant("example1"), make_delay(1), episodes=3, steps=4, seed=0)
    cfg = DataPlant(rec, x0=[1.0, -1.0]).rebuild_config()
    assert cfg["data"] is None and cfg["n"] == 2 and cfg["x0"] == [1.0, -1.0]
    again = DataPlant(**{k: v for k, v in cfg.items() if k != "_target_"})
    assert again.recording is None and again.box_x.tolist() == cfg["box"]["x"]


def test_the_model_is_identified_on_the_given_transitions():
    """Linear Example 2 (F = 0, f = 0, Ad ≠ 0) at τ = 2: a model fitted on the recorded transitions
    explains them, x(k−2) included; the same fit without the delayed state does not."""
    from omegaconf import OmegaConf

    from dhp_torch.dynamics.builders import config_file
    from dhp_torch.models.identification import IdentificationSettings, identify_model
    from dhp_torch.models.networks import ModelNet

    plant = make_plant("example2", f="zero", uncertainty={"kind": "zero"})
    rec = record_plant(plant, make_delay(2), episodes=60, steps=12, seed=5, box_x=0.5)
    t = transitions(rec, 2)
    data = DataPlant(rec)
    settings = IdentificationSettings(iterations=15)
    net_cfg = OmegaConf.create(config_file("model", "default").net)
    errors = []
    for x_del in (t.x_del, torch.zeros_like(t.x_del)):
        torch.manual_seed(0)
        net = ModelNet(3, 1, hidden=net_cfg.hidden)
        gen = torch.Generator().manual_seed(0)
        (fit,) = identify_model(data, net, gen, settings, transitions=(t.x, x_del, t.u, t.x_next))
        assert fit.samples == len(t) == 60 * 10
        errors.append(fit.val_rel_rmse)
    assert errors[0] < 0.02 < errors[1]
