"""``delay=estimate``: the constant delay τ chosen from recorded data by the model network's validation error.

The model network of Section 4.1 sees x(k−τ) only through its input: fitted at the wrong τ it cannot
explain the Ad x(k−τ) and f(·, x(k−τ)) parts of eq. (1), and its validation error stays high. For
every candidate τ = 0 … B one model network is fitted (the same initial weights, the same rows, the
same train/validation split: only the delayed input differs), and beside them a baseline whose
delayed input is 0, all B+2 in one batched Levenberg–Marquardt fit. The estimate is the smallest τ
whose validation MSE is within (1 + tolerance) of the best.

When it cannot tell: if x(k−τ) does not enter the plant (Ad = 0 and f free of x(k−τ)), no candidate
explains the data better than the baseline that sees no delayed state (the fits' own noise then
decides their order: at τ = 0 the input [x(k), x(k), u(k)] is collinear and fits worse). The
estimate is then ``identifiable: false`` (logged as a warning; metrics.json ``delay_identifiable``):
the best candidate is not (1 + tolerance) times better than the baseline, or explains less than
:data:`MIN_GAIN` of the targets' mean square more than it, or several candidates tie.
With a time-varying uncertainty F(k) a past state also reveals something of F, and so of the step
k the model cannot see: candidates τ ≥ 1 may then beat the baseline without a delayed term.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch
from omegaconf import open_dict

from dhp_torch.config import ConfigError, instantiate_checked
from dhp_torch.config.settings.sizing import sizes_config
from dhp_torch.data import KEY, MIN_TRANSITIONS, Recording, transitions
from dhp_torch.dynamics.delays import EstimatedDelay
from dhp_torch.dynamics.operating_box import size_recorded
from dhp_torch.models.identification import IdentificationSettings
from dhp_torch.models.lm import fit_least_squares
from dhp_torch.models.networks import TanhNet
from dhp_torch.plants.from_data import DataPlant

log = logging.getLogger(__name__)

MIN_GAIN = 1e-3
"""The least share of the targets' mean square Σx(k+1)²/N the delayed state must explain (baseline MSE −
the best MSE) to count: below it the difference is the fits' own noise."""


@dataclass
class DelayEstimate:
    """The chosen τ, every candidate's validation MSE (index τ), and whether the choice was unique."""

    tau: int
    scores: list[float]
    identifiable: bool
    samples: int
    baseline: float
    """The validation MSE of the model without a delayed input (x(k−τ) = 0)."""
    gain: float
    """(baseline − the chosen τ's MSE) / the targets' mean square: what x(k−τ) explains."""

    def as_dict(self) -> dict:
        return {
            "delay_estimate": self.tau,
            "delay_scores": self.scores,
            "delay_identifiable": self.identifiable,
            "delay_samples": self.samples,
            "delay_baseline": self.baseline,
            "delay_gain": self.gain,
        }


def choose(scores: list[float], tolerance: float) -> tuple[int, bool]:
    """The smallest τ whose score is within (1 + tolerance) × the best; unique if no other one is."""
    best = min(scores)
    within = [t for t, s in enumerate(scores) if s <= best * (1 + tolerance)]
    return within[0], len(within) == 1


def estimate_delay(
    rec: Recording,
    max_tau: int,
    net_cfg,
    settings: IdentificationSettings | None = None,
    seed: int = 0,
    tolerance: float = 0.1,
) -> DelayEstimate:
    """Fit one model network per τ = 0 … ``max_tau`` on the rows that have x(k−max_tau); choose τ.

    Parameters
    ----------
    rec
        The recording (:func:`dhp_torch.data.load_recording`).
    max_tau
        B, the largest candidate.
    net_cfg
        The ``model.net`` config (its ``_target_`` a :class:`~dhp_torch.models.networks.ModelNet`).
    settings
        ``val_fraction``, ``iterations`` and ``gn_samples`` of the identification.
    seed
        Seeds the shared initial weights and the train/validation split.
    tolerance
        Relative width of a tie (see :func:`choose`).
    """
    s = settings or IdentificationSettings()
    _check_candidates(rec, max_tau)
    data = [transitions(rec, tau, MIN_TRANSITIONS, first=max_tau) for tau in range(max_tau + 1)]
    N = len(data[0])
    g = torch.Generator().manual_seed(int(seed))
    with torch.random.fork_rng():
        torch.manual_seed(int(seed))
        net = instantiate_checked(net_cfg, "model.net", n=rec.n, m=rec.m)
    candidates = TanhNet.stack([net] * (max_tau + 2))  # the same initial weights for every τ
    d0 = data[0]
    inputs = [torch.cat((d.x, d.x_del, d.u), -1) for d in data]
    inputs.append(torch.cat((d0.x, torch.zeros_like(d0.x_del), d0.u), -1))  # the baseline: no x(k−τ)
    X = torch.stack(inputs)
    T = torch.stack([d.x_next for d in data] + [d0.x_next])
    perm = torch.randperm(N, generator=g)
    n_val = max(1, round(s.val_fraction * N))
    val, train = perm[:n_val], perm[n_val:]
    fit_least_squares(
        candidates,
        X[:, train],
        T[:, train],
        max_iter=s.iterations,
        val=(X[:, val], T[:, val]),
        rows=s.gn_samples,
    )
    with torch.no_grad():
        errors = ((TanhNet.forward(candidates, X[:, val]) - T[:, val]) ** 2).mean((-1, -2)).tolist()
    scores, baseline = errors[:-1], errors[-1]
    tau, unique = choose(scores, tolerance)
    scale = float((T[-1, val] ** 2).mean())  # the targets' mean square
    if not scale > 0:  # x(k+1) = 0 on every validation row: nothing for x(k−τ) to explain
        raise ConfigError(
            KEY, f"{rec.source}: x(k+1) is 0 on every validation row; the delay cannot be estimated from it"
        )
    gain = (baseline - scores[tau]) / scale  # the share of it that x(k−τ) explains
    better = scores[tau] * (1 + tolerance) < baseline
    informative = better and gain > MIN_GAIN
    line = ", ".join(f"τ={t}: {v:.3e}" for t, v in enumerate(scores))
    line += f"; without x(k−τ): {baseline:.3e}"
    log.info("delay estimate from %d transitions: τ = %d (validation MSE %s)", N, tau, line)
    if not (unique and informative):
        log.warning(
            "delay=estimate cannot tell the delay from this data: %s; τ = %d is used (validation MSE %s)",
            reason(tau, scores, baseline, scale, tolerance, unique, better),
            tau,
            line,
        )
    return DelayEstimate(tau, scores, unique and informative, N, baseline, gain)


def reason(
    tau: int, scores: list[float], baseline: float, scale: float, tolerance: float, unique: bool, better: bool
) -> str:
    """Why the estimate is not identifiable, with the numbers compared: the first test that failed.

    ``better``: τ's validation MSE is below the model without x(k−τ) by ``tolerance``; then x(k−τ) must
    also explain :data:`MIN_GAIN` of the targets' mean square ``scale`` (clean data can pass the
    first by far and fail this one: x(k−τ) barely enters x(k+1)); ``unique``: no other τ within
    ``tolerance`` of the best.
    """
    best, pct = scores[tau], 100 * tolerance
    if not better:
        return (
            f"no τ fits better than the model without x(k−τ) by {pct:.0f} % (the best, τ = {tau}: "
            f"{best:.3e} against {baseline:.3e}; x(k−τ) may not enter the plant, e.g. Ad = 0)"
        )
    gain = (baseline - best) / scale
    if gain <= MIN_GAIN:
        return (
            f"τ = {tau} fits {baseline / best:.3g}× better than the model without x(k−τ) ({best:.3e} "
            f"against {baseline:.3e}), but that difference is {100 * gain:.2g} % of the targets' mean "
            f"square {scale:.3e}, below the {100 * MIN_GAIN:g} % x(k−τ) must explain (it barely enters "
            "x(k+1))"
        )
    within = [t for t, v in enumerate(scores) if v <= min(scores) * (1 + tolerance)]  # as choose() does
    return f"τ = {', '.join(map(str, within))} fit within {pct:.0f} % of the best ({min(scores):.3e})"


def _check_candidates(rec: Recording, max_tau: int) -> None:
    """Every candidate τ ≤ B is compared on the rows with x(k−B) in their episode: an episode needs
    B + 2 rows. Too large a B is ``delay.max``'s fault, not the data's, when a smaller one would do."""
    lengths = np.unique(rec.episode, return_counts=True)[1]
    shortest = int(lengths.min())
    if max_tau + 2 > shortest >= 2:
        raise ConfigError(
            "delay.max",
            f"is {max_tau}, but every τ ≤ delay.max is compared on rows with x(k−delay.max) in their "
            f"episode, and the shortest episode of {rec.source} has {shortest} rows: delay.max ≤ "
            f"{shortest - 2} for this data",
        )


def prepare_recorded(cfg, plant, delay, seed: int, eval_delay=None) -> tuple[dict, dict]:
    """The data stage of a run on recorded data: estimate τ if asked, make and check the transitions.

    Called while a run is set up, before any long work but the delay estimate itself (which needs
    only the data). Returns (what metrics.json's ``model`` gains, what metrics.json gains): the
    candidates' scores; ``evaluated_on`` (``model`` or ``simulator``), ``data`` (file, rows,
    episodes, transitions used and dropped, the env's reward beside U of eq. (2)), ``delay_estimate``.
    A plant of equations with ``delay=estimate``, or ``eval.delay=estimate`` (an estimate is of the
    training delay; ``eval_delay``, when it is not the training delay itself), is a :class:`ConfigError`.
    """
    model_extra: dict = {}
    metrics_extra: dict = {}
    if isinstance(eval_delay, EstimatedDelay) and eval_delay is not delay and eval_delay.tau is None:
        raise ConfigError(
            "eval.delay",
            "estimate is a training delay (τ chosen from the data before training); evaluate at a "
            "delay of your own (delay@eval.delay=tau2), or leave eval.delay unset to use the estimate",
        )
    recorded = isinstance(plant, DataPlant)
    if isinstance(delay, EstimatedDelay):
        if delay.tau is None:
            if not recorded or plant.recording is None:
                raise ConfigError(
                    "delay", "estimate needs recorded data (plant=from_data, or DHP.from_env); give delay.tau"
                )
            section = {k: v for k, v in cfg.model.items() if k not in ("net", "checkpoint")}
            settings = IdentificationSettings.from_config(section)
            est = estimate_delay(plant.recording, delay.max, cfg.model.net, settings, seed, delay.tolerance)
            delay.choose(est.tau, est.scores, est.identifiable)
            with open_dict(cfg):
                cfg.delay.tau = est.tau  # the run folder records the choice: load() does not estimate again
            model_extra = {
                "delay_scores": est.scores,
                "delay_baseline": est.baseline,
                "delay_gain": est.gain,
                "delay_samples": est.samples,
            }
            metrics_extra["delay_identifiable"] = est.identifiable
        metrics_extra["delay_estimate"] = delay.tau
    if recorded:
        if plant.recording is not None:
            t = plant.make_transitions(delay)
            if plant.box_auto and sizes_config(cfg):
                # no box.x given: sized from the data's closed loop, the data kept near it
                metrics_extra["operating_box"] = size_recorded(plant, delay.bound)
                t = plant.transitions
            log.info(
                "%s: %d transitions at %s; %d rows dropped (x(k−τ) before the episode's first row)",
                plant.recording.source,
                len(t),
                delay.label(),
                t.dropped,
            )
            rec = plant.recording
            if (
                rec.reward is not None
            ):  # the env's own reward beside the cost U(k) of eq. (2) it is trained on
                with torch.no_grad():
                    U = plant.cost_terms(t.x, t.u, t.x_del)
                plant.reward_record = {
                    "env_reward_mean": float(torch.as_tensor(rec.reward[t.rows]).mean()),
                    "cost_U_mean": float(U.mean()),
                }
        metrics_extra.update(evaluated_on=plant.evaluated_on, data=plant.data_record())
        with open_dict(cfg):
            cfg.plant = plant.rebuild_config()
    return model_extra, metrics_extra
