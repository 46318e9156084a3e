"""No oracle in the loop (issue 38, item 4): the iteration never steps the true plant unless the user
switches on the diagnostic ``trainer.true_rollout``, and switching it on changes no other number."""

from __future__ import annotations

import logging

import pytest

from dhp_torch.api import DHP
from dhp_torch.plants.delayed_linear import DelayedLinearPlant
from dhp_torch.training.callbacks import TAG_V_TRUE, LogCallback, log_iteration
from dhp_torch.training.trainer import ADPTrainer, TrainerSettings
from tests.test_security import TINY


def _count_true_steps_in_loop(monkeypatch) -> dict:
    """Count the true plant's steps taken inside :meth:`ADPTrainer.run` (identification and the final
    evaluation sample the plant legitimately; the loop must not)."""
    calls, inside = {"n": 0}, {"on": False}
    real_step, real_run = DelayedLinearPlant.step, ADPTrainer.run

    def step(self, *args, **kwargs):
        calls["n"] += inside["on"]
        return real_step(self, *args, **kwargs)

    def run(self, *args, **kwargs):
        inside["on"] = True
        try:
            return real_run(self, *args, **kwargs)
        finally:
            inside["on"] = False

    monkeypatch.setattr(DelayedLinearPlant, "step", step)
    monkeypatch.setattr(ADPTrainer, "run", run)
    return calls


def test_the_default_loop_never_steps_the_true_plant(monkeypatch):
    assert TrainerSettings().true_rollout is False
    calls = _count_true_steps_in_loop(monkeypatch)
    agent = DHP("example1", 2, seed=0, **TINY).learn()
    assert calls["n"] == 0
    assert all(row["V_true"] is None for row in agent._record["history"])
    DHP("example1", 2, seed=0, **TINY, true_rollout=True).learn()
    assert calls["n"] > 0  # the counter sees the diagnostic's rollouts


def test_the_diagnostic_changes_no_other_number():
    off = DHP("example1", 2, seed=0, **TINY).learn()._record["history"]
    on = DHP("example1", 2, seed=0, **TINY, true_rollout=True).learn()._record["history"]
    assert all(isinstance(row["V_true"], float) for row in on)
    drop = ("V_true", "seconds")
    assert [{k: v for k, v in r.items() if k not in drop} for r in off] == [
        {k: v for k, v in r.items() if k not in drop} for r in on
    ]


def test_a_bad_switch_is_one_line_naming_its_key():
    from dhp_torch.config import ConfigError

    with pytest.raises(ConfigError) as info:
        TrainerSettings(true_rollout="maybe")
    assert info.value.key == "trainer.true_rollout"


class _Writer:
    def __init__(self) -> None:
        self.tags: list[str] = []

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        self.tags.append(tag)


def test_tensorboard_and_the_log_label_v_true_a_diagnostic(caplog):
    writer = _Writer()
    log_iteration(writer, "lambda_change", {"i": 0, "V_model": 1.0, "V_true": 2.0})
    assert TAG_V_TRUE == "diagnostic/V_true" and TAG_V_TRUE in writer.tags
    assert not any(t.startswith("iter/V_true") for t in writer.tags)

    class Row:
        i, change, relative_change, V_model, V_true, critic_loss, action_loss, seconds = (
            1,
            0.1,
            0.1,
            1.0,
            2.0,
            0.0,
            0.0,
            0.0,
        )

    class Names:
        name, change_name = "dhp", "lambda_change"

    class Loop:
        members, settings, algo = 1, TrainerSettings(true_rollout=True), Names

    with caplog.at_level(logging.INFO, logger="dhp_torch.training.trainer"):
        LogCallback().on_iteration_end(Loop, [(0, Row)])
        Loop.settings = TrainerSettings()
        Row.V_true = None
        LogCallback().on_iteration_end(Loop, [(0, Row)])
    on, off = caplog.messages
    assert "V_true (diagnostic, true plant) 2.0000" in on
    assert "V_true" not in off
