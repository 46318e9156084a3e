"""The plants drawn at random (``half=fresh``, issue 35): reproducible, what they claim, kept by the
suite's criterion, and run by the benchmark command as a section of their own."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.benchmarks import fresh
from dhp_torch.benchmarks.__main__ import main, parse
from dhp_torch.benchmarks.plants import SUITE, slow_unstable4, strong_bilinear_cubic
from dhp_torch.dynamics.builders import make_delay
from dhp_torch.dynamics.simulate import simulate
from tests.test_benchmarks import TINY_ARGS, _is_linear, _radius
from tests.test_security import TINY

DRAWS = [fresh.fresh_benchmark(name) for name in fresh.fresh_names()]
WIDE = [fresh.fresh_benchmark(name) for name in fresh.wide_names()]


@pytest.mark.parametrize("b", DRAWS + WIDE, ids=[b.name for b in DRAWS + WIDE])
def test_every_draw_is_what_it_claims_and_kept_by_the_suite_s_criterion(b) -> None:
    """Its open loop's stability, F(k) and f as recorded; its nominal augmented LQR settles the true
    plant from φ within half the horizon; a wide draw has 5 or 6 states and up to 3 inputs."""
    plant, delay = b.build(), make_delay(b.delay)
    assert (_radius(b) < 1) == b.stable, (b.name, _radius(b))
    assert plant.F.kind == b.F and _is_linear(plant) == (b.f == "linear")
    n, m = ((5, 6), 3) if b.name.startswith("wide_") else ((1, 4), 2)
    assert plant.name == b.name and n[0] <= plant.n <= n[1] and 1 <= plant.m <= min(plant.n, m)
    assert float(plant.x0.abs().max()) == pytest.approx(1.0)
    m = simulate(plant, AugmentedLQR(plant, delay), delay).metrics(plant)
    assert m["settled"] and 2 * m["settling_time"] <= plant.horizon


def test_the_draws_are_reproducible_and_varied() -> None:
    """The same draw from a fresh start (the generator is seeded, not the global stream), and the set
    holds more than one n, τ, F and f, and an unstable open loop."""
    torch.manual_seed(123)
    np.random.seed(123)
    again = fresh._candidate(np.random.default_rng([fresh.FRESH_SEED, 3, 0]), 3)
    first = fresh.draw(3)
    assert again.settings["A"] == first.settings["A"] and again.delay == first.delay
    plants = [b.build() for b in DRAWS]
    assert len({p.n for p in plants}) >= 3 and len({b.F for b in DRAWS}) >= 3
    assert len({b.f for b in DRAWS}) >= 3 and not all(b.stable for b in DRAWS)
    assert any(isinstance(b.delay, dict) for b in DRAWS) and not set(fresh.fresh_names()) & set(SUITE)
    wide = [b.build() for b in WIDE]
    assert {p.n for p in wide} == {5, 6} and {p.m for p in wide} == {1, 2, 3}
    again = fresh._candidate(np.random.default_rng([fresh.WIDE_SEED, 3, 0]), 3, wide=True)
    assert again.settings["A"] == fresh.draw(3, wide=True).settings["A"] != fresh.draw(3).settings["A"]


def test_a_rejected_draw_is_redrawn(monkeypatch) -> None:
    """A candidate the criterion refuses is replaced by the next sub-draw of the same index."""
    seen = []
    monkeypatch.setattr(fresh, "_kept", lambda d: seen.append(d) or len(seen) > 1)
    fresh.draw.cache_clear()
    try:
        kept = fresh.draw(0)
    finally:
        fresh.draw.cache_clear()
    assert len(seen) == 2 and kept is seen[1] and seen[0].settings["A"] != seen[1].settings["A"]


def test_each_term_acts_on_its_state_as_named() -> None:
    x = torch.tensor([[0.5, -2.0, 1.0]], dtype=torch.float64)
    x_del = torch.tensor([[3.0, 0.25, -1.0]], dtype=torch.float64)
    cases = {
        "saturating": 0.2 * (np.tanh(-2.0) + 2.0),
        "cubic": -0.2 * (-2.0) ** 3,
        "bilinear": 0.2 * -2.0 * -1.0,
    }
    for kind, value in cases.items():
        out = fresh.Term(kind, 0.2, 1, 2, 3)(x, x_del)
        assert out[0, 1].item() == pytest.approx(value) and out[0, 0] == 0 and out[0, 2] == 0


def test_half_fresh_is_a_section_of_its_own(tmp_path) -> None:
    """``half=fresh`` runs the drawn plants only (``all`` stays the two halves); a cell of one is written
    and the table has a **fresh** section."""
    options, _ = parse(["half=fresh"])
    assert options["names"] == list(fresh.fresh_names()) and list(options["halves"]) == ["fresh"]
    assert not set(parse(["half=all"])[0]["names"]) & set(fresh.fresh_names())
    args = ["half=fresh", "plants=fresh_06", "seeds=1", f"out={tmp_path}", *TINY_ARGS]
    assert main(args) == 0
    (cell,) = tmp_path.glob("*/fresh_06/seed0.json")
    assert json.loads(cell.read_text())["J"] is not None
    text = (tmp_path / "table.md").read_text()
    assert "**fresh**" in text and "| fresh_06 |" in text and "**development**" not in text


def test_half_wide_is_a_section_of_its_own() -> None:
    options, _ = parse(["half=wide", "plants=wide_03,wide_05"])
    assert options["names"] == ["wide_03", "wide_05"] and list(options["halves"]) == ["wide"]
    assert not set(fresh.wide_names()) & (set(fresh.fresh_names()) | set(SUITE))


def test_a_fresh_name_outside_half_fresh_is_refused(capsys, tmp_path) -> None:
    assert main(["half=development", "plants=fresh_06", f"out={tmp_path / 'o'}"]) == 2
    assert main(["half=fresh", "plants=fresh_99x", f"out={tmp_path / 'o'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("'plants'" in line for line in err)
    assert not (tmp_path / "o").exists()


def test_the_criterion_refuses_a_plant_no_lqr_settles_within_half_the_horizon() -> None:
    """No stabilising LQR (B = 0, unstable A), or one that settles too slowly: refused; a fast one kept."""
    base = {"Ad": [[0.0]], "H": None, "x0": [1.0], "gamma2": 0.1, "horizon": 100, "name": "t"}

    def kept(A, B) -> bool:
        return fresh._kept(fresh.Draw({**base, "A": [[A]], "B": [[B]]}, 1, A < 1, "zero", "linear"))

    assert not kept(1.5, 0.0) and not kept(0.97, 0.01) and kept(0.5, 1.0)


def _diverge_at_the_second_target(monkeypatch) -> None:
    """Fault injection: the critic target becomes non-finite at the second iteration."""
    from dhp_torch.algorithms import dhp

    real, calls = dhp.DHP.critic_target, {"n": 0}

    def faulty(self, *args):
        calls["n"] += 1
        return real(self, *args) * (float("inf") if calls["n"] == 2 else 1.0)

    monkeypatch.setattr(dhp.DHP, "critic_target", faulty)


def test_a_divergence_in_a_box_sized_wider_names_the_box(monkeypatch, capsys) -> None:
    """slow_unstable4's box is sized to x ±1.87 (the initial ±1.5): the divergence's line names it and
    the two ways back to a smaller one; a box sized narrower (strong_bilinear_cubic: ±1.25) or given by
    the plant's config (Example 2) gets no such clause."""
    from dhp_torch import DHP

    settings = {**TINY, "i_max": 4}
    _diverge_at_the_second_target(monkeypatch)
    agent = DHP(slow_unstable4(), 3, seed=0, state="current", **settings).learn()  # one view at τ = 3
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert agent.training["status"] == "diverged" and line.startswith("training diverged: exploding")
    assert "sized to x ±1.87 from the plant's closed loop (the initial box x ±1.5)" in line
    assert "plant.box" in line and "sizing=paper" in line
    for plant in (strong_bilinear_cubic(), "example2"):
        _diverge_at_the_second_target(monkeypatch)
        DHP(plant, 2, seed=0, **settings).learn()
        line = capsys.readouterr().err.strip().splitlines()[-1]
        assert line.startswith("training diverged: exploding") and "operating box" not in line
