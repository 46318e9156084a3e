"""Errors that both sides of the training pipeline raise and catch (identification, trainer, apps)."""

from __future__ import annotations


class TrainingDivergedError(RuntimeError):
    """A non-finite loss, an exploding target or rollout: training stops at once, keeping its work."""
