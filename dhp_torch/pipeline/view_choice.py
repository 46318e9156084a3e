"""Which view a run of ``algo.state: null`` trains (DHP's default, issue 35): the window, both views
with one kept, the window only where the paper's view does not converge, or the paper's alone.

:func:`with_view` reads :func:`~dhp_torch.dynamics.state.sized_view` and says in one line what the run
does; :func:`trains` sets a config to train one view as ``algo.state`` given would
(:mod:`dhp_torch.pipeline.views` trains the rivals).
"""

from __future__ import annotations

import logging

from omegaconf import DictConfig, OmegaConf

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.config import ConfigError, instantiate_checked
from dhp_torch.dynamics.operating_box import WINDOW_I_MAX_FLOOR
from dhp_torch.dynamics.state import sized_view, why_both
from dhp_torch.pipeline.source import Source

log = logging.getLogger(__name__)

WINDOW_VIEW = (
    "%s: the run reads the clock of k, so DHP takes the window view z(k) = [x(k), …, x(k−%d)] "
    "(algo.state=window, with the critic's linear part and trainer.i_max_floor); algo.state=current "
    "keeps the paper's"
)
WINDOW_KEPT = "%s: the run reads the clock of k, but %s: the paper's view"
BOTH_VIEWS = (
    "%s: %s, so DHP trains the paper's view and%s the window view z(k) = [x(k), …, x(k−%d)] and keeps "
    "the one the identified model rates better (algo.state=current or window trains one)"
)
BOTH_KEPT = "%s: %s, but %s: the paper's view"


def trains(cfg: DictConfig, view: str) -> DictConfig:
    """``cfg`` (changed in place) set to train ``view`` as given: the window with the critic's linear
    part (as ``algo=dhp_window``) and, unless given, the floor of its sized budget."""
    OmegaConf.update(cfg, "algo.state", view)
    if view == "window":
        OmegaConf.update(cfg, "algo.critic.linear", True, force_add=True)
        if cfg.trainer.get("i_max_floor") is None:
            OmegaConf.update(cfg, "trainer.i_max_floor", WINDOW_I_MAX_FLOOR, force_add=True)
    return cfg


def with_view(
    sizes: bool, algo_cfg: dict, source: Source, clocked: bool, sized_budget: bool = True
) -> tuple[ADPAlgorithm | None, str | None]:
    """``algo.state: null``: the algorithm in the window view where
    :func:`~dhp_torch.dynamics.state.sized_view` takes it, else ``None`` (the paper's view); and
    whether the run trains both views (``both``, or ``fallback``: the window only where the paper's
    view does not converge, where ``sized_budget``; :mod:`dhp_torch.pipeline.views`). One line says
    which; a run whose other settings refuse the window keeps the paper's view and says why."""
    view = sized_view(sizes, source.delay, source.eval_delay, clocked, sized_budget)
    if view == "current":
        return None, None
    kept, chose = (WINDOW_KEPT, WINDOW_VIEW) if view == "window" else (BOTH_KEPT, BOTH_VIEWS)
    why = () if view == "window" else (why_both(source.delay),)
    try:
        windowed = OmegaConf.create({**algo_cfg, "state": "window"})
        algorithm = instantiate_checked(windowed, "algo", plant=source.plant, delay=source.delay)
    except ConfigError as exc:
        log.info(kept, source.plant.name, *why, exc)
        return None, None
    lazy = () if view == "window" else (" (where it does not converge)" if view == "fallback" else "",)
    log.info(chose, source.plant.name, *why, *lazy, algorithm.view.b)
    return (algorithm, None) if view == "window" else (None, view)
