"""The pipeline's stages on their own (dhp_torch/pipeline/): small inputs, known outputs, no training."""

from __future__ import annotations

import torch

from dhp_torch import make_delay, make_plant
from dhp_torch.models.networks import ActionNet
from dhp_torch.pipeline.evaluate import diverged_metrics, evaluate_trained, evaluation
from dhp_torch.runs.checkpoint import NetworkController

CONVERGED = {"status": "converged", "verified": True, "iterations": 5}
DIVERGED = {"status": "diverged", "verified": False, "iterations": 5}


def _two_members():
    plant = make_plant("example1")
    delay = make_delay(2, plant)
    plant.initial_history(delay.bound)
    torch.manual_seed(0)
    return plant, delay, NetworkController(ActionNet(in_dim=4, m=1, members=2), None, "dhp")


def test_a_diverged_member_counts_as_a_failure_beside_an_evaluated_one():
    plant, delay, controller = _two_members()
    training = {"members": [CONVERGED, DIVERGED]}
    metrics, traj = evaluate_trained(plant, controller, delay, [7, 8], training, {}, "tau=2")
    closed_loop, _ = evaluation(plant, controller, delay, seeds=[7, 8])
    first, second = metrics["members"]
    assert first == closed_loop["members"][0]  # evaluated as itself
    assert second == {"seed": 8, **diverged_metrics(plant)}  # a failure, not its closed loop
    assert metrics["summary"]["diverged"] == 1 + closed_loop["members"][0]["diverged"]
    assert traj is not None and metrics["training_diverged"] is False and metrics["ensemble"] == 2


def test_when_every_member_diverged_there_is_nothing_to_evaluate():
    plant, delay, controller = _two_members()
    training = {"members": [DIVERGED, DIVERGED]}
    metrics, traj = evaluate_trained(plant, controller, delay, [7, 8], training, {}, "tau=2")
    assert traj is None and metrics["training_diverged"] is True and metrics["diverged"] is True
    assert [m["cost"] for m in metrics["members"]] == [None, None] and metrics["train_delay"] == "tau=2"
