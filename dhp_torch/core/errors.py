"""Errors that both sides of the training pipeline raise and catch (identification, trainer, apps)."""

from __future__ import annotations


class TrainingDivergedError(RuntimeError):
    """A non-finite loss, an exploding target or rollout: training stops at once, keeping its work."""


class ConfigError(ValueError):
    """A configuration value a user can get wrong; the message names the key."""

    def __init__(self, key: str, problem: str) -> None:
        self.key, self.problem = key, problem
        super().__init__(f"config key '{key}': {' '.join(problem.split())}")  # always one line

    def __reduce__(self):
        """Pickled with its key and problem: an error raised in a worker process (the benchmark suite's
        cells, a joblib sweep) reaches the parent as itself, not as a broken process pool."""
        return type(self), (self.key, self.problem)
