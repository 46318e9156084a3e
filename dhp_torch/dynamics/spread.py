"""How much of x(k+1) the data leave unexplained, and the planning mode sized from it (issue 35).

A run that gives no ``algo.uncertainty`` (``null``, the DHP default) plans with the spread of x(k+1)
the samples show (``ensemble``, :mod:`dhp_torch.models.ensemble`) when that spread is large, and with
certainty equivalence (``none``, Algorithm 1) otherwise. The spread is measured before any network is
built, on the transitions the sizing model of :mod:`dhp_torch.dynamics.operating_box` is fitted on
(samples of the plant drawn as the identification draws them, or a recording's transitions nearest the
origin): a least-squares fit of x(k+1) on the monomials of z = [x(k), x(k−τ), u(k)] up to degree
:func:`degree_for` (so that a smooth nonlinearity, bilinear, cubic, sin, tanh, is explained and does not
count as spread), on the first :data:`FIT_SHARE` of them, and its relative validation RMSE on the rest,

    ρ = √( Σ‖x(k+1) − x̂(k+1)‖² / Σ‖x(k+1)‖² )   over the held-back transitions.

What no function of z explains is what the model network cannot learn either: F(k), which it does not
see, or noise. On the plant suite's first 23 plants ρ is within 0.03 of the identified model network's own
relative validation RMSE (metrics.json's ``model.val_rel_rmse``).

The rule, chosen on the development half of the plant suite (:mod:`dhp_torch.benchmarks`): ``ensemble``
when ρ > :data:`SPREAD_THRESHOLD`, else ``none``. ``sizing=paper`` keeps ``none``, and an
``algo.uncertainty`` the user gives is used as given.

A run the rule sends to the spread also relaxes its iteration (``trainer.relaxation: null``,
:func:`sized_relaxation`): critic_{i+1} is fitted to β·T(λ̂_i) + (1 − β)·λ̂_i with β =
:data:`SPREAD_RELAXATION`. Planning with the spread, the plain iteration (β = 1) can cycle: on the
plant suite, seed 0 of ``gain_zero_three_cos`` (development half) and seed 0 of ``uncertain_chain_cos``
(held out) kept a critic change of 1-3 % for over 100 iterations, the second's V_i(x0) alternating
between two values from one iteration to the next. (Both histories were read to find the cause, so
the held-out plant's later 3/3 is not an independent judgment; β and where it applies were chosen on
the development half's numbers.) The fixed points of the relaxed iteration are those of the plain one.

A run the rule sends to the spread whose samples also show a period of F(k) in the step k (the
frequency fit of the phase-aware identification, run on the same sizing samples:
:func:`~dhp_torch.dynamics.operating_box.sampled_period`) reads the clock instead (``algo.phase:
null`` becomes :data:`SIZED_PHASE`, with certainty equivalence and β = 1): what the spread was, a
periodic F(k), the model, critic and action then see. The controller reads [cos ωk, sin ωk] of the
absolute step k, which it needs at run time.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch

SPREAD_THRESHOLD = 0.3
"""ρ above which the default plans with the spread. On the development half the spread paid where
ρ ≥ 0.42 (J −18 % and −6 % against certainty equivalence) and not at ρ = 0.20 (within 0.1 %, with one
seed's training diverging); 0.3 is the round value inside that gap."""
SPREAD_RELAXATION = 0.5
"""β of a run whose planning mode was sized to the spread. Chosen on the development half: with it
``gain_zero_three_cos`` converges on 3/3 seeds (1/3 stopped at i_max with β = 1) at a median J of
3.905 (4.099 with β = 1), ``gain_zero_scalar_unstable`` is unchanged; more LM iterations per fit
instead (``trainer.fit_iterations=40``) left 2/3 of ``gain_zero_three_cos`` at i_max."""
SIZED_PHASE = 2
"""``algo.phase`` of a run sent to the spread whose samples show a period. Chosen on the development
half (phase-aware, certainty equivalence, β = 1, against the spread): ``gain_zero_three_cos`` 3.905
→ 3.698 (+6.8 % → +1.1 % of J*, 3/3 converged), ``gain_zero_scalar_unstable`` 1.726 → 1.690 (2/3 →
3/3 converged); one harmonic gave 3.681 and 1.689 there, but two is what was run on every plant of
both halves."""
FIT_SHARE = 0.75
"""The share of the transitions the polynomial is fitted on; ρ is measured on the rest."""
SAMPLES_PER_FEATURE = 10
"""The polynomial's degree is the highest whose monomials number at most the fitted transitions over
this (never below 1: the linear fit)."""
MAX_DEGREE = 3


def monomials(Z: np.ndarray, degree: int) -> np.ndarray:
    """[1, z_i, z_i z_j, …] of every row of ``Z`` ``(N, d)``, up to ``degree``."""
    columns = [np.ones(len(Z))]
    for k in range(1, degree + 1):
        for index in itertools.combinations_with_replacement(range(Z.shape[1]), k):
            columns.append(np.prod(Z[:, index], axis=1))
    return np.stack(columns, axis=1)


def degree_for(d: int, rows: int) -> int:
    """The highest degree ≤ :data:`MAX_DEGREE` whose math.comb(d + degree, degree) monomials of d inputs
    number at most ``rows`` / :data:`SAMPLES_PER_FEATURE` (at least 1)."""
    fits = [q for q in range(1, MAX_DEGREE + 1) if math.comb(d + q, q) * SAMPLES_PER_FEATURE <= rows]
    return max(fits, default=1)


def relative_spread(x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, x_next: torch.Tensor) -> float:
    """ρ of the module docstring for transitions ``(N, ·)`` each (``nan`` with fewer than 8 of them or
    an x(k+1) that is zero on the held-back share)."""
    Z = torch.cat((x, x_del, u), dim=1).double().numpy()
    T = x_next.double().numpy()
    N = len(Z)
    train = int(FIT_SHARE * N)
    if N < 8 or train >= N:
        return math.nan
    F = monomials(Z, degree_for(Z.shape[1], train))
    theta, *_ = np.linalg.lstsq(F[:train], T[:train], rcond=None)
    residual = T[train:] - F[train:] @ theta
    scale = float((T[train:] ** 2).sum())
    return math.sqrt(float((residual**2).sum()) / scale) if scale > 0 else math.nan


def sized_uncertainty(spread: float | None, sizes: bool) -> dict:
    """The planning mode of a run that gives no ``algo.uncertainty``: ``{"mode", "spread",
    "threshold"}`` (``sizes`` False, ``sizing=paper``, or no spread measured: ``none``)."""
    large = sizes and spread is not None and math.isfinite(spread) and spread > SPREAD_THRESHOLD
    return {"mode": "ensemble" if large else "none", "spread": spread, "threshold": SPREAD_THRESHOLD}


def sized_relaxation(planned: dict | None) -> float:
    """``trainer.relaxation: null``: :data:`SPREAD_RELAXATION` where the planning mode was sized to the
    spread (``planned``, :func:`sized_uncertainty`'s record as the run kept it), else 1 (Algorithm 1)."""
    return SPREAD_RELAXATION if planned is not None and planned["mode"] == "ensemble" else 1.0
