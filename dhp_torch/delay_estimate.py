"""``delay=estimate``: the constant delay τ chosen from recorded data by the model network's validation error.

The model network of Section 4.1 sees x(k−τ) only through its input: fitted at the wrong τ it cannot
explain the Ad x(k−τ) and f(·, x(k−τ)) parts of eq. (1), and its validation error stays high. For
every candidate τ = 0 … B one model network is fitted (the same initial weights, the same rows, the
same train/validation split: only the delayed input differs), all B+1 in one batched
Levenberg–Marquardt fit. The estimate is the smallest τ whose validation MSE is within
(1 + tolerance) of the best.

When it cannot tell: if x(k−τ) does not enter the plant (Ad = 0 and f free of x(k−τ)), every τ
explains the data equally and the scores agree within noise. Then more than one candidate lies
within the tolerance, the estimate is the smallest of them and ``identifiable`` is False (logged as
a warning; metrics.json ``delay_identifiable: false``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch
from omegaconf import open_dict

from dhp_torch.config import instantiate_checked
from dhp_torch.data import MIN_TRANSITIONS, Recording, transitions
from dhp_torch.identification import IdentificationSettings
from dhp_torch.lm import fit_least_squares
from dhp_torch.networks import TanhNet

log = logging.getLogger(__name__)


@dataclass
class DelayEstimate:
    """The chosen τ, every candidate's validation MSE (index τ), and whether the choice was unique."""

    tau: int
    scores: list[float]
    identifiable: bool
    samples: int

    def as_dict(self) -> dict:
        return {
            "delay_estimate": self.tau,
            "delay_scores": self.scores,
            "delay_identifiable": self.identifiable,
            "delay_samples": self.samples,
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
        The ``model.net`` config (its ``_target_`` a :class:`~dhp_torch.networks.ModelNet`).
    settings
        ``val_fraction``, ``iterations`` and ``gn_samples`` of the identification.
    seed
        Seeds the shared initial weights and the train/validation split.
    tolerance
        Relative width of a tie (see :func:`choose`).
    """
    s = settings or IdentificationSettings()
    data = [transitions(rec, tau, MIN_TRANSITIONS, first=max_tau) for tau in range(max_tau + 1)]
    N = len(data[0])
    g = torch.Generator().manual_seed(int(seed))
    with torch.random.fork_rng():
        torch.manual_seed(int(seed))
        net = instantiate_checked(net_cfg, "model.net", n=rec.n, m=rec.m)
    candidates = TanhNet.stack([net] * (max_tau + 1))  # the same initial weights for every τ
    X = torch.stack([torch.cat((d.x, d.x_del, d.u), -1) for d in data])
    T = torch.stack([d.x_next for d in data])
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
        scores = ((TanhNet.forward(candidates, X[:, val]) - T[:, val]) ** 2).mean((-1, -2)).tolist()
    tau, unique = choose(scores, tolerance)
    line = ", ".join(f"τ={t}: {v:.3e}" for t, v in enumerate(scores))
    log.info("delay estimate from %d transitions: τ = %d (validation MSE %s)", N, tau, line)
    if not unique:
        log.warning(
            "delay=estimate cannot tell the delay from this data: several τ fit within %.0f %% of the best "
            "(%s); the smallest, τ = %d, is used (x(k−τ) may not enter the plant, e.g. Ad = 0)",
            100 * tolerance,
            line,
            tau,
        )
    return DelayEstimate(tau, scores, unique, N)


def prepare_recorded(cfg, plant, delay, seed: int) -> tuple[dict, dict]:
    """The data stage of a run on recorded data: estimate τ if asked, make and check the transitions.

    Called while a run is set up, before any long work but the delay estimate itself (which needs
    only the data). Returns (what metrics.json's ``model`` gains, what metrics.json gains): the
    candidates' scores; ``evaluated_on`` (``model`` or ``simulator``), ``data`` (file, rows,
    episodes, transitions used and dropped, the env's reward beside U of eq. (2)), ``delay_estimate``.
    A plant of equations with ``delay=estimate`` is a :class:`ConfigError`.
    """
    from dhp_torch.config import ConfigError
    from dhp_torch.delays import EstimatedDelay
    from dhp_torch.plants.from_data import DataPlant

    model_extra: dict = {}
    metrics_extra: dict = {}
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
            model_extra = {"delay_scores": est.scores, "delay_samples": est.samples}
            metrics_extra["delay_identifiable"] = est.identifiable
        metrics_extra["delay_estimate"] = delay.tau
    if recorded:
        if plant.recording is not None:
            t = plant.make_transitions(delay)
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
