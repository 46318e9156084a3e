"""The verification stage (dhp_torch/training/verify.py) and the verdicts built on it
(dhp_torch/core/verdict.py)."""

from __future__ import annotations

import json

import pytest
import torch

import dhp_torch.training.verify as verify
from dhp_torch import make_plant, train
from dhp_torch.algorithms.base import PolicyFunction
from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.api import DHP
from dhp_torch.benchmarks.plants import strong_bilinear_cubic
from dhp_torch.config import ConfigError
from dhp_torch.core.verdict import ensemble_verdict, training_status
from dhp_torch.dynamics.delays import ConstantDelay, RandomDelay
from dhp_torch.dynamics.simulate import Trajectory
from dhp_torch.dynamics.state import build_state
from dhp_torch.models.networks import ActionNet, ModelNet
from dhp_torch.plants.model import ModelPlant
from dhp_torch.runs.checkpoint import NetworkController, load_networks
from dhp_torch.training.verify import Verifier, VerifySettings
from tests.test_train import FAST

SEED4_GAIN = [-1.26, -4.21, 0.52]
"""The linearised gain on x(k) of the destabilising Example 2 controller (seed 4 of ensemble=5): its
linear closed loop has spectral radius 0.97 < 1 on the nominal plant, so no linear check catches it."""
GOOD_GAIN = [-0.04, -0.23, -0.38]


def _linear(K: list[float]) -> PolicyFunction:
    gain = torch.tensor([K], dtype=torch.float64)
    return PolicyFunction(lambda k, x, x_del: x @ gain.T, 1)


def _stand_in_model(**overrides):
    """Example 2 with F = 0 (its nominal dynamics, f included) standing in for an exact model network."""
    return make_plant("example2", uncertainty={"kind": "zero"}, **overrides)


def test_planted_destabilising_controller_is_caught():
    verifier = Verifier(_stand_in_model(), ConstantDelay(2), 0, [0], VerifySettings())
    bad = verifier.check(_linear(SEED4_GAIN))[0]
    good = verifier.check(_linear(GOOD_GAIN))[0]
    assert good.verified and good.settled == good.rollouts == 33 and good.reason == ""
    assert not bad.verified and bad.settled < 11 and "rollouts on the model settle" in bad.reason
    assert bad.V_mean == float("inf") and bad.diverged > 0


def test_a_failed_check_counts_the_reference_design_beside_it_and_the_verdict_does_not_change():
    """The reason of a failed check says how many of the same rollouts the reference design settles
    (here the plant's own augmented LQR at τ = 2, which settles every one); a passed check never asks
    for it, and the verdict and costs are the controller's alone."""
    plant = _stand_in_model()
    asked = []

    def reference():
        asked.append(1)
        return AugmentedLQR(plant, tau=2)

    with_ref = Verifier(plant, ConstantDelay(2), 2, [0], VerifySettings(), reference=reference)
    good = with_ref.check(_linear(GOOD_GAIN))[0]
    assert good.verified and good.reference_settled is None and not asked
    bad = with_ref.check(_linear(SEED4_GAIN))[0]
    alone = Verifier(plant, ConstantDelay(2), 2, [0], VerifySettings()).check(_linear(SEED4_GAIN))[0]
    assert bad.reference_settled == bad.rollouts == 33
    assert "(27 diverge); the sizing model's LQR: 33/33; max |u|" in bad.reason
    assert (bad.verified, bad.settled, bad.V_mean) == (alone.verified, alone.settled, alone.V_mean)
    assert alone.reference_settled is None and "LQR" not in alone.reason
    with_ref.check(_linear(SEED4_GAIN))
    assert len(asked) == 1  # designed and rolled out once


def test_verification_uses_the_delayed_state():
    """A controller that reads x(k−τ) is verified on the plant's delayed dynamics: with the rollouts fed
    zeros for x(k−τ) the model would be another plant, and the answer changes."""
    plant = _stand_in_model()
    # u = −0.9 x3(k−τ): the linear closed loop's spectral radius is 0.63 at τ = 0 and 1.04 at τ = 3
    K_del = torch.tensor([[0.0, 0.0, -0.9]], dtype=torch.float64)
    policy = PolicyFunction(lambda k, x, x_del: x_del @ K_del.T, 1)
    at = {
        tau: Verifier(plant, ConstantDelay(tau), 0, [0], VerifySettings()).check(policy)[0] for tau in (0, 3)
    }
    assert at[0].verified and not at[3].verified


def test_histories_are_a_members_own_fixed_set():
    plant = _stand_in_model()
    alone = Verifier(plant, ConstantDelay(2), 0, [7], VerifySettings(histories=5))
    inside = Verifier(plant, ConstantDelay(2), 0, [3, 7], VerifySettings(histories=5))
    torch.testing.assert_close(
        alone.phi[0], inside.phi[1], rtol=0, atol=0
    )  # the same alone as in an ensemble
    assert not torch.equal(inside.phi[0], inside.phi[1])
    assert (alone.phi[0, 1:].abs() <= plant.box_x).all() and torch.equal(
        alone.phi[0, 0], plant.initial_history(2)
    )


def test_u_margin_flags_saturating_controllers():
    strict = Verifier(_stand_in_model(), ConstantDelay(2), 0, [0], VerifySettings(u_margin=0.0))
    result = strict.check(_linear([-0.1, -0.6, -1.4]))[0]
    assert result.u_max_ratio > 1 and "max |u|" in result.reason and not result.verified


@pytest.mark.parametrize(
    ("key", "value"), [("histories", -1), ("min_settled", 1.5), ("box_scale", 0.5), ("keep", "first")]
)
def test_bad_settings_name_their_key(key, value):
    with pytest.raises(ConfigError, match=rf"verify\.{key}"):
        VerifySettings(**{key: value})
    with pytest.raises(ConfigError, match=r"verify\.nope"):
        VerifySettings.from_config({"nope": 1})


def test_random_delay_rollouts_follow_the_schedule():
    """Under Rand[a, b] the rollouts see τ(k) as the simulator draws it, not its first value frozen."""
    plant = _stand_in_model()
    K_del = torch.tensor([[0.0, 0.0, -0.9]], dtype=torch.float64)
    policy = PolicyFunction(lambda k, x, x_del: x_del @ K_del.T, 1)
    frozen = Verifier(plant, ConstantDelay(1), 0, [0], VerifySettings()).check(policy)[0]
    varying = Verifier(plant, RandomDelay(1, 4, seed=0), 0, [0], VerifySettings()).check(policy)[0]
    assert frozen.V_mean != varying.V_mean


def test_several_constant_delays_are_each_verified():
    """Under ConstantDelays {1, 4} (blocks longer than the horizon, so one rollout from k = 0 sees only
    τ = 1) a controller that works at τ = 1 and not at τ = 4 fails: every listed delay is checked."""
    from dhp_torch.algorithms.classical import AugmentedLQR
    from dhp_torch.dynamics.delays import ConstantDelays
    from dhp_torch.dynamics.simulate import simulate
    from tests.helpers import known_answer_plant

    plant = known_answer_plant()
    lqr = AugmentedLQR(plant, ConstantDelay(1))  # designed for τ = 1: diverges at τ = 4 (radius 1.05)
    assert not simulate(plant, lqr, ConstantDelay(4)).metrics(plant, 0)["settled"]
    settings = VerifySettings(histories=4)
    alone = Verifier(plant, ConstantDelay(1), 1, [0], settings).check(lqr)[0]
    both = Verifier(plant, ConstantDelays([1, 4], block=1000), 1, [0], settings)
    assert [type(d).__name__ for d in both.schedules()] == ["ConstantDelay", "ConstantDelay"]
    result = both.check(lqr)[0]
    assert alone.verified and alone.rollouts == 5
    assert not result.verified and result.rollouts == 10 and result.settled == 5
    assert "5/10 rollouts" in result.reason


# ------------------------------------------------------------------------------------------------
# the trainer keeps the best verified iterate


def _scripted_checks(monkeypatch, verified_at: set[int]):
    """Verifier.check answers "verified" only at the iterations in ``verified_at`` (cost = 10 − i)."""
    from dhp_torch.training.verify import Verification

    calls = {"i": 0}

    def check(self, controller):
        calls["i"] += 1
        i = calls["i"]
        ok = i in verified_at
        v = Verification(ok, 33, 33 if ok else 0, 33, 0, 0.5, 10.0 - i, 1.0, "" if ok else "0/33 settle")
        return [v] * self.members

    monkeypatch.setattr(Verifier, "check", check)


def test_member_ends_with_its_best_verified_iterate(compose_cfg, tmp_path, monkeypatch):
    snapshots = {}
    from dhp_torch.training.trainer import ADPTrainer

    real = ADPTrainer._verify

    def spy(self, i):
        snapshots[i] = [p.detach().clone() for p in self.action.parameters()]
        return real(self, i)

    monkeypatch.setattr(ADPTrainer, "_verify", spy)
    _scripted_checks(monkeypatch, verified_at={2})  # iteration 2 only (the checks start at i = 1)
    m = train.run(compose_cfg("train", [*FAST, "trainer.i_max=4", "trainer.eps=0"]), out_dir=tmp_path)
    t = m["training"]
    assert t["kept_iteration"] == 2 and t["verified"] and t["status"] == "stopped_at_i_max"
    assert "kept iterate 2" in t["reason"]
    nets, _ = load_networks(tmp_path / "networks.pt")
    for p, q in zip(nets["action"].parameters(), snapshots[2], strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)  # networks.pt holds the kept iterate
    assert not torch.equal(snapshots[2][0], snapshots[3][0])


def test_a_critic_that_stops_changing_is_not_converged_unless_verified(compose_cfg, tmp_path, monkeypatch):
    _scripted_checks(monkeypatch, verified_at=set())
    m = train.run(compose_cfg("train", [*FAST, "trainer.i_max=4", "trainer.eps=1e9"]), out_dir=tmp_path)
    t = m["training"]
    assert t["status"] == "unstable_on_model" and not t["verified"]
    assert "fails on the model: 0/33 settle" in t["reason"]
    assert "converged" not in training_status(t, m)


def test_verification_off_says_unverified(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*FAST, "trainer.i_max=3", "trainer.eps=1e9", "verify.enabled=false"])
    t = train.run(cfg, out_dir=tmp_path)["training"]
    assert t["status"] == "unverified" and t["kept_iteration"] == 1


def test_ensemble_top_level_is_the_ensemble_verdict(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*FAST, "ensemble=2", "trainer.i_max=3"])
    m = train.run(cfg, out_dir=tmp_path)
    t = m["training"]
    assert t["verdict"] == ensemble_verdict(t["members"])["text"]
    assert [x["seed"] for x in t["members"]] == [0, 1]
    on_disk = json.loads((tmp_path / "training.json").read_text())
    assert on_disk["verdict"] == t["verdict"] and "history" in on_disk["members"][0]
    assert "final_change" not in t  # not member 0's record standing for the ensemble


def test_ensemble_verdict_text():
    members = [{"seed": s, "status": "converged", "verified": True} for s in range(4)]
    members.append({"seed": 4, "status": "unstable_on_model", "verified": False})
    v = ensemble_verdict(members)
    assert v["text"] == "converged 4/5 (seed 4: unstable on model)" and v["status"] == "mixed"
    assert v["verified"] == 4 and v["counts"] == {"converged": 4, "unstable_on_model": 1}
    evaluation = {"members": [{"settled": True}] * 3 + [{"settled": False}] * 2}
    assert training_status({"members": members}, evaluation).endswith("; 3/5 settle on the plant")


def test_converged_is_never_printed_for_a_loop_that_does_not_settle():
    t = {"status": "converged", "iterations": 23}
    assert training_status(t, {"settled": True}) == "converged after 23 iterations"
    text = training_status(t, {"settled": False})
    assert "does not settle on the plant" in text and not text.startswith("converged")


def _planted_verifier(
    monkeypatch,
    controller_stuck: list[int],
    reference_stuck: list[int],
    reference_far: tuple[int, ...] = (),
    u_big: tuple[int, ...] = (),
    region: float | None = None,
    **settings,
):
    """A Verifier on Example 1 (φ and 3 box histories, box ±1.5, input box ±2) whose rollouts are
    planted: every rollout settles (x = [1, −1]·0.5^k, |u| = 0.1) except those listed, which stay at
    [1, −1], for the controller and for the reference design respectively. ``reference_far``: the
    reference's rollouts that settle from 4·[1, −1] (inside 5× the box, beyond 2× it); ``u_big``: the
    controller's rollouts with |u| = 5 (2.5× the input box); ``region``: the training region, that
    many times the box."""
    N, H = 100, 4
    reference = PolicyFunction(lambda k, x, x_del: torch.zeros(x.shape[0], 1, dtype=x.dtype), 1)

    def planted(plant, controller, schedule, phi=None, **_):
        decay = 0.5 ** torch.arange(N + 1, dtype=torch.float64)
        x = torch.stack((decay, -decay), -1).expand(H, N + 1, 2).clone()
        for h in reference_stuck if controller is reference else controller_stuck:
            x[h] = torch.tensor([1.0, -1.0], dtype=torch.float64)
        u = torch.full((H, N, 1), 0.1, dtype=torch.float64)
        if controller is reference:
            for h in reference_far:
                x[h] = 4 * x[h]
        else:
            for h in u_big:
                u[h] = 5.0
        return Trajectory(
            x, u, torch.zeros(H, N, 2, dtype=torch.float64), [2] * N, torch.zeros(H, dtype=bool)
        )

    monkeypatch.setattr(verify, "simulate", planted)
    settings = VerifySettings(histories=H - 1, **settings)
    plant = make_plant("example1")
    box = None if region is None else region * plant.box_x
    return Verifier(plant, ConstantDelay(2), 2, [0], settings, reference=lambda: reference, region=box)


@pytest.mark.parametrize(
    ("controller_stuck", "reference_stuck", "verified", "required"),
    [
        ([2], [2], True, 3),  # fails only where the reference design fails too: not required
        ([2], [3], False, 3),  # fails where the reference settles
        ([0], [0], False, 4),  # φ is always required, even where the reference fails from it
        ([1, 2], [2], False, 3),  # one of the two is required
        ([2], [], False, 4),  # the reference settles every rollout: every one is required
    ],
)
def test_the_required_rollouts_are_phi_and_those_the_reference_design_settles(
    monkeypatch, controller_stuck, reference_stuck, verified, required
):
    """``verify.require=reference`` (the default) asks a controller to settle the model from φ and from
    every history the sizing model's LQR settles; ``require=all`` asks every one."""
    v = _planted_verifier(monkeypatch, controller_stuck, reference_stuck).check(
        PolicyFunction(lambda k, x, d: x[:, :1], 1)
    )[0]
    assert (v.verified, v.required, v.settled) == (verified, required, 4 - len(controller_stuck))
    assert v.reference_settled == 4 - len(reference_stuck)
    if not verified:
        assert v.reason.startswith(f"{4 - len(controller_stuck)}/4 rollouts")
        assert ("required:" in v.reason) == (required < 4)
    strict = _planted_verifier(monkeypatch, controller_stuck, reference_stuck, require="all")
    assert not strict.check(PolicyFunction(lambda k, x, d: x[:, :1], 1))[0].verified


@pytest.mark.parametrize(
    ("controller_stuck", "reference_far", "region", "verified", "required"),
    [
        ([2], (2,), 2.0, True, 3),  # the reference leaves the training region from 2: not required
        ([2], (2,), None, False, 4),  # no region given: every rollout the reference settles counts
        ([2], (2,), 3.0, False, 4),  # 4 × [1, −1] is inside 3 × ±1.5: required
        ([0], (0,), 2.0, False, 4),  # φ is always required
        ([2], (3,), 2.0, False, 3),  # it fails where the reference stays in the region
    ],
)
def test_a_history_from_which_the_reference_leaves_the_training_region_is_not_required(
    monkeypatch, controller_stuck, reference_far, region, verified, required
):
    """Where the sizing model's LQR settles the model only through states beyond the region the
    training fits its networks on (``successor_scale`` × the box), the check is of the model's
    extrapolation, and the history is not required (strong_bilinear_cubic: from 9 of 33 histories
    the reference passes 2-4× the box)."""
    verifier = _planted_verifier(monkeypatch, controller_stuck, [], reference_far, region=region)
    v = verifier.check(PolicyFunction(lambda k, x, d: x[:, :1], 1))[0]
    assert (v.verified, v.required) == (verified, required)


@pytest.mark.parametrize(
    ("controller_stuck", "u_big", "reference_stuck", "verified"),
    [
        ([2], (2,), [2], True),  # large |u| only on a history that is not required
        ([], (2,), [2], True),  # the same where the controller settles it: the reference is asked
        ([2], (3,), [2], False),  # on a required one
        ([], (0,), [0], False),  # on φ, always required
        ([], (1,), [], False),  # the reference settles every history: every one is required
    ],
)
def test_the_input_bound_is_judged_on_the_required_rollouts(
    monkeypatch, controller_stuck, u_big, reference_stuck, verified
):
    """max |u| ≤ (1 + u_margin) × the input box is asked where the rollouts must settle, as the
    settling is: on a history no reference design settles the controller's |u| is not judged."""
    verifier = _planted_verifier(monkeypatch, controller_stuck, reference_stuck, u_big=u_big)
    v = verifier.check(PolicyFunction(lambda k, x, d: x[:, :1], 1))[0]
    assert v.verified == verified
    assert ("max |u|" in v.reason) == (not verified)
    assert v.u_max_ratio == pytest.approx(2.5 if not verified else 0.05)


def test_strong_bilinear_cubic_converges_once_the_histories_beyond_the_training_region_are_not_required():
    """The suite's strong_bilinear_cubic (Ad ≠ 0, F = 0.5, γ² = 0.1, τ = 2) with the defaults, seed 0:
    from 9 of the 33 histories the sizing model's LQR settles the model only through states 2-4× the
    box. Judged on them, the critic stopped changing at iteration 35 with its controller refused
    (``unstable_on_model``: 28 of 30 required, max |u| 8.76× the input box, both there); now the
    training region (``successor_scale`` × ``state_scale`` × the box) bounds the required ones."""
    agent = DHP(strong_bilinear_cubic(), 2, seed=0).learn()
    s = agent.run_settings.trainer
    region = agent.trainer.verifier.region
    assert torch.equal(region, s.successor_scale * s.state_scale * agent.trainer.model_plant.box_x)
    assert agent.training["status"] == "converged"
    assert agent.training["verification"]["verified"]


def test_a_controller_that_settles_every_rollout_never_asks_for_the_reference(monkeypatch):
    asked = []
    verifier = _planted_verifier(monkeypatch, [], [1])
    inner = verifier.reference
    verifier.reference = lambda: asked.append(1) or inner()
    v = verifier.check(PolicyFunction(lambda k, x, d: x[:, :1], 1))[0]
    assert v.verified and v.required is None and v.reference_settled is None and not asked


OMEGAS = (0.5, 0.9, 1.3, 2.0, 2.6, 3.0)
"""A clock of its own per member: a subset that kept the wrong members' ω would show it."""


def _ensemble_on_its_model(E: int, hidden: int, phase: int = 0):
    """A verifier of E random model members and a controller of E random action members (seeded);
    ``phase`` ≥ 1: phase-aware, member j reading a clock of frequency OMEGAS[j]."""
    torch.manual_seed(3)
    plant = make_plant("example2")
    omega = OMEGAS[:E] if phase else None
    model = ModelNet(plant.n, plant.m, hidden=hidden, init=0.3, members=E, phase=phase, omega=omega)
    view = build_state("current", plant.n, 2, phase=phase)
    view = view.with_clock(omega) if phase else view
    action = ActionNet(view.action_in, plant.m, hidden=hidden, init=0.3, members=E, phase=phase)
    verifier = Verifier(ModelPlant(model, plant), ConstantDelay(2), 0, list(range(E)), VerifySettings())
    return verifier, NetworkController(action, view)


@pytest.mark.parametrize("phase", [0, 1])
def test_the_running_members_alone_are_rolled_out_to_the_whole_batchs_last_bit(phase):
    """A subset of an ensemble's members is rolled out without the others (parity_batch), and every
    judged member's rollouts and verification are those of the whole batch bit for bit: the shapes
    here (11 hidden units) are ones where this BLAS gives a member other bits at a place of the other
    parity, so a plain selection of the running members fails this test (7.9 % of the entries). A
    phase-aware member keeps its own clock (a subset with the others' ω fails it too)."""
    E = 6
    verifier, controller = _ensemble_on_its_model(E, hidden=11, phase=phase)
    full = verifier.rollouts(controller, list(range(E)))
    whole = verifier.check(controller)
    for subset in ([5], [0], [1, 2], [3], [0, 3, 4], [1, 2, 3, 5], [2, 5], [1, 3, 4, 5], [5, 2, 3]):
        src, rows = verify.parity_batch(subset)
        assert [src[r] for r in rows] == subset and len(src) < E + 1
        assert all(place % 2 == j % 2 for place, j in zip(rows, subset, strict=True))
        part = verifier.rollouts(controller, subset)
        for a, b in zip(part, full, strict=True):
            torch.testing.assert_close(a, b[subset], rtol=0, atol=0, equal_nan=True)
        checked = verifier.check(controller, members=subset)
        assert [checked[j] is None for j in range(E)] == [j not in subset for j in range(E)]
        assert all(checked[j].as_dict() == whole[j].as_dict() for j in subset)
