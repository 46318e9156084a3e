"""The benchmark suite (issue 35): its plants are what they claim, its halves split it, its command
writes and skips cells, and its target check is the issue's arithmetic."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR, augment
from dhp_torch.benchmarks import suite, table
from dhp_torch.benchmarks.__main__ import main
from dhp_torch.benchmarks.plants import DEVELOPMENT, HALVES, HELD_OUT, SUITE
from dhp_torch.dynamics.builders import linear_plant, make_delay
from dhp_torch.dynamics.delays import RandomDelay
from dhp_torch.dynamics.simulate import simulate
from tests.test_security import TINY

EQUATIONS = [b for b in SUITE.values() if b.kind == "equations"]
NAMED = {  # the issue's cases: (n, m, τ, F)
    "slow_unstable4": (4, 1, 3, "random"),
    "weak_pendulum": (2, 1, 2, "cos"),
    "scalar_unstable_tau4": (1, 1, 4, "cos"),
    "three_state_two_input": (3, 2, 2, "sin"),
    "strong_bilinear_cubic": (2, 1, 2, "constant"),
}


def _radius(b) -> float:
    """Spectral radius of the nominal delay-augmented open loop (at the bound of a varying delay)."""
    plant, delay = b.build(), make_delay(b.delay)
    Phi, _ = augment(*(M.numpy() for M in plant.nominal_linear()), delay.bound)
    return float(np.abs(np.linalg.eigvals(Phi)).max())


def _lqr(b):
    plant, delay = b.build(), make_delay(b.delay)
    return plant, simulate(plant, AugmentedLQR(plant, delay), delay)


def _is_linear(plant) -> bool:
    g = torch.Generator().manual_seed(0)
    x, x_del = (torch.randn(8, plant.n, generator=g, dtype=torch.float64) for _ in range(2))
    return bool(torch.allclose(plant.f(x, x_del), torch.zeros_like(x)))


@pytest.mark.parametrize("b", list(SUITE.values()), ids=list(SUITE))
def test_every_plant_builds_and_is_what_it_claims(b) -> None:
    plant = b.build()
    assert (_radius(b) < 1) == b.stable, (b.name, _radius(b))
    assert plant.F.kind == b.F
    assert _is_linear(plant) == (b.f == "linear")
    assert b.description and "\n" not in b.description
    assert b.simulator.endswith(f":{b.build.__name__}")


def test_the_suite_covers_the_variety_the_issue_asks_for() -> None:
    plants = {b.name: b.build() for b in EQUATIONS}
    assert len(plants) >= 14
    assert {p.n for p in plants.values()} == set(range(1, 7))
    assert {p.m for p in plants.values()} == {1, 2, 3}
    delays = [make_delay(b.delay) for b in EQUATIONS]
    assert {d.tau for d in delays if not isinstance(d, RandomDelay)} == set(range(1, 7))
    assert any(isinstance(d, RandomDelay) for d in delays)
    assert {b.stable for b in EQUATIONS} == {True, False}
    assert {b.F for b in EQUATIONS} == {"zero", "constant", "cos", "sin", "random"}
    assert {"bilinear", "cubic", "tanh", "sin", "linear"} <= {k for b in EQUATIONS for k in b.f.split("+")}
    gains = [float(p.B.abs().max()) for p in plants.values()]
    assert min(gains) <= 0.1 and max(gains) >= 2.0  # weak and strong actuation
    assert sum(p.gamma2 > 0 for p in plants.values()) > len(plants) / 2
    assert {b.kind for b in SUITE.values()} == {"equations", "data", "env"}
    assert sum(b.kind == "data" for b in SUITE.values()) >= 2


def test_the_nominal_lqr_settles_fast_and_slow_within_half_the_horizon() -> None:
    settling = {}
    for b in EQUATIONS:
        plant, trajectory = _lqr(b)
        t_s = trajectory.metrics(plant)["settling_time"]
        assert t_s is not None, b.name
        assert plant.horizon >= 2 * t_s, (b.name, t_s, plant.horizon)
        settling[b.name] = t_s
    assert min(settling.values()) <= 6 and max(settling.values()) >= 60, settling


def test_the_issue_s_named_cases() -> None:
    for name, (n, m, tau, F) in NAMED.items():
        b = SUITE[name]
        plant = b.build()
        assert (plant.n, plant.m, b.delay, b.F, b.named) == (n, m, tau, F, True)
        assert not b.stable
    A, Ad, B = (M.numpy() for M in SUITE["slow_unstable4"].build().nominal_linear())
    eig = np.abs(np.linalg.eigvals(augment(A, Ad, B, 3)[0]))
    assert (eig > 1).sum() == 1 and eig.max() < 1.05  # one slow unstable mode
    plant, trajectory = _lqr(SUITE["weak_pendulum"])
    assert plant.B.numpy().tolist() == [[0.0], [0.1]]
    assert 2.5 < float(trajectory.u.abs().max()) < 3.2 > float(plant.box_u.max())  # beyond the ±2 box


def test_the_halves_are_disjoint_cover_the_suite_and_each_holds_every_kind() -> None:
    assert not set(DEVELOPMENT) & set(HELD_OUT)
    assert sorted(DEVELOPMENT + HELD_OUT) == sorted(SUITE)
    assert abs(len(DEVELOPMENT) - len(HELD_OUT)) <= 1
    for half in HALVES.values():
        assert {SUITE[n].kind for n in half} == {"equations", "data", "env"}
        assert any(SUITE[n].named for n in half)
        assert {SUITE[n].stable for n in half} == {True, False}


@pytest.mark.parametrize(
    ("J", "J_lqr", "met"),
    [
        (10.49, 10.3, True),  # within 5 % of J* = 10
        (10.51, 10.3, False),
        (10.55, 10.45, True),  # within 1 % of the LQR, which allows more than 5 % of J*
        (10.56, 10.45, False),
        (12.0, 11.9, True),  # the LQR 19 % above J*: 1 % of it
        (10.6, 12.01, False),  # the LQR more than 20 % above J*: 5 % of J* only
        (10.49, 12.01, True),
        (None, 10.3, False),  # a diverged median
    ],
)
def test_the_target_check_is_the_issue_s_rule(J, J_lqr, met) -> None:
    assert table.target_met(J, 10.0, J_lqr) is met


def test_a_seed_below_the_optimisers_J_star_becomes_the_rows_J_star_and_is_marked() -> None:
    """fresh_230's case: the optimiser stopped at 2.289 (its starts beside the LQR's diverge), a trained
    seed reached 1.864. The row's gaps and target are against the least J found, marked ‡."""
    ref = {"J_star": 2.289, "bound_converged": False, "horizon": 100, "lqr": {"J": 2.291},
           "stochastic_lqr": {"exists": False}}  # fmt: skip
    cells = [{"J": J, "settled": True, "status": "converged", "settling_time": 9, "train_seconds": 1.0}
             for J in (1.864, 1.86, 1.894)]  # fmt: skip
    assert table.best_bound(ref, cells, None) == (1.86, True)
    assert table.best_bound(ref, [{**cells[0], "J": 2.5}], [{**cells[0], "J": None}]) == (2.289, False)
    line = table.row("p", "1, 1, tau=1", ref, cells, 3, paper=[{**cells[0], "J": 1.9}])
    assert "| 1.860 ‡ |" in line and "| 1.864 | +0.2 % |" in line and "1.900 (+2.2 %), 1/1 |" in line
    text = table.markdown({"held_out": [("p", "1, 1, tau=1", ref, cells)]}, 3, "cmd")
    assert "‡ a trained seed's J" in text and "1/1 meet the J target" in text
    far = [{**c, "J": 2.2} for c in cells]  # 18 % above the least found: a miss, though below 1.05 J*
    assert "| miss |" in table.row("p", "1, 1, tau=1", ref, [*far[:2], cells[0]], 3)
    counted = table.markdown({"held_out": [("p", "1, 1, tau=1", ref, [*far[:2], cells[0]])]}, 3, "cmd")
    assert "0/1 meet the J target" in counted  # the count judges against the same J*
    above = [{**c, "J": 2.4} for c in cells]  # no seed below the optimiser's: its J*, no mark
    assert "‡" not in table.markdown({"held_out": [("p", "1, 1, tau=1", ref, above)]}, 3, "cmd")


def test_every_seed_must_settle_and_converge() -> None:
    good = {"settled": True, "status": "converged"}
    assert table.all_seeds_good([good] * 3, 3)
    assert not table.all_seeds_good([good] * 2, 3)  # a seed not run yet
    assert not table.all_seeds_good([good, good, {**good, "settled": False}], 3)
    assert not table.all_seeds_good([good, good, {**good, "status": "stopped_at_i_max"}], 3)


def test_the_median_counts_a_diverged_seed_as_infinite() -> None:
    cells = [{"J": 3.0}, {"J": None}, {"J": 1.0}]
    assert table.median_J(cells) == 3.0
    assert table.median_J([{"J": None}, {"J": None}, {"J": 1.0}]) is None


TINY_ARGS = [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in TINY.items()]


def test_the_command_writes_a_cell_and_skips_it_on_a_second_run(tmp_path, monkeypatch, capsys) -> None:
    args = ["plants=fast_stable_tau1", "seeds=1", f"out={tmp_path}", *TINY_ARGS]
    assert main(args) == 0
    cells = list(tmp_path.glob("*/fast_stable_tau1/seed0.json"))
    assert len(cells) == 1
    record = json.loads(cells[0].read_text())
    assert record["status"] and record["J"] is not None and record["settings"]["i_max"] == 2
    assert len(list(tmp_path.glob("references/*/fast_stable_tau1.json"))) == 1
    assert "fast_stable_tau1" in (tmp_path / "table.md").read_text()

    def fail(*args, **kwargs):
        raise AssertionError("a finished cell was computed again")

    monkeypatch.setattr(suite, "run_cell", fail)
    monkeypatch.setattr(suite, "references", fail)
    assert main(args) == 0
    assert "| fast_stable_tau1 |" in capsys.readouterr().out


def test_paper_true_runs_the_papers_algorithm_beside_and_gives_its_column(tmp_path) -> None:
    """The same settings under sizing=paper, into their own folder: fast_stable_tau1 has no box of its
    own, so its paper cell trains in ±1.5 / ±2 rather than the sized box, and the column shows its J."""
    assert main(["plants=fast_stable_tau1", "seeds=1", f"out={tmp_path}", "paper=true", *TINY_ARGS]) == 0
    cells = {json.loads(p.read_text())["settings"].get("sizing", "plant"): json.loads(p.read_text())
             for p in tmp_path.glob("*/fast_stable_tau1/seed0.json")}  # fmt: skip
    assert sorted(cells) == ["paper", "plant"] and cells["paper"]["J"] != cells["plant"]["J"]
    text = (tmp_path / "table.md").read_text()
    assert table.PAPER_HEADER in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| fast_stable_tau1 |"))
    ref = json.loads(next(tmp_path.glob("references/*/fast_stable_tau1.json")).read_text())
    J_star = table.best_bound(ref, [cells["plant"]], [cells["paper"]])[0]
    assert line.endswith(f" {table.paper_column(J_star, [cells['paper']])} |")
    assert f"| {cells['plant']['J']:.3f} |" in line
    three = [{"J": 1.05, "settled": True}, {"J": 1.2, "settled": False}, {"J": None, "settled": False}]
    assert table.paper_column(1.0, three) == "1.200 (+20.0 %), 1/3"


def test_settings_the_plant_s_data_refuse_are_a_row_of_the_table(tmp_path, capsys):
    """algo.phase on a plant whose F(k) is constant: its training refuses once the samples show no
    period. Each cell is a row: refused, no J, not settled, the error's line as its verdict; the suite
    goes on. From a worker process (jobs ≥ 2) the error comes back pickled: a ConfigError whose key and
    problem survive (it broke the process pool before)."""
    import pickle

    from dhp_torch.config import ConfigError

    error = pickle.loads(pickle.dumps(ConfigError("algo.phase", "shows  no period")))
    assert (type(error), error.key, str(error)) == (
        ConfigError,
        "algo.phase",
        "config key 'algo.phase': shows no period",
    )
    args = ["plants=strong_bilinear_cubic", "seeds=2", "jobs=1", f"out={tmp_path}", "algo.phase=2",
            "algo.uncertainty=none", "model.samples=2000", *TINY_ARGS]  # fmt: skip
    assert main(args) == 0
    cells = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("*/strong_bilinear_cubic/seed*.json"))]
    assert [c["status"] for c in cells] == ["refused", "refused"]
    assert all(c["J"] is None and not c["settled"] and "'algo.phase'" in c["verdict"] for c in cells)
    line = next(
        ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| strong_bilinear_cubic |")
    )
    assert "0/2 (refused)" in line and line.endswith("| miss |")


def test_a_critic_a_plant_s_clock_refuses_is_a_row_and_the_suite_goes_on(tmp_path, capsys):
    """The window critic whose tanh layer reads [x(k), x(k−τ(k))] cannot read the clock: on the plant
    whose samples show a period (gain_zero_three_cos, n = 3) the agent refuses it when it is built, in
    one line naming the key and the clock (not the count of its inputs), and the cell is a row; the
    plant before it (no period) trains. It broke the whole suite before."""
    sized = [a for a in TINY_ARGS if not a.startswith("uncertainty=")]  # the mode, and so the clock, sized
    args = ["plants=fast_stable_tau1,gain_zero_three_cos", "seeds=1", "jobs=1", f"out={tmp_path}",
            "algo.state=window", "algo.critic.linear=true", "algo.critic.hidden_input=delayed",
            "model.samples=2000", *sized]  # fmt: skip
    assert main(args) == 0
    (cell,) = [json.loads(p.read_text()) for p in tmp_path.glob("*/gain_zero_three_cos/seed0.json")]
    assert cell["status"] == "refused" and cell["J"] is None
    assert "'algo.critic.hidden_input'" in cell["verdict"] and "phase-aware" in cell["verdict"]
    (other,) = [json.loads(p.read_text()) for p in tmp_path.glob("*/fast_stable_tau1/seed0.json")]
    assert other["status"] != "refused" and other["J"] is not None
    assert "0/1 (refused)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("arg", "key"),
    [("half=train", "half"), ("plants=nope", "plants"), ("seeds=0", "seeds"), ("jobs=x", "jobs"),
     ("i_maks=3", "i_maks"), ("trainer.i_max=0", "trainer.i_max"), ("algo=nope", "algo"),
     ("algo=lqr", "algo"), ("paper=yes", "paper"), ("paper=true sizing=plant", "paper")],
)  # fmt: skip
def test_a_bad_argument_is_one_line_naming_its_key_and_writes_nothing(tmp_path, capsys, arg, key) -> None:
    assert main(["plants=fast_stable_tau1", f"out={tmp_path / 'out'}", *arg.split()]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"'{key}'" in err, err
    assert not (tmp_path / "out").exists()


def test_the_samples_lqr_is_the_lqr_of_what_the_run_sampled_judged_on_the_true_plant() -> None:
    """fast_stable_tau1 (Ad ≠ 0, F(k) = −0.8 constant, τ = 1, linear f): the linear model fitted to its
    samples is the true A + H F E1, B + H F E2, not the nominal A, B, so the samples' LQR is the LQR of
    that plant, on the true plant; strong_bilinear_cubic's fit cannot hold its f, and its samples' LQR
    is another design than the nominal one."""
    b = suite.benchmark("fast_stable_tau1")
    cell = suite.run_cell(b, 0, None, dict(TINY))
    plant, delay = b.build(), make_delay(b.delay)
    F = -0.8
    true_linear = linear_plant(
        A=plant.A + F * plant.H @ plant.E1,
        Ad=plant.Ad,
        B=plant.B + F * plant.H @ plant.E2,
        x0=plant.x0.tolist(),
        gamma2=plant.gamma2,
        horizon=plant.horizon,
    )
    exact = simulate(plant, AugmentedLQR(true_linear, delay), delay).metrics(plant)["cost"]
    nominal = simulate(plant, AugmentedLQR(plant, delay), delay).metrics(plant)["cost"]
    assert cell["samples_lqr"]["J"] == pytest.approx(exact, rel=1e-6)
    assert abs(exact - nominal) > 1e-4 and cell["samples_lqr"]["settled"]
    strong = suite.benchmark("strong_bilinear_cubic")
    other = suite.run_cell(strong, 0, None, dict(TINY))["samples_lqr"]
    plant, delay = strong.build(), make_delay(strong.delay)
    nominal = simulate(plant, AugmentedLQR(plant, delay), delay).metrics(plant)["cost"]
    assert other["J"] > 1.2 * nominal  # the fit to a bilinear and cubic f in the box: a worse design
