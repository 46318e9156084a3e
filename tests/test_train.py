"""End-to-end: python -m dhp_torch.train on every plant (tiny), artifacts, reuse, divergence."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from dhp_torch import evaluate, train
from dhp_torch.config import ConfigError
from dhp_torch.runs.checkpoint import load_networks

TINY = [
    "model.samples=400",
    "model.iterations=3",
    "trainer.i_max=2",
    "trainer.states=64",
    "trainer.newton_steps=2",
    "trainer.fit_iterations=5",
    "trainer.eval_states=16",
    "trainer.progress=false",
    "algo.uncertainty=none",  # certainty equivalence as given: the sized mode has tests/test_spread.py
]
FAST = [*TINY, "eval.figures=false"]  # the tests that read no figure: trajectory.csv and metrics.json only


@pytest.mark.parametrize("plant", ["example1", "example2", "reactor"])
def test_train_smoke_every_plant(compose_cfg, tmp_path, plant):
    cfg = compose_cfg("train", [f"plant={plant}", *TINY])
    metrics = train.run(cfg, out_dir=tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk == metrics
    for key in ("settling_time", "steady_state_error_pct", "cost", "diverged", "horizon"):
        assert key in on_disk
    assert on_disk["training"]["iterations"] == 2 and on_disk["model"]["samples"] == 400
    assert on_disk["model"]["val_mse"] > 0
    history = json.loads((tmp_path / "training.json").read_text())["history"]
    assert [h["i"] for h in history] == [0, 1] and history[0]["V_model"] is not None
    with open(tmp_path / "trajectory.csv") as fh:
        assert len(list(csv.DictReader(fh))) == cfg.plant.horizon + 1
    nets, meta = load_networks(tmp_path / "networks.pt")
    assert set(nets) == {"model", "critic", "action"} and meta["algo"] == "dhp"
    assert (tmp_path / "model.pt").exists() and (tmp_path / "states.png").exists()
    assert list(tmp_path.glob("events.out.tfevents.*"))


def test_tensorboard_tags(compose_cfg, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train.run(compose_cfg("train", [*FAST, "trainer.true_rollout=true"]), out_dir=tmp_path)
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    scalars = set(acc.Tags()["scalars"])
    assert {
        "model/train_loss",
        "model/val_loss",
        "critic/loss",
        "action/loss",
        "iter/lambda_change",
        "iter/V_model",
        "diagnostic/V_true",
        "eval/cost",
    } <= scalars
    assert len(acc.Scalars("iter/V_model")) == 2
    assert "eval/states" in acc.Tags()["images"]
    assert acc.Tags()["tensors"]  # the resolved config as text


def test_hdp_logs_its_own_value(compose_cfg, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    m = train.run(compose_cfg("train", ["algo=hdp", *FAST]), out_dir=tmp_path)
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    assert {"iter/value_change", "iter/V_critic", "iter/V_model"} <= set(acc.Tags()["scalars"])
    history = json.loads((tmp_path / "training.json").read_text())["history"]
    assert all(h["V_critic"] is not None for h in history) and m["controller"] == "hdp"


def test_reevaluate_run_dir_and_reuse_model(compose_cfg, tmp_path):
    run_dir = tmp_path / "run"
    first = train.run(compose_cfg("train", ["plant=example2", *FAST]), out_dir=run_dir)
    # same delay: the re-evaluation reproduces the training run's evaluation exactly
    ev = evaluate.run(
        compose_cfg("evaluate", ["plant=example2", "controller=trained", f"controller.run_dir={run_dir}"]),
        out_dir=tmp_path / "ev",
    )
    assert ev["cost"] == pytest.approx(first["cost"], rel=1e-12)
    # another delay schedule and uncertainty
    ev2 = evaluate.run(
        compose_cfg(
            "evaluate",
            [
                "plant=example2",
                "controller=trained",
                "delay=random",
                "plant.uncertainty.kind=random",
                f"controller.run_dir={run_dir}",
            ],
        ),
        out_dir=tmp_path / "ev2",
    )
    assert ev2["delay"] == "Rand[1,5]"
    # a saved model is reused instead of re-identified
    second = train.run(
        compose_cfg("train", ["plant=example2", *FAST, f"model.checkpoint={run_dir}/model.pt"]),
        out_dir=tmp_path / "reuse",
    )
    a, _ = load_networks(run_dir / "model.pt")
    b, _ = load_networks(tmp_path / "reuse" / "networks.pt")
    for p, q in zip(a["model"].parameters(), b["model"].parameters(), strict=True):
        assert torch.equal(p, q)
    assert second["model"] == {"checkpoint": f"{run_dir}/model.pt"}


def test_trained_controller_on_wrong_plant_is_refused(compose_cfg, tmp_path):
    train.run(compose_cfg("train", ["plant=example2", *FAST]), out_dir=tmp_path / "run")
    cfg = compose_cfg(
        "evaluate", ["plant=example1", "controller=trained", f"controller.run_dir={tmp_path}/run"]
    )
    with pytest.raises(ConfigError, match="add plant=example2"):
        evaluate.run(cfg, out_dir=tmp_path / "ev")


def test_missing_model_checkpoint_fails_before_training(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*FAST, f"model.checkpoint={tmp_path}/nope.pt"])
    with pytest.raises(ConfigError, match=r"model\.checkpoint") as info:
        train.run(cfg, out_dir=tmp_path / "run")
    assert "no such file" in str(info.value)
    assert not (tmp_path / "run" / "networks.pt").exists()


def test_evaluation_delay_differs_from_training_delay(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*FAST, "delay@eval.delay=random", "eval.delay.a=4", "eval.delay.b=8"])
    m = train.run(cfg, out_dir=tmp_path)
    assert m["train_delay"] == "tau=2" and m["delay"] == "Rand[4,8]"
    # eval.figures=false: the evaluation's files without states.png and the τ(k) figure it would draw
    assert (tmp_path / "trajectory.csv").is_file() and not list(tmp_path.glob("*.png"))


def test_diverging_training_stops_and_keeps_its_work(compose_cfg, tmp_path, capsys, monkeypatch):
    """Fault injection: the critic target becomes non-finite at the third iteration."""
    from dhp_torch.algorithms.dhp import DHP

    calls = {"n": 0}
    real = DHP.critic_target

    def faulty(self, *args):
        calls["n"] += 1
        target = real(self, *args)
        return target * float("inf") if calls["n"] == 3 else target

    monkeypatch.setattr(DHP, "critic_target", faulty)
    # without the verification nothing earlier is kept: the run has no controller to evaluate
    cfg = compose_cfg("train", [*FAST, "trainer.i_max=5", "verify.enabled=false"])
    metrics = train.run(cfg, out_dir=tmp_path)
    assert metrics["diverged"] and metrics["training_diverged"] and calls["n"] == 3  # stopped at once
    assert metrics["settling_time"] is None and metrics["cost"] is None
    assert "exploding critic target" in metrics["training"]["reason"]
    assert "training diverged: exploding critic target" in capsys.readouterr().err
    training = json.loads((tmp_path / "training.json").read_text())
    assert training["diverged"] and training["iterations"] == 2
    nets, meta = load_networks(tmp_path / "networks.pt")  # the last good iteration's networks
    assert meta["iterations"] == [2] and all(torch.isfinite(p).all() for p in nets["critic"].parameters())
    assert list(tmp_path.glob("events.out.tfevents.*")) and (tmp_path / "model.pt").exists()


def test_non_finite_identification_is_a_divergence(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*FAST, "plant.f=tests.helpers:nan_nonlinearity"])
    metrics = train.run(cfg, out_dir=tmp_path)
    assert metrics["diverged"] and "model identification" in metrics["training"]["reason"]


def test_training_is_reused_across_evaluation_delays(compose_cfg, tmp_path):
    cache = tmp_path / "cache"
    common = [*FAST, f"train_cache={cache}"]
    first = train.run(compose_cfg("train", [*common, "delay@eval.delay=tau1"]), out_dir=tmp_path / "a")
    second = train.run(compose_cfg("train", [*common, "delay@eval.delay=rand1_5"]), out_dir=tmp_path / "b")
    assert (
        "reused_from" not in first["training"] and second["training"]["reused_from"] == first["train_cache"]
    )
    assert second["delay"] == "Rand[1,5]" and first["delay"] == "tau=1"
    assert second["model"] == first["model"] and first["model"]["samples"] == 400
    a, _ = load_networks(tmp_path / "a" / "networks.pt")
    b, _ = load_networks(tmp_path / "b" / "networks.pt")
    for p, q in zip(a["action"].parameters(), b["action"].parameters(), strict=True):
        assert torch.equal(p, q)
    # the re-evaluated controller is the stored one: same delay, same numbers
    third = train.run(compose_cfg("train", [*common, "delay@eval.delay=tau1"]), out_dir=tmp_path / "c")
    assert third["cost"] == first["cost"] and third["settling_time"] == first["settling_time"]
    # another seed is another training
    other = train.run(compose_cfg("train", [*common, "seed=1"]), out_dir=tmp_path / "d")
    assert other["train_cache"] != first["train_cache"] and "reused_from" not in other["training"]


@pytest.mark.parametrize("algo", ["lqr", "output_feedback", "guaranteed_cost"])
def test_classical_algorithms_through_train(compose_cfg, tmp_path, algo):
    plant = "example2"
    overrides = [f"plant={plant}", f"algo={algo}", "eval.figures=false"]
    m = train.run(compose_cfg("train", overrides), out_dir=tmp_path / "t")
    e = evaluate.run(
        compose_cfg("evaluate", [f"plant={plant}", f"controller={algo}"]), out_dir=tmp_path / "e"
    )
    assert m["controller"] == algo and m["training"] is None
    assert m["cost"] == e["cost"] and m["settling_time"] == e["settling_time"]
    assert (tmp_path / "t" / "trajectory.csv").is_file() and not list((tmp_path / "t").glob("*.png"))


def _explode_V_model_at_iteration_3(monkeypatch, iterations: int = 1, also: tuple[int, ...] = ()) -> None:
    """Fault injection: V_i(x0) on the model is reported 10⁴ times larger at iteration 3 (and at the
    ``iterations`` − 1 after it, and at the iterations ``also``)."""
    from dhp_torch.training.trainer import ADPTrainer

    real, calls = ADPTrainer.rollout_costs, {"n": 0}
    at = {*range(3, 3 + iterations), *also}

    def exploding(self, zero=False):
        V_model, V_true = real(self, zero)
        calls["n"] += 1
        return ([v * 1e4 for v in V_model] if calls["n"] - 1 in at else V_model), V_true

    monkeypatch.setattr(ADPTrainer, "rollout_costs", exploding)


def test_an_exploding_value_is_a_divergence_even_below_the_state_limit(compose_cfg, tmp_path, monkeypatch):
    """V_i(x0) on the model 10⁴ times its first value (states still under 1e6) with trainer.patience=1
    (the paper's sizing): diverged at that iteration, with a reason."""
    _explode_V_model_at_iteration_3(monkeypatch)
    off = ["trainer.i_max=6", "trainer.eps=0", "verify.enabled=false", "trainer.patience=1"]
    m = train.run(compose_cfg("train", [*FAST, *off]), out_dir=tmp_path)
    assert m["training"]["status"] == "diverged" and m["training"]["iterations"] == 4
    assert "V_i(x0) on the model exploded" in m["training"]["reason"] and m["diverged"]


def test_one_exploding_iterate_does_not_stop_the_default_run(compose_cfg, tmp_path, monkeypatch):
    """The default (trainer.patience: null, 3 when the run sizes its settings): one exploding iterate
    is not a divergence, the iteration goes on to i_max; training.json records the patience it ran."""
    _explode_V_model_at_iteration_3(monkeypatch)
    off = ["trainer.i_max=6", "trainer.eps=0", "verify.enabled=false"]
    m = train.run(compose_cfg("train", [*FAST, *off]), out_dir=tmp_path)
    assert m["training"]["status"] == "stopped_at_i_max" and m["training"]["iterations"] == 6
    assert not m["diverged"]
    assert json.loads((tmp_path / "training.json").read_text())["patience"] == 3


def test_an_explosion_that_lasts_the_patience_is_a_divergence(compose_cfg, tmp_path, monkeypatch):
    """Three exploding iterates in a row under the default: diverged at the third, saying so; the
    paper's sizing stops at the first."""
    _explode_V_model_at_iteration_3(monkeypatch, iterations=3)
    off = ["trainer.i_max=8", "trainer.eps=0", "verify.enabled=false"]
    m = train.run(compose_cfg("train", [*FAST, *off]), out_dir=tmp_path / "sized")
    assert m["training"]["status"] == "diverged" and m["training"]["iterations"] == 6
    assert "for 3 iterations in a row" in m["training"]["reason"] and m["diverged"]
    _explode_V_model_at_iteration_3(monkeypatch, iterations=3)
    m = train.run(compose_cfg("train", [*FAST, *off, "sizing=paper"]), out_dir=tmp_path / "paper")
    assert m["training"]["status"] == "diverged" and m["training"]["iterations"] == 4


def test_the_patience_counts_explosions_in_a_row(compose_cfg, tmp_path, monkeypatch):
    """Two exploding iterates with a sound one between them are not two in a row: trainer.patience=2
    lets the member go on to i_max."""
    _explode_V_model_at_iteration_3(monkeypatch, also=(5,))
    off = ["trainer.i_max=7", "trainer.eps=0", "verify.enabled=false", "trainer.patience=2"]
    m = train.run(compose_cfg("train", [*FAST, *off]), out_dir=tmp_path)
    assert m["training"]["status"] == "stopped_at_i_max" and m["training"]["iterations"] == 7


def test_a_diverged_member_ends_with_its_verified_iterate(compose_cfg, tmp_path, monkeypatch):
    """The same explosion with the verification on: the member ends with its last verified iterate
    before it, says so, and that controller is evaluated (a member with none would count as failed)."""
    _explode_V_model_at_iteration_3(monkeypatch)
    cfg = compose_cfg(
        "train", [*FAST, "trainer.i_max=6", "trainer.eps=0", "verify.keep=last", "trainer.patience=1"]
    )
    m = train.run(cfg, out_dir=tmp_path)
    t = m["training"]
    assert t["status"] == "diverged" and t["iterations"] == 4 and t["verified"]
    assert t["kept_iteration"] == 2 and "kept iterate 2" in t["reason"]
    assert not m["training_diverged"] and m["cost"] is not None  # evaluated
    _, meta = load_networks(tmp_path / "networks.pt")
    assert meta["iterations"] == [4]
