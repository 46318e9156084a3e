"""``algo.start=lqr``: the iteration starts from the identified model's delay-augmented LQR.

The known answer has every feature on (Ad ≠ 0, γ² > 0, τ = 2): with an exact linear model the start
is the augmented LQR itself, λ̂_0(z) = 2(P − γ²S)z and û_0(z) = −Kz to rounding, which is also the
fixed point of the window iteration (tests/test_known_answers.py), so the iteration stays there and
its controller's J is the LQR's from the first iterate on.
"""

from __future__ import annotations

import pytest
import torch

from dhp_torch import ConfigError, api
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.algorithms.dhp import DHP
from dhp_torch.algorithms.hdp import HDP
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.models.networks import ActionNet, CriticNet
from dhp_torch.training.trainer import ADPTrainer, TrainerSettings
from dhp_torch.training.warm_start import check_start, lqr_start
from tests.helpers import FIXED_POINT, box_batch, exact_linear_model, known_answer_plant
from tests.test_security import TINY

TAU = 2


def _networks(algo, plant, hidden: int = 8):
    critic = CriticNet(algo.view.critic_in, algo.critic_dim, hidden=hidden, linear=True)
    action = ActionNet(algo.view.action_in, plant.m, hidden=hidden, linear=True)
    return critic, action


@pytest.mark.parametrize("costate", ["window", "current"])
def test_the_start_is_the_models_augmented_lqr(costate):
    plant, delay = known_answer_plant(), ConstantDelay(TAU)
    algo = DHP(plant, delay, state="window", costate=costate)
    critic, action = _networks(algo, plant)
    model = exact_linear_model(*plant.nominal_linear())
    records = lqr_start(model, plant, TAU, critic, action)
    lqr = AugmentedLQR(plant, delay)
    S = torch.zeros_like(lqr.P)
    S[plant.n :, plant.n :] = torch.eye(plant.n * TAU, dtype=torch.float64)
    z = algo.view.critic_input(box_batch(plant, delay, algo.window_len, count=256, seed=1).window)
    with torch.no_grad():
        lam, u = critic(z), action(z)
    want = 2 * z @ (lqr.P - plant.gamma2 * S)  # the window costate of eq. (2)'s value, −2γ²S z included
    want = want if costate == "window" else want[..., : plant.n]
    assert torch.allclose(lam, want, rtol=1e-5, atol=1e-6)
    assert torch.allclose(u, -z @ lqr.K.T, rtol=1e-5, atol=1e-6)
    assert records[0]["start"] == "lqr" and records[0]["model_spectral_radius"] < 1


def test_the_iteration_from_the_lqr_stays_at_its_fixed_point():
    """From the start, every iterate's J on the (linear) plant is the LQR's, and the change is small."""
    plant, delay = known_answer_plant(), ConstantDelay(TAU)
    torch.manual_seed(0)
    algo = DHP(plant, delay, state="window")
    critic, action = _networks(algo, plant)
    model = exact_linear_model(*plant.nominal_linear())
    settings = TrainerSettings(
        i_max=3, eps=1e-4, progress=False, sampling="box", fit_iterations=30, true_rollout=True
    )
    gen = torch.Generator().manual_seed(0)
    trainer = ADPTrainer(
        algo, plant, model, critic, action, delay, gen, settings, verify=FIXED_POINT, start="lqr"
    )
    result = trainer.run()
    J_lqr = AugmentedLQR(plant, delay).value(plant.initial_history(TAU).unsqueeze(0)).item()
    first = result.members[0].iterations[0]
    assert first.verified  # the first iterate is a fitted, verified controller (not u_0 = 0)
    for row in result.members[0].iterations:
        assert abs(row.V_true - J_lqr) < 1e-3 * J_lqr, (row.i, row.V_true, J_lqr)
    assert trainer.summary()["start"][0]["start"] == "lqr"


def test_a_zero_start_is_the_papers_first_iterate():
    """start=zero: iteration 0 rolls out u_0 = 0 (V_0 = 0) and is not verified, as Algorithm 1 prints it."""
    plant, delay = known_answer_plant(), ConstantDelay(TAU)
    algo = DHP(plant, delay, state="window")
    critic, action = _networks(algo, plant)
    model = exact_linear_model(*plant.nominal_linear())
    settings = TrainerSettings(i_max=1, progress=False, sampling="box", fit_iterations=2, states=64)
    trainer = ADPTrainer(
        algo, plant, model, critic, action, delay, torch.Generator().manual_seed(0), settings
    )
    row = trainer.run().members[0].iterations[0]
    assert row.verified is None and "start" not in trainer.summary()


@pytest.mark.parametrize(
    ("kw", "problem"),
    [
        ({"state": "current"}, "window view"),
        ({"state": "window", "critic": {"linear": False}}, "linear parts"),
        ({"state": "window", "start": "warm"}, "unknown option 'warm'"),
    ],
)
def test_start_lqr_is_refused_where_it_cannot_hold(kw, problem):
    settings = {"start": "lqr", "critic": {"linear": True}, "action": {"linear": True}, **kw}
    settings["critic"] = {"linear": True, **settings["critic"]}
    with pytest.raises(ConfigError, match=r"algo.start") as info:
        api.DHP("example1", TAU, seed=0, **TINY, **settings).learn()
    assert problem in str(info.value)


def test_hdp_has_no_lqr_start():
    plant, delay = known_answer_plant(), ConstantDelay(TAU)
    with pytest.raises(ConfigError, match=r"algo.start.*DHP"):
        check_start("lqr", HDP(plant, delay, state="window"), True, True)


def test_an_agent_started_from_the_lqr_trains_saves_and_loads(tmp_path):
    from dhp_torch import load

    settings = {"state": "window", "critic": {"linear": True}, "action": {"linear": True}, "start": "lqr"}
    agent = api.DHP("example1", TAU, seed=0, **TINY, **settings).learn()
    assert agent.training["start"][0]["start"] == "lqr"
    again = load(agent.save(tmp_path / "run"))
    x = [[0.3, -0.2]] * (TAU + 1)
    assert again.predict(x, unverified=True).tolist() == agent.predict(x, unverified=True).tolist()
