"""Model network identification (Section 4.1): sample the true plant, fit x̂(k+1), freeze.

Sampling: x(k) and x(k−τ) independently uniform in the plant's operating box [−box.x, box.x]ⁿ,
u(k) uniform in [−box.u, box.u]ᵐ, and the step k uniform in {0, …, k_max−1} so that F(k) (cos k,
sin k, sin(k·dt)) sweeps its whole range. The delay enters the model as an input, x(k−τ(k)), not
through the sampling: independent x(k) and x(k−τ) cover the model's whole input space, where the
rollouts of the iteration may go. The model cannot see k: it learns the uncertain plant "on average".

A phase-aware model (``algo.phase``, :mod:`dhp_torch.variants.phase`) does see it, through the clock
c(k) = [cos ωk, sin ωk]: each member learns ω from its own samples, which carry their k
(:func:`~dhp_torch.variants.phase.estimate_omega`, through
:data:`~dhp_torch.dynamics.clock.OMEGA_FITS`; ``algo.omega`` gives it instead), and fits x(k+1) from
[x(k), x(k−τ), u(k), c(k)].

The fit is weighted least squares by Levenberg–Marquardt (:mod:`dhp_torch.models.lm`) on the training share,
keeping the weights with the lowest validation error; an ensemble identifies one model per member,
each from its own samples (its own generator), in one batched computation.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import torch

from dhp_torch.config.settings.model import IdentificationSettings
from dhp_torch.core.constants import DTYPE
from dhp_torch.core.errors import TrainingDivergedError
from dhp_torch.dynamics.clock import OMEGA_FIT, OMEGA_FITS
from dhp_torch.dynamics.state import columns_of
from dhp_torch.models.ensemble import ModelEnsemble, fit_members
from dhp_torch.models.lm import fit_least_squares
from dhp_torch.models.networks import ModelNet, TanhNet
from dhp_torch.plants import Plant

if TYPE_CHECKING:  # the writer is the caller's (pipeline/save.py opens it): no TensorBoard import here
    from torch.utils.tensorboard import SummaryWriter

log = logging.getLogger(__name__)

TAG_TRAIN = "model/train_loss"
TAG_VAL = "model/val_loss"


@dataclass
class Identification:
    """Summary of one identification, written to metrics.json under ``model``."""

    samples: int
    train_mse: float
    val_mse: float
    val_rel_rmse: float
    iterations: int
    seconds: float
    checkpoint: str | None = None
    ensemble: dict | None = None
    """``algo.uncertainty=ensemble``: its K members' errors
    (:func:`dhp_torch.models.ensemble.fit_members`)."""
    phase: dict | None = None
    """A phase-aware model: its ω, learnt (with the frequency fit's residuals and gain) or given."""
    phase_identifiable: bool | None = None
    """A phase-aware model whose ω was learnt: whether its samples show a period (the fit gain it is
    based on is ``phase.fit_gain``, :func:`dhp_torch.variants.phase.identifiability`)."""

    def as_dict(self) -> dict:
        return asdict(self)


def check_period(
    plant: Plant, generators: Sequence[torch.Generator], settings: IdentificationSettings
) -> None:
    """Refuse a phase-aware run whose samples show no period, before it writes a file.

    Each member's samples and ω search are those :func:`identify_model` will draw (from a copy of the
    member's generator, which is left as it was), judged by
    :func:`~dhp_torch.variants.phase.check_identifiable`
    (a :class:`~dhp_torch.core.errors.ConfigError` on ``algo.phase``); about a second per member."""
    records, fit = [], OMEGA_FITS.get(OMEGA_FIT)
    for g in generators:
        twin = torch.Generator().set_state(g.get_state())
        x, x_del, u, x_next, k = sample_transitions(plant, settings.samples, settings.k_max, twin, steps=True)
        records.append(fit.estimate(k, torch.cat((x, x_del, u), dim=-1), x_next)[1])
    fit.check(records)


def sample_transitions(
    plant: Plant, samples: int, k_max: int, generator: torch.Generator, steps: bool = False
) -> tuple[torch.Tensor, ...]:
    """``samples`` transitions (x, x_del, u, x_next) of the true plant from the operating box (and
    their steps k, with ``steps``)."""

    def box(half: torch.Tensor) -> torch.Tensor:
        return (2 * torch.rand(samples, half.numel(), generator=generator, dtype=DTYPE) - 1) * half

    x, x_del, u = box(plant.box_x), box(plant.box_x), box(plant.box_u)
    k = torch.randint(0, k_max, (samples,), generator=generator)
    with torch.no_grad():
        x_next = plant.step(x, x_del, u, k)
    return (x, x_del, u, x_next, k) if steps else (x, x_del, u, x_next)


def _warn_if_underdetermined(s: IdentificationSettings, train: int, net: TanhNet) -> None:
    """One warning line when the training share gives fewer equations (samples × outputs) than the
    model network has weights: the least-squares fit is then underdetermined (any such fit is exact)."""
    weights = sum(p.numel() for p in net.parameters()) // max(1, getattr(net, "members", 1))
    equations = train * int(net.out_dim)
    if equations < weights:
        log.warning(
            "model.val_fraction=%g leaves %d training transitions (%d equations) for the model network's "
            "%d weights: the fit is underdetermined; lower model.val_fraction or give more samples",
            s.val_fraction,
            train,
            equations,
            weights,
        )


def identify_model(
    plant: Plant,
    net: ModelNet | ModelEnsemble,
    generators: torch.Generator | Sequence[torch.Generator],
    settings: IdentificationSettings | None = None,
    writer: SummaryWriter | None = None,
    progress=None,
    transitions: tuple[torch.Tensor, ...] | None = None,
    omega: float | None = None,
) -> list[Identification]:
    """Fit ``net`` (one model per member) to sampled transitions, keep the best on validation, freeze.

    Member j draws its samples and its train/validation split from ``generators[j]``, as a run of its
    own with that generator would. Returns one :class:`Identification` per member.

    A :class:`~dhp_torch.models.ensemble.ModelEnsemble` has its nominal model identified so, then its K
    probabilistic members on bootstrap resamples of the same training share
    (:func:`~dhp_torch.models.ensemble.fit_members`).

    ``transitions``: given (x, x_del, u, x_next), each ``(N, ·)`` (recorded data,
    :mod:`dhp_torch.data`), every member fits those N instead of sampling the plant (``model.samples``
    is then N); member j still draws its own train/validation split from ``generators[j]``.

    The inputs carry the columns of ``net``'s member of :data:`~dhp_torch.dynamics.state.COLUMNS`,
    which learns what they need from the samples: for a phase-aware ``net``, member j learns ω from
    its samples, or takes ``omega``; the model holds them as ``net.omega`` afterwards.
    """
    s = settings or IdentificationSettings()
    if transitions is not None:
        s = replace(s, samples=int(transitions[0].shape[0]))
    gens = [generators] if isinstance(generators, torch.Generator) else list(generators)
    ensemble = net if isinstance(net, ModelEnsemble) else None
    net = net.nominal if ensemble is not None else net
    s.check_memory(plant, len(gens) * (1 + (ensemble.K if ensemble else 0)))
    start = time.perf_counter()
    n_val = max(1, round(s.val_fraction * s.samples))
    _warn_if_underdetermined(s, s.samples - n_val, net)
    parts, learnt = [], []
    columns = columns_of(getattr(net, "phase", 0))  # what the model's inputs carry beside [x, x_del, u]
    for g in gens:
        if transitions is None:
            x, x_del, u, x_next, k = sample_transitions(plant, s.samples, s.k_max, g, steps=True)
        else:
            (x, x_del, u, x_next), k = transitions, None
        perm = torch.randperm(s.samples, generator=g)
        X, member = columns.identify(k, torch.cat((x, x_del, u), dim=-1), x_next, omega)
        learnt.append(member)
        parts.append((X[perm[n_val:]], x_next[perm[n_val:]], X[perm[:n_val]], x_next[perm[:n_val]]))
    columns.judge(learnt)  # before the fit
    X_tr, T_tr, X_val, T_val = (torch.stack(p) for p in zip(*parts, strict=True))

    def observe(i: int, train_loss: torch.Tensor, val_loss: torch.Tensor) -> None:
        if writer is not None:
            writer.add_scalar(TAG_TRAIN, float(train_loss[0]) / plant.n, i)
            writer.add_scalar(TAG_VAL, float(val_loss[0]), i)
        if progress is not None:
            progress.set_postfix(model_val=f"{float(val_loss.max()):.2e}")
            progress.update(1)

    fit = fit_least_squares(
        net, X_tr, T_tr, max_iter=s.iterations, val=(X_val, T_val), on_iteration=observe, rows=s.gn_samples
    )
    net.requires_grad_(False)
    columns.keep(net, learnt)
    with torch.no_grad():
        predict = lambda X: TanhNet.forward(net, X)  # noqa: E731  (the model's stacked input [x, x_del, u])
        train_mse = ((predict(X_tr) - T_tr) ** 2).mean((-1, -2))
        val_mse = ((predict(X_val) - T_val) ** 2).mean((-1, -2))
        rel = (val_mse / (T_val**2).mean((-1, -2))).sqrt()
    members = [None] * len(gens)
    if ensemble is not None:
        bar = None if progress is None else lambda *_: progress.update(1)
        members = fit_members(ensemble, (X_tr, T_tr, X_val, T_val), gens, s.iterations, s.gn_samples, bar)
    seconds = time.perf_counter() - start
    out = []
    for j in range(len(gens)):
        if not (math.isfinite(float(train_mse[j])) and math.isfinite(float(val_mse[j]))):
            raise TrainingDivergedError(f"model identification: non-finite loss (member {j})")
        if members[j] is not None and not all(
            math.isfinite(v) for key in ("mean_val_mse", "covariance_val_rel_rmse") for v in members[j][key]
        ):
            raise TrainingDivergedError(f"model ensemble identification: non-finite loss (member {j})")
        out.append(
            Identification(
                samples=s.samples,
                train_mse=float(train_mse[j]),
                val_mse=float(val_mse[j]),
                val_rel_rmse=float(rel[j]),
                iterations=int(fit.steps[j]),
                seconds=seconds,
                ensemble=members[j],
                phase=learnt[j][1] if learnt[j] is not None else None,
                phase_identifiable=learnt[j][1].get("identifiable") if learnt[j] is not None else None,
            )
        )
    return out
