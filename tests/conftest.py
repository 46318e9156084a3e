"""Shared fixtures: compose configs through Hydra's compose API, found by package location."""

from __future__ import annotations

import copy
import gc
import hashlib
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig

import dhp_torch
from dhp_torch import DHP, train
from dhp_torch.config import CONFIG_DIR
from dhp_torch.config.schema import research_overrides
from tests.test_api import TINY as TINY_AGENT
from tests.test_security import TINY as TINY_RUN

if os.environ.get("PYTEST_XDIST_WORKER"):  # `pytest -n 2`: one torch thread per worker, not one per core each
    torch.set_num_threads(1)


YOUNG_GENERATION = 10_000
"""Objects allocated between two collections of the youngest generation (Python's default is 700)."""


def pytest_collection_finish(session: pytest.Session) -> None:
    """A tenth of a test process's CPU went to the garbage collector, most of it walking the objects that
    live for the whole session (torch, Hydra, the collected test modules): they are frozen out of its
    passes once collected, and the youngest generation is collected after 10 000 allocations rather than
    700. Nothing a test computes depends on when the collector runs."""
    gc.freeze()
    gc.set_threshold(YOUNG_GENERATION, 10, 10)


_COMPOSED: dict[tuple, DictConfig] = {}
"""Composed configs of this process by (name, overrides, cwd): a tiny training spends half its time in
Hydra's compose, and many tests compose the same settings; each caller gets its own copy."""


def compose_config(name: str, overrides: list[str] | None = None, return_hydra_config: bool = False):
    """compose_config("evaluate", ["plant=example2"]) → the composed config (for fixtures of a wider
    scope than :func:`compose_cfg`'s); a deep copy of the one composed first with the same arguments."""
    GlobalHydra.instance().clear()
    if name == "train":  # as the app does: a research key=value becomes ++key=value
        overrides = research_overrides(overrides or [])
    overrides = list(overrides or [])
    key = (name, tuple(overrides), return_hydra_config, str(CONFIG_DIR), os.getcwd())
    if key not in _COMPOSED:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            _COMPOSED[key] = compose(name, overrides=overrides, return_hydra_config=return_hydra_config)
    return copy.deepcopy(_COMPOSED[key])


@pytest.fixture
def compose_cfg() -> Callable[..., DictConfig]:
    """compose_cfg("evaluate", ["plant=example2"]) → the composed config."""
    yield compose_config
    GlobalHydra.instance().clear()


@pytest.fixture(autouse=True)
def _seeded() -> None:
    torch.manual_seed(0)


@pytest.fixture(autouse=True)
def _logging_as_found():
    """A test that runs a Hydra app in this process (tests/test_bad_input.py) leaves Hydra's job logging
    behind: handlers on the test's captured stderr, closed after it. A later test that logs (the
    operating box's line) then prints "--- Logging error ---" into its own stderr. Each test ends with
    the loggers as it found them."""
    manager = logging.Logger.manager.loggerDict
    loggers = [logging.getLogger(), *(g for g in manager.values() if isinstance(g, logging.Logger))]
    found = [(g, g.level, list(g.handlers), g.disabled, g.propagate) for g in loggers]
    yield
    for g, level, handlers, disabled, propagate in found:
        g.setLevel(level)
        g.handlers[:] = handlers
        g.disabled, g.propagate = disabled, propagate


@pytest.fixture(autouse=True)
def _one_thread_per_worker():
    """A test that runs an app (``threads: null`` → every core) leaves torch at 2 threads in its
    worker; under ``pytest -n 2`` the next tests there would run 2 × 2 threads on 2 cores, which
    slowed single tests tenfold (a 9 s training took 142 s). Each test starts at one thread again."""
    yield
    if os.environ.get("PYTEST_XDIST_WORKER"):
        torch.set_num_threads(1)


# Trained fixtures shared by the whole session ------------------------------------------------------
# The same tiny trainings served several test modules, each training its own copy (and under
# ``pytest -n 2`` each worker again). They are trained once here; a saved run is also kept on disk
# under pytest's cache, named by the hash of its settings, the package's code and configs and the torch
# version, so the other xdist worker (and the next session, while nothing changed) reads the same one.

PACKAGE_DIR = Path(dhp_torch.__file__).parent


def content_key(settings: dict) -> str:
    """The hash of ``settings``, every ``.py``/``.yaml`` file of the package and of its configs (path and
    bytes), and the torch version: a cached training is reused only while all of them are unchanged."""
    h = hashlib.sha256(repr(sorted(settings.items())).encode())
    h.update(torch.__version__.encode())
    for label, folder in (("package", PACKAGE_DIR), ("configs", CONFIG_DIR)):  # configs/ sits beside it
        for f in sorted(p for p in folder.rglob("*") if p.suffix in (".py", ".yaml")):
            h.update(f"{label}/{f.relative_to(folder)}".encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:24]


def trained_runs_root(config: pytest.Config, tmp_path_factory) -> Path:
    """The folder of the cached trainings: under pytest's cache, or without one (``-p no:cacheprovider``)
    one folder for the whole session, so that a training is reused within the session either way."""
    cache = getattr(config, "cache", None)
    if cache is not None:
        return cache.mkdir("trained-runs")
    root = tmp_path_factory.getbasetemp() / "trained-runs"
    root.mkdir(exist_ok=True)
    return root


def cached_folder(request: pytest.FixtureRequest, tmp_path_factory, settings: dict, build) -> Path:
    """A fresh copy of the folder ``build(folder)`` writes, built once per content key of ``settings``:
    built into a temporary folder and renamed into place (atomic, so two workers that race both build
    and one keeps its folder); the copy keeps a test from changing the cached one."""
    root = trained_runs_root(request.config, tmp_path_factory)
    entry = root / content_key(settings)
    if not entry.is_dir():
        tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
        build(tmp / "run")
        try:
            os.rename(tmp / "run", entry)
        except OSError:  # the other worker stored it first: the same content
            pass
        shutil.rmtree(tmp, ignore_errors=True)
    copy = tmp_path_factory.mktemp("trained") / "run"
    shutil.copytree(entry, copy)
    return copy


def cached_run(request: pytest.FixtureRequest, tmp_path_factory, settings: dict) -> Path:
    """A fresh copy of the run folder of ``DHP("example1", 2, **settings).learn().save(...)``, trained
    once per content key (:func:`cached_folder`)."""
    return cached_folder(
        request, tmp_path_factory, settings, lambda out: DHP("example1", 2, **settings).learn().save(out)
    )


def cached_training(
    request: pytest.FixtureRequest, tmp_path_factory, overrides: list[str]
) -> tuple[dict, Path]:
    """``train.run`` of the train config composed with ``overrides`` (torch seeded 0, as a test starts),
    trained once per content key (:func:`cached_folder`): (what it returned, which is its metrics.json;
    a fresh copy of its folder)."""

    def build(out: Path) -> None:
        torch.manual_seed(0)
        train.run(compose_config("train", overrides), out_dir=out)

    folder = cached_folder(request, tmp_path_factory, {"train.run": list(overrides)}, build)
    return json.loads((folder / "metrics.json").read_text()), folder


@pytest.fixture(scope="session")
def trained_copy(request, tmp_path_factory) -> Callable[..., Path]:
    """``trained_copy(ensemble=2)`` → a fresh copy of the run folder of Example 1 at τ = 2, seed 0, the
    budget of tests/test_security.py (TINY) with those settings changed: the caller may change it."""
    return lambda **settings: cached_run(request, tmp_path_factory, {"seed": 0, **TINY_RUN, **settings})


@pytest.fixture(scope="session")
def tiny_run(trained_copy) -> Path:
    """``trained_copy()`` once for the session; tests that change it copy it first."""
    return trained_copy()


@pytest.fixture(scope="session")
def tiny_agent():
    """Example 1 at τ = 2 (Ad ≠ 0, F(k) = cos k, γ² = 0.1), seed 0, the budget of tests/test_api.py,
    trained in memory (the paper's view)."""
    return DHP("example1", 2, seed=0, **TINY_AGENT).learn()


@pytest.fixture(scope="session")
def tiny_pair():
    """:func:`tiny_agent`'s training as an ensemble of two members, in memory."""
    return DHP("example1", 2, seed=0, ensemble=2, **TINY_AGENT).learn()
