"""Phase identifiability (issue 38, item 2) and the ω search's range (item 6): the search says whether
its samples show a period, a phase-aware run on a plant without one is refused before it writes a file,
and an ω anywhere in (0, π) is found."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dhp_torch import train
from dhp_torch.config import ConfigError
from dhp_torch.core.artifacts import LOCK_FILE
from dhp_torch.dynamics.builders import make_plant
from dhp_torch.models.identification import sample_transitions
from dhp_torch.variants.phase import F_MIN, MIN_GAIN, check_identifiable, estimate_omega, identifiability
from tests.test_cache import TINY


def _search(plant, N=3000, seed=0) -> dict:
    x, x_del, u, x_next, k = sample_transitions(
        plant, N, 10_000, torch.Generator().manual_seed(seed), steps=True
    )
    return estimate_omega(k, torch.cat((x, x_del, u), -1), x_next)[1]


@pytest.mark.parametrize("name", ["example1", "example2", "reactor"])
def test_a_periodic_F_is_identifiable(name):
    record = _search(make_plant(name))
    assert record["identifiable"] and record["fit_gain"] > 0.6


@pytest.mark.parametrize(
    ("name", "kind"), [("example1", "random"), ("example2", "random"), ("example2", "zero")]
)
def test_no_period_is_reported_where_F_has_none(name, kind):
    """i.i.d. random F(k), and Example 2's nonlinear f alone: the search still returns some ω (the
    luckiest frequency of the noise), but says it found no period."""
    record = _search(make_plant(name, uncertainty={"kind": kind, "seed": 0}))
    assert not record["identifiable"] and record["fit_gain"] < 0.1


def test_identifiability_by_hand():
    """The gain and the gain needed, from hand-computed numbers: N = 10⁴, p = 21 (MIN_GAIN decides);
    N = 300 (the F statistic decides: c = F_MIN·42/237); a residual with nothing to explain."""
    assert identifiability(1.0, 0.5, 1.0, 10_000, 21) == {
        "fit_gain": 0.5,
        "gain_needed": MIN_GAIN,
        "identifiable": True,
    }
    assert not identifiability(1.0, 0.91, 1.0, 10_000, 21)["identifiable"]
    assert identifiability(1.0, 0.89, 1.0, 10_000, 21)["identifiable"]
    c = F_MIN * 42 / 237
    small = identifiability(1.0, 0.5, 1.0, 300, 21)
    assert small["gain_needed"] == pytest.approx(c / (1 + c), rel=1e-12) and not small["identifiable"]
    assert identifiability(1.0, 0.3, 1.0, 300, 21)["identifiable"]
    assert identifiability(1.0, 0.0, 1.0, 60, 21)["gain_needed"] == 1.0  # N ≤ 3p: nothing to judge
    assert identifiability(1e-30, 1e-31, 1.0, 10_000, 21)["fit_gain"] == 0.0


def test_a_phase_aware_run_without_a_period_is_refused_in_one_line(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*TINY, "algo=dhp_window", "algo.phase=1", "plant.uncertainty.kind=random"])
    with pytest.raises(ConfigError) as info:
        train.run(cfg, out_dir=tmp_path / "run")
    assert info.value.key == "algo.phase" and "no period" in str(info.value)
    assert "\n" not in str(info.value) and "algo.phase=0" in str(info.value)
    assert {p.name for p in (tmp_path / "run").iterdir()} <= {LOCK_FILE}  # nothing written


def test_a_given_omega_is_the_users_and_not_judged():
    check_identifiable([{"given": True, "omega": 1.0}])
    with pytest.raises(ConfigError, match="member 1"):
        record = {"identifiable": False, "fit_gain": 0.01, "gain_needed": 0.1, "omega": 2.0}
        check_identifiable([{**record, "identifiable": True}, {**record, "blind_mse": 1, "phased_mse": 1}])


def test_metrics_say_whether_the_period_was_found(compose_cfg, tmp_path):
    m = train.run(compose_cfg("train", [*TINY, "algo=dhp_window", "algo.phase=1"]), out_dir=tmp_path)
    assert m["model"]["phase_identifiable"] is True
    assert m["model"]["phase"]["fit_gain"] >= m["model"]["phase"]["gain_needed"]


@pytest.mark.parametrize("omega", [0.3, 1.9, 2.5, 3.0])
def test_an_omega_anywhere_in_the_search_range_is_found(omega):
    """x(k+1) = A X + cos(ωk) G X from synthetic transitions: ω above π/2 (and near π) is found to 1e-6,
    so the search covers all of (0, π) (ω and 2π − ω give the same F(k) at integer steps)."""
    rng = np.random.default_rng(0)
    N, n = 3000, 2
    k = torch.as_tensor(rng.integers(0, 10_000, N))
    X = torch.as_tensor(rng.uniform(-1, 1, (N, 5)))
    A, G = torch.as_tensor(rng.normal(size=(5, n))), torch.as_tensor(rng.normal(size=(5, n)))
    x_next = X @ A + torch.cos(omega * k.double())[:, None] * (X @ G)
    w, record = estimate_omega(k, X, x_next)
    assert abs(w - omega) < 1e-6 and record["identifiable"]
    assert 0 < record["coarse_peak"] < math.pi


def test_the_identification_itself_refuses_a_plant_without_a_period():
    """The API's early check aside, :func:`identify_model` (called directly) refuses as well."""
    from dhp_torch.models.identification import IdentificationSettings, identify_model
    from dhp_torch.models.networks import ModelNet

    plant = make_plant("example1", uncertainty={"kind": "random", "seed": 0})
    net = ModelNet(plant.n, plant.m, phase=1)
    s = IdentificationSettings(samples=3000, iterations=1)
    with pytest.raises(ConfigError, match="no period"):
        identify_model(plant, net, torch.Generator().manual_seed(0), s)
