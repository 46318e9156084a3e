"""Shared fixtures: compose configs through Hydra's compose API, found by package location."""

from __future__ import annotations

import os
from collections.abc import Callable

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig

from dhp_torch.config import CONFIG_DIR
from dhp_torch.config.schema import research_overrides

if os.environ.get("PYTEST_XDIST_WORKER"):  # `pytest -n 2`: one torch thread per worker, not one per core each
    torch.set_num_threads(1)


@pytest.fixture
def compose_cfg() -> Callable[..., DictConfig]:
    """compose_cfg("evaluate", ["plant=example2"]) → the composed config."""

    def _compose(name: str, overrides: list[str] | None = None, return_hydra_config: bool = False):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            if name == "train":  # as the app does: a research key=value becomes ++key=value
                overrides = research_overrides(overrides or [])
            return compose(name, overrides=overrides or [], return_hydra_config=return_hydra_config)

    yield _compose
    GlobalHydra.instance().clear()


@pytest.fixture(autouse=True)
def _seeded() -> None:
    torch.manual_seed(0)


@pytest.fixture(autouse=True)
def _one_thread_per_worker():
    """A test that runs an app (``threads: null`` → every core) leaves torch at 2 threads in its
    worker; under ``pytest -n 2`` the next tests there would run 2 × 2 threads on 2 cores, which
    slowed single tests tenfold (a 9 s training took 142 s). Each test starts at one thread again."""
    yield
    if os.environ.get("PYTEST_XDIST_WORKER"):
        torch.set_num_threads(1)
