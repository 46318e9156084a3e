"""The evaluate stage: a controller's closed loop on the true plant, from its φ over its horizon.

Input: the plant, a controller (the trained action network,
:class:`~dhp_torch.runs.checkpoint.NetworkController`,
or any :class:`~dhp_torch.algorithms.base.Controller`), the evaluation delay and, for a trained one,
the train stage's records. Output: an :class:`Evaluation`, the metrics (t_s, e_ss, J of eq. (2),
diverged, settled, the setting, the training record: metrics.json) and the trajectory. Writing them
is the save stage's (:mod:`dhp_torch.pipeline.save`).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller, as_controller
from dhp_torch.config.values import integer
from dhp_torch.core.artifacts import write_json
from dhp_torch.core.errors import ConfigError
from dhp_torch.core.verdict import require_verified
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.simulate import Trajectory, simulate
from dhp_torch.plants import Plant
from dhp_torch.runs.checkpoint import NetworkController

SUMMARY_KEYS = ("settling_time", "steady_state_error_pct", "cost")


class Evaluation(NamedTuple):
    """What :meth:`~dhp_torch.api.ADPAgent.evaluate` returns: ``metrics, trajectory = agent.evaluate()``."""

    metrics: dict
    """t_s, e_ss, J of eq. (2), diverged, settled, horizon, the setting and the training record: the
    content of metrics.json."""
    trajectory: Trajectory | None
    """The closed loop from the plant's φ (``None`` when every member's training diverged)."""


def evaluation(
    plant: Plant, controller: Controller, delay: DelaySchedule, seeds: list[int] | None = None
) -> tuple[dict, Trajectory]:
    """(metrics, trajectory) of the closed loop from the plant's φ over its horizon; writes nothing.

    The metrics are t_s, e_ss, J of eq. (2), diverged, settled, horizon (:func:`metrics.summarize`) and
    the setting (:func:`setting`); an ensemble's are :func:`ensemble_metrics` of its members.
    """
    controller = as_controller(controller, plant.m)
    members = getattr(controller, "members", 1)
    L = max(delay.bound, controller.history_len) + 1
    traj = simulate(plant, controller, delay, phi=plant.initial_history(L - 1).expand(members, L, plant.n))
    if members == 1:
        metrics = traj.metrics(plant)
    else:
        metrics = ensemble_metrics([traj.metrics(plant, j) for j in range(members)], seeds)
    metrics.update(setting(plant, controller.name, delay, controller.info()))
    return metrics, traj


def box_use(plant: Plant, traj: Trajectory) -> dict:
    """The closed loop's largest |x_i| and |u_j| as shares of the operating box (over every member);
    one warning line when it leaves the box the model was identified and the controller trained in."""
    finite = lambda t: t[torch.isfinite(t)]  # noqa: E731  (a diverged member's tail is NaN)
    x = finite((traj.x / plant.box_x).abs())
    u = finite((traj.u / plant.box_u).abs())
    share = {"x": float(x.max()) if x.numel() else 0.0, "u": float(u.max()) if u.numel() else 0.0}
    if share["x"] > 1 or share["u"] > 1:
        what = ", ".join(f"|{k}| reaches {v:.2f}× box.{k}" for k, v in share.items() if v > 1)
        print(
            f"warning: the closed loop on {plant.name} leaves the operating box ({what}): the model was "
            f"identified and the controller trained inside it; {widen(getattr(plant, 'box_record', None))}",
            file=sys.stderr,
        )
    return share


def widen(box: dict | None) -> str:
    """The warning's advice: give ``plant.box``, unless the run kept x at the initial box on purpose
    (``capped``: its linear model does not hold in the box grown from its closed loop,
    :func:`~dhp_torch.dynamics.operating_box.linear_holds`)."""
    if not (box and box.get("capped")):
        return "give plant.box to widen it"
    return (
        f"x was kept at ±{box['x']:.3g} because the sizing's linear model does not hold in the box grown "
        f"from its closed loop (its relative residual grows from {box['residual']:.3g} to "
        f"{box['grown_residual']:.3g}); a plant.box of your own widens it"
    )


def ensemble_metrics(members: list[dict], seeds: list[int] | None = None) -> dict:
    """An ensemble's metrics: ``members`` (one metrics dict per seed, with its seed) and their summary.

    The top-level ``settling_time``, ``steady_state_error_pct`` and ``cost`` are medians (t_s over the
    members that settled, the others over those that did not diverge; ``None`` when there are none);
    ``settled`` and ``diverged`` hold when they hold for every member; ``summary`` gives the median,
    min and max of each and the counts.
    """
    seeds = list(range(len(members))) if seeds is None else list(seeds)
    members = [{"seed": seed, **m} for seed, m in zip(seeds, members, strict=True)]
    summary: dict = {"runs": len(members), "settled": sum(m["settled"] for m in members)}
    summary["diverged"] = sum(m["diverged"] for m in members)
    top: dict = {}
    for key in SUMMARY_KEYS:
        pool = [m for m in members if (m["settled"] if key == "settling_time" else not m["diverged"])]
        values = [m[key] for m in pool if m[key] is not None]
        stats = (
            {"median": float(np.median(values)), "min": min(values), "max": max(values)} if values else None
        )
        summary[key] = stats
        top[key] = None if stats is None else stats["median"]
    return {
        **top,
        "diverged": summary["diverged"] == len(members),
        "settled": summary["settled"] == len(members),
        "horizon": members[0]["horizon"],
        "summary": summary,
        "members": members,
    }


def setting(plant: Plant, controller: str, delay: DelaySchedule, controller_info: dict | None = None) -> dict:
    """What a run was: plant, controller, evaluation delay (the keys a report groups by)."""
    return {
        "plant": plant.name,
        "controller": controller,
        "delay": delay.label(),
        "delay_bound": delay.bound,
        "controller_info": controller_info or {},
        "plant_info": plant.info(),
    }


def diverged_metrics(plant: Plant) -> dict:
    """The metrics of a member with no controller to evaluate (its training diverged)."""
    keys = ("settling_time", "steady_state_error_pct", "cost")
    return {**dict.fromkeys(keys), "diverged": True, "settled": False, "horizon": plant.horizon}


def failed(member: dict) -> bool:
    """A member's training diverged and left no verified controller behind."""
    return member.get("status") == "diverged" and not member.get("verified")


def action_fitted(training: dict | None, members: int) -> list[bool]:
    """Per member: was the action network fitted? Not when the training stopped after iteration 0
    (which fits only the critic, u_0 = 0 by eq. (8)); such a member's policy is u = 0."""
    training = training or {}
    records = training.get("members", [training]) if training else [{}] * members
    return [m.get("iterations") is None or int(m["iterations"]) >= 2 for m in records]


def evaluate_trained(
    plant: Plant,
    controller: Controller,
    delay: DelaySchedule,
    seeds: list[int],
    training: dict | None,
    identification: dict | list | None,
    train_delay: str,
    cache=None,
    recorded: Mapping | None = None,
) -> Evaluation:
    """A trained run's evaluation: its members that kept a controller on the plant, the others as
    failures (a diverged member counts as one, not as evaluated), with its training record (and the
    ``train_cache`` entry it was restored from, if any) and, on recorded data, ``recorded``
    (:class:`~dhp_torch.pipeline.settings.RunSettings` ``data_metrics``: what it was evaluated on)."""
    E = len(seeds)
    record = training or {}
    records = record.get("members", [record]) if record else []
    # a diverged member that kept a verified iterate has a controller to evaluate; the others do not
    fails = [failed(m) for m in records]
    traj = None
    if fails and all(fails):  # nothing to evaluate
        failure = diverged_metrics(plant)
        metrics = failure if E == 1 else ensemble_metrics([failure] * E, seeds)
        metrics.update(setting(plant, controller.name, delay))
    else:
        metrics, traj = evaluation(plant, controller, delay, seeds=seeds)
        metrics["box_use"] = box_use(plant, traj)
        if E > 1 and any(fails):
            members = [
                diverged_metrics(plant) if fail else {k: v for k, v in m.items() if k != "seed"}
                for fail, m in zip(fails, metrics["members"], strict=True)
            ]
            metrics.update(ensemble_metrics(members, seeds))
    fitted = action_fitted(training, E)
    metrics.update(
        action_fitted=fitted[0] if E == 1 else fitted,
        seed=seeds[0],
        training=training,
        model=identification,
        train_delay=train_delay,
        training_diverged=bool(fails) and all(fails),
        **(recorded or {}),
    )
    if E > 1:
        metrics["ensemble"] = E
    if cache is not None:
        metrics["train_cache"] = str(cache.dir)
    return Evaluation(metrics, traj)


def require_trained(training: dict | None, what: str) -> None:
    """Refuse to use an action network before it was trained (its weights are random)."""
    if training is None:
        raise RuntimeError(
            f"{what}() needs a trained agent: call learn() first, or load() a trained run "
            "(the action network still has its random initial weights)"
        )


def usable(training: dict | None, what: str, unverified: bool, told: set[str]) -> None:
    """Refuse ``what`` (``predict``, ``evaluate``) before a training, and on a training no iterate of
    which passed the verification on the model (a diverged one, one stopped at i_max unverified) unless
    ``unverified``: then say once on stderr (``told``: the lines said already) that it is used anyway
    (:func:`~dhp_torch.core.verdict.require_verified`)."""
    require_trained(training, what)
    note = require_verified(training, f"{what}()", unverified)
    if note and note not in told:
        told.add(note)
        print(note, file=sys.stderr)


def policy_action(
    controller, phase: int, shape: tuple[int, bool], k: Any, x_del: Any, window: Any, tau: Any
) -> np.ndarray:
    """u(k) of :meth:`~dhp_torch.api.ADPAgent.predict` at the step k (:func:`policy_step`), shaped by
    :func:`per_member` (``shape``: the members, one state or a batch); τ(k) checked and given to a
    controller scheduled on the delay (an integer ≥ 0, required), ignored by any other."""
    given = {}
    if getattr(controller, "reads_delay", False):
        if tau is None:
            problem = "this controller is scheduled on the delay (algo.action.per_delay): give τ(k)"
            raise ConfigError("tau", problem)
        given = {"tau": integer(tau, "tau", minimum=0)}
    return per_member(controller(policy_step(k, phase), x_del, window, **given).numpy(), *shape)


def policy_step(k: Any, phase: int) -> int:
    """The step k of :meth:`~dhp_torch.api.ADPAgent.predict`, checked (an integer ≥ 0): required where
    the controller reads the clock of k (``phase`` ≥ 1), else 0 when not given (it ignores k)."""
    if k is None:
        if phase:
            problem = (
                f"this controller reads the clock of the step k (algo.phase={phase}, F(k) periodic in k): "
                "give k, an integer ≥ 0, the plant's step of x(k)"
            )
            raise ConfigError("k", problem)
        return 0
    return integer(k, "k", minimum=0)


def policy_inputs(x: Any, x_del: Any, n: int, view, members: int) -> tuple[torch.Tensor, torch.Tensor, bool]:
    """A state or a batch as the controller's (window, x_del) batch, and whether it was one state.

    The paper's view (b = 0): x(k) ``(n,)`` or ``(batch, n)`` with ``x_del`` = x(k−τ(k)) of the same
    shape, or, without ``x_del``, [x(k), x(k−τ(k))] ``(2n,)``. The window view: z(k) = [x(k), …, x(k−b)]
    ``(b+1, n)`` newest first or flattened ``((b+1)·n,)``, or a batch of either; when its action also
    reads x(k−τ(k)) (``delayed``), with ``x_del`` beside it or appended, [z(k), x(k−τ(k))]
    ``((b+2)·n,)``. An ensemble's ``members`` each see the whole batch. A non-finite or misshapen input
    is a ValueError. ``view``: the controller's :class:`~dhp_torch.dynamics.state.StateView` (its b, and
    what its action reads beside z(k), its member of :data:`~dhp_torch.dynamics.reads.ACTION_READS`).
    """
    b, reads = view.history_len, view.reads
    x = torch.as_tensor(_finite_array(x, "x"))
    if x_del is not None:
        x_del = _finite_array(x_del, "x_del")
    if b == 0:  # [x(k), x(k−τ(k))]
        if x_del is None:
            if x.shape[-1] != 2 * n:
                shape = tuple(x.shape)
                raise ValueError(f"expected [x(k), x(k−τ)] of {2 * n} entries or x and x_del, got {shape}")
            x, x_del = x[..., :n], x[..., n:]
        x_del = torch.as_tensor(np.asarray(x_del, dtype=np.float64))
        if x.ndim not in (1, 2) or x.shape[-1] != n or x_del.shape != x.shape:
            shapes = f"{tuple(x.shape)}, {tuple(x_del.shape)}"
            raise ValueError(f"x and x_del must be (n={n},) or (batch, {n}), got {shapes}")
        window, single = x.unsqueeze(-2), x.ndim == 1
    else:
        L = b + 1
        x, x_del = reads.split(x, x_del, L, n)  # [z(k), x(k−τ(k))] where the action reads it
        if x.shape[-1] == L * n and (x.ndim == 1 or x.shape[-2] != L):
            x = x.unflatten(-1, (L, n))
        if x.ndim not in (2, 3) or tuple(x.shape[-2:]) != (L, n):
            want = f"z(k) = [x(k), …, x(k−{b})]: ({L}, {n}) or ({L * n},)"
            raise ValueError(f"the window view reads {want}, got {tuple(x.shape)}")
        window, single = x, x.ndim == 2
        x_del = reads.delayed_of(window, x_del, n)
    window, x_del = window.reshape(-1, *window.shape[-2:]), x_del.reshape(-1, n)
    if members > 1:
        window, x_del = window.repeat(members, 1, 1), x_del.repeat(members, 1)
    return window, x_del, single


def per_member(u: np.ndarray, members: int, single: bool) -> np.ndarray:
    """The controller's output for :func:`policy_inputs`: ``(m,)``/``(batch, m)``, an ensemble's
    ``(members, …, m)``."""
    if members > 1:
        u = u.reshape(members, -1, u.shape[-1])
        return u[:, 0] if single else u
    return u[0] if single else u


def _finite_array(value: Any, name: str) -> np.ndarray:
    """``value`` as a float64 array of finite numbers (a NaN state has no action); else ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite entries (NaN or inf): a state must be finite")
    return arr


def evaluate_env(
    controller: NetworkController,
    plant: Plant,
    delay: DelaySchedule,
    env,
    seeds: list[int],
    training: dict | None,
    out_dir: str | Path | None = None,
    **options,
) -> Evaluation:
    """The trained controller rolled out on a Gymnasium env, one episode per member
    (:func:`dhp_torch.envs.evaluate_on_env`: the controller keeps its own history of x(k)); the
    metrics say ``evaluated_on: "env"`` and give the env's own return; with ``out_dir`` also its
    metrics.json."""
    from dhp_torch.envs import evaluate_on_env

    c = controller
    each = [NetworkController(c.action.member(j), c.view, c.name, [f]) for j, f in enumerate(c.fitted)]
    runs = [evaluate_on_env(member, plant, delay, env, **options) for member in each]
    metrics = runs[0][0] if len(runs) == 1 else ensemble_metrics([r[0] for r in runs], seeds)
    metrics.update(evaluated_on="env", env=runs[0][0]["env"], seed=seeds[0], training=training)
    if out_dir is not None:
        write_json(Path(out_dir) / "metrics.json", metrics)
    return Evaluation(metrics, runs[0][1])
