"""When a state counts as diverged: one limit shared by the simulator and the plants' checks."""

from __future__ import annotations

DIVERGENCE_LIMIT = 1e6
"""A state beyond this magnitude (or non-finite) marks a run as diverged (see README, Metrics)."""
