"""Both views, and the one the identified model rates better: DHP's default under a delay that changes
or a constant τ ≥ 3 (:data:`~dhp_torch.dynamics.state.BOTH_TAU`); at one constant τ ≤ 2 with a sized
budget (``fallback``), the window only where a member of the paper's view does not converge.

Under a delay that changes from step to step, x(k−τ(k)) is not a state of the plant and the delay
window z(k) = [x(k), …, x(k−b)] is. On the plant suite and the drawn plants the window gained up to
6 % there (``random_delay_cos`` 19.41 → 18.72, ``fresh_62`` 1.97 → 1.85), but on the paper's Example 2
under Rand[1, 5] its iteration does not settle (J 14.6-17.8, every seed at its budget, against
10.9-11.0 in the paper's view). Nothing read before a training told the two apart, so a run that
gives no ``algo.state`` (:func:`~dhp_torch.dynamics.state.sized_view`: ``both``) trains both, each
exactly as ``algo.state=current`` and ``algo.state=window`` (with the window's linear part and
iteration floor, :func:`~dhp_torch.pipeline.settings.trains`) train it, and keeps the one that
ranks first (:func:`rank`):

1. fewer members that did not converge;
2. then fewer members whose kept iterate was never verified;
3. then the smaller median V(φ): the verification's cost J of eq. (2) from the plant's initial
   history φ on the identified model, under the training delay. It is what the evaluation measures,
   but on the model instead of the plant.

A tie keeps the paper's view. Both views are checked against the same model: the same seed
identifies the same model network, and the verification's histories and delays depend on the seed
alone. The choice reads the model only, never the true plant.

In a run folder each view trains in ``views/current`` and ``views/window``. Each is a run folder of
its own, resumed on its own, so a killed run goes on with the view it was training. The chosen view's
training files (networks.pt, model.pt, training.json, run_config.json) are then copied to the folder
itself, so that ``load()``, ``evaluate`` and ``export`` read it as a run of that view. views.json and
training.json's ``views`` record both views and the choice.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import logging
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dhp_torch.config import ConfigError
from dhp_torch.core.artifacts import VIEWS_DIR, read_json, write_json
from dhp_torch.pipeline.save import RunFolder, copy_training, held, write_record
from dhp_torch.pipeline.settings import check_run_dir
from dhp_torch.pipeline.train import finished_note
from dhp_torch.pipeline.view_choice import trains
from dhp_torch.runs.resume import RUN_CONFIG

log = logging.getLogger(__name__)

VIEWS = ("current", "window")
"""The views a run trains, in the order a tie is broken (the paper's first)."""
VIEWS_FILE = "views.json"
CHOSEN = "%s: kept the %s view (%s); the %s view: %s (views.json and training.json's views)"


def rank(training: dict) -> tuple[int, int, float]:
    """The order of two trained views (the smaller first): members that did not converge, members
    whose kept iterate was never verified, the median V(φ) on the model (``inf`` where a member has
    none)."""
    members = training.get("members") or [training]
    checks = [m.get("verification") or {} for m in members]
    V = [c.get("V_phi") for c in checks]
    cost = float(np.median(V)) if all(v is not None and math.isfinite(v) for v in V) else math.inf
    unconverged = sum(m.get("status") != "converged" for m in members)
    return unconverged, sum(not c.get("verified") for c in checks), cost


def summary(training: dict) -> dict:
    """What views.json says of one view: its status, iterations, rank and training time."""
    unconverged, unverified, cost = rank(training)
    return {
        "status": training.get("status"),
        "iterations": training.get("iterations"),
        "V_phi": None if not math.isfinite(cost) else cost,
        "unconverged": unconverged,
        "unverified": unverified,
        "seconds": training.get("seconds"),
    }


def describe(view: dict | None) -> str:
    if view is None:
        return "not trained, the paper's view converged"
    V = "no V(φ)" if view["V_phi"] is None else f"V(φ) {view['V_phi']:.4g} on the model"
    return f"{view['status']}, {V}"


def learn_views(agent: Any, run_dir: str | Path | None, resume: bool | None) -> Any:
    """Train both views (in ``run_dir/views/<view>`` when there is a folder) and make ``agent`` the
    view that ranks first (returned); its training files are copied to ``run_dir``."""
    if agent.training is not None:
        raise RuntimeError("this agent has learned already; build a new one to train again")
    top = None if run_dir is None else Path(run_dir)
    resume = agent.run_settings.resume if resume is None else bool(resume)
    check_run_dir(agent.run_settings, top, resume)
    source = (agent.plant, agent.delay, agent.eval_delay)  # the rivals share them
    build = {
        v: functools.partial(type(agent).from_config, trains(copy.deepcopy(agent.cfg), v), *source)
        for v in VIEWS
    }
    rivals: dict = {}

    def rival(v: str):  # each built once, when first needed (a fallback's window: if ever)
        if v not in rivals:
            rivals[v] = build[v]()
        return rivals[v]

    lazy = agent.run_settings.views == "fallback"  # the window only where the paper's view fails
    for v in VIEWS[:1] if lazy else VIEWS:  # built now: their settings checked before a file is written
        rival(v)

    folders = {v: None if top is None else top / VIEWS_DIR / v for v in VIEWS}
    resumed = {v: resume and folders[v] is not None and (folders[v] / RUN_CONFIG).is_file() for v in VIEWS}
    if resume and not resumed["current"]:
        raise ConfigError(
            "resume", f"{top} holds no training of both views to resume (no {VIEWS_DIR}/current/{RUN_CONFIG})"
        )
    for v in VIEWS:  # a resumed view's folder checked against its config before anything is written
        if resumed[v]:
            RunFolder.open(rival(v).cfg, rival(v).run_settings, folders[v], True, rival(v).algorithm.name)
    evaluated = resume and top is not None and all((top / f).is_file() for f in ("metrics.json", VIEWS_FILE))
    # the folder says "incomplete" until the kept view is in it (a finished, evaluated run is only read)
    with contextlib.nullcontext() if evaluated else held(top, fresh=not resume):
        if top is not None and not evaluated:  # run_config.json at once: a killed run says so, and resumes
            RunFolder(top, agent.cfg).record_config()
        trained = {"current": rival("current").learn(folders["current"], resumed["current"])}
        if not (lazy and rank(trained["current"].training)[0] == 0):  # (fallback: every member converged)
            trained["window"] = rival("window").learn(folders["window"], resumed["window"])
        chosen = min(trained, key=lambda v: rank(trained[v].training))  # min keeps the first of a tie
        record = {
            "chosen": chosen,
            **{v: summary(trained[v].training) if v in trained else None for v in VIEWS},
        }
        winner = trained[chosen]
        winner.source.attach(winner.networks.model)  # recorded data step by the kept view's model
        sized = agent.run_settings.data_metrics["state_sized"]  # the rule's record, with the choice
        winner.run_settings.data_metrics["state_sized"] = {**sized, **record}
        planned = agent.run_settings.data_metrics.get("uncertainty_sized")
        if planned is not None:  # what the run sized its planning from (its rivals were given the mode)
            winner.run_settings.data_metrics["uncertainty_sized"] = planned
        winner._record = {**winner._record, "views": record}
        winner.training = {**winner.training, "views": record}
        other = next(v for v in VIEWS if v != chosen)
        log.info(CHOSEN, agent.plant.name, chosen, describe(record[chosen]), other, describe(record[other]))
        agent.__dict__.update(winner.__dict__)
        if top is not None:
            if not evaluated:
                copy_training(winner.out_dir, top)
                write_record(top, winner._record)
                write_json(top / VIEWS_FILE, record)
            agent.out_dir, agent.folder = top, RunFolder(top, winner.cfg, cache=winner.folder.cache)
    return agent


def run_views(agent: Any, out_dir: str | Path) -> dict:
    """The CLI's run of both views: :func:`learn_views` in ``out_dir``, then the kept view evaluated
    into it (metrics.json); a finished run resumed says so and returns its metrics."""
    top = Path(out_dir)
    if agent.run_settings.resume and (top / "metrics.json").is_file() and (top / VIEWS_FILE).is_file():
        print(finished_note(top, read_json(top / "training.json")), file=sys.stderr)
        return read_json(top / "metrics.json")
    learn_views(agent, top, None)  # every check before the folder is marked
    with held(top, fresh=False):
        return agent._finish(top)
