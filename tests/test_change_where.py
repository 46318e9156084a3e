"""Where the critic still changes: :meth:`CriticChange.where`, and the line of a member that stops at
i_max (the change's share on the states where it is largest, the largest one's x(k), how far out in the
box they lie)."""

from __future__ import annotations

import logging
import re

import torch

from dhp_torch import DHP
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.dynamics.state import CurrentState
from dhp_torch.models.networks import CriticNet
from dhp_torch.training.change import CriticChange
from tests.test_security import TINY

CORNER = torch.tensor([0.9, 0.8])  # x(k) near the box's corner: the change the test plants
BOX = torch.tensor([1.0, 1.0])


class Changed(CriticNet):
    """``base``'s λ̂ plus a narrow bump around CORNER in x(k) (``bump``), or plus 1 everywhere: a critic
    that changed there alone, or the same everywhere."""

    def __init__(self, base: CriticNet, bump: bool = True) -> None:
        super().__init__(2, 2)
        self.load_state_dict(base.state_dict())
        self.bump = bump

    def forward(self, z: torch.Tensor, *rest) -> torch.Tensor:
        near = torch.exp(-(((z[..., :2] - CORNER) / 0.15) ** 2).sum(-1, keepdim=True))
        return super().forward(z, *rest) + (near if self.bump else torch.ones_like(near))


def _change(seed: int = 0) -> CriticChange:
    """The change's 256 states at τ = 2 (x(k) and x(k−τ) drawn apart) in the paper's view, x(k) alone."""
    change = CriticChange(BOX, 3, ConstantDelay(2), 256, [torch.Generator().manual_seed(seed)])
    change.bind(CurrentState(2))
    return change


def test_a_change_planted_near_one_corner_is_found_there_and_named_by_x_k():
    torch.manual_seed(0)
    change, base = _change(), CriticNet(2, 2)
    change(Changed(base), base)
    line = change.where(0)
    share, largest, near, everywhere = re.match(
        r"(\d+)% of the last change is on the 26 of its 256 states where it is largest "
        r"\(the largest at x\(k\) = \[(.*)\]\), which lie at ([\d.]+) of the box on average "
        r"\(all: ([\d.]+)\)",
        line,
    ).groups()
    assert int(share) >= 90  # the bump is narrow: nearly all of the change on a tenth of the states
    x = torch.tensor([float(v) for v in largest.split(", ")])
    assert (x - CORNER).abs().max() < 0.2  # x(k), the critic's input, not x(k−τ)
    assert float(near) > float(everywhere) + 0.15  # out towards the edge, beyond the set's mean


def test_a_change_the_same_everywhere_is_not_called_concentrated_and_none_before_the_first():
    change, base = _change(1), CriticNet(2, 2)
    assert change.where(0) == ""
    change(Changed(base, bump=False), base)
    assert change.where(0).startswith("10% of the last change is on the 26 of its 256 states")


def test_a_member_stopped_at_i_max_says_where_its_critic_still_changed(caplog):
    """Example 2 (Ad ≠ 0, γ² > 0, τ = 2) stopped at i_max = 2: the reason and the warning carry where."""
    with caplog.at_level(logging.WARNING):
        agent = DHP("example2", 2, seed=0, eps=0.0, **TINY).learn()
    t = agent.training
    assert t["status"] == "stopped_at_i_max"
    assert re.match(r"\d+% of the last change is on the \d+ of its 4 states where it is largest", t["reason"])
    assert "stopped at i_max=2 without converging" in caplog.text and t["reason"].split(";")[0] in caplog.text
