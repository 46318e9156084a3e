"""When a state counts as diverged: one limit shared by the simulator and the plants' checks."""

from __future__ import annotations

from dhp_torch.core.constants import DIVERGENCE_LIMIT

__all__ = ["DIVERGENCE_LIMIT"]
