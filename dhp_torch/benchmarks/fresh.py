"""Plants of eq. (1) drawn at random: a third set, never used to choose a setting (issue 35).

The suite's two halves were written by hand, and the held-out half has been read at every judgement
of a default since. These plants come from a seeded generator instead, so that nobody wrote them or
saw a trained controller on them before a default was fixed. ``python -m dhp_torch.benchmarks
half=fresh`` reports the trained default on them beside J* and the nominal LQR, with the same target
as the halves. A group of draws is reported once, at the default of its day; a change it leads to is
judged on the next group, drawn but never trained before (:data:`FRESH_COUNT`).

Draw i (``fresh_00`` … ) takes numpy's generator seeded with (:data:`FRESH_SEED`, i, t), for
t = 0, 1, … until a draw is kept:

- n ∈ {1, 2, 3, 4}, m ∈ {1, 2} with m ≤ n, τ ∈ {1, …, 4}, all uniform. One plant in four runs under
  a random delay Rand[1, τ + 1] (seeded) instead of the constant τ.
- A = r M / ρ(M), with M standard normal and r uniform in [0.8, 1.1], so some are unstable.
  Ad = 0.1 a M', with M' standard normal and a uniform in [0, 1].
- B = g M'', with M'' standard normal and g uniform in [0.3, 1.2].
- F(k) is one of zero, constant (a value uniform in [−1, 1]), cos k, sin k or i.i.d. random. It enters
  as ΔA = H F E1 and ΔB = H F E2, with H = 0.1 N (n × 1), E1 = 0.5 N (1 × n), E2 = 0.3 N (1 × m).
- f is one of linear (none), saturating c (tanh x_i − x_i), cubic −c x_i³ or bilinear c x_i x_j(k−τ),
  in state i, with c uniform in [0.1, 0.5] (:class:`Term`).
- x0 is uniform in the cube, scaled so that ‖x0‖∞ = 1. N = 100, Q = I, R = I, γ² = 0.1.

A draw is kept when the nominal delay-augmented LQR (designed at the bound b) exists and settles the
true plant from φ within half the horizon (N ≥ 2 t_s), the criterion the suite's plants were written
to. The criterion reads the plant and that LQR only, never a trained controller.

The wide draws (``wide_00`` …, ``half=wide``) take (:data:`WIDE_SEED`, i, t) and the same generator
with n ∈ {5, 6} and m ∈ {1, 2, 3} (m ≤ n): the range of the suite's larger plants, which the draws
above do not reach (:data:`WIDE_COUNT`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

from dhp_torch.algorithms.classical import AugmentedLQR, augment
from dhp_torch.benchmarks.plants import Benchmark
from dhp_torch.dynamics.builders import linear_plant, make_delay
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import Plant

FRESH_SEED = 20261225
"""The generator's seed (fixed on 2026-12-25, before any draw was trained)."""
FRESH_COUNT = 336
"""How many plants ``half=fresh`` draws, and what each group judges. Draws 0-11 were first trained
before ``trainer.patience`` was sized, and one seed of ``fresh_08`` showed the defect that setting
mends (:data:`~dhp_torch.config.settings.sizing.SIZED_PATIENCE`). Draws 12-47 were first trained
after it, and three of them (``fresh_12``, ``fresh_33``, ``fresh_40``) showed the box grown past
where its linear model holds (:data:`~dhp_torch.dynamics.operating_box.GROWTH_RESIDUAL`, chosen on
draws 0-47). Draws 48-95 were first trained after both, and one of them (``fresh_62``, under a random
delay) lost to the window's LQR in the paper's view. Draws 96-143 were first trained after both views
were trained under a delay that changes (:mod:`dhp_torch.pipeline.views`): they judge that change.
Draws 144-191 were first trained at that default and, beside it, with both views at a constant
delay too (measured and not taken, docs/research/plant_suite_modes.md). Draws 192-239 were first
trained after both views were taken at a constant delay τ ≥ 3 too
(:data:`~dhp_torch.dynamics.state.BOTH_TAU`): they judge that change. Draws 240-287 were first
trained after the window was taken where the paper's view does not converge at one τ ≤ 2 (chosen
on draws 0-239, :func:`~dhp_torch.dynamics.state.sized_view`): they judge that change. Draws 288-335
were first trained at that default and, beside it, with both views at every constant τ ≤ 2
(measured and not taken, docs/research/plant_suite_views.md)."""
WIDE_SEED = 20261226
"""The seed of the wide draws (``half=wide``: n 5-6, m 1-3), fixed on 2026-12-25 after the drawn
plants above had judged every default and before any wide draw was trained: the drawn plants stop at
n = 4, where the suite's held-out half reaches n = 6."""
WIDE_COUNT = 24
"""How many wide draws ``half=wide`` runs: draws 0-23 were first trained at the default of 415f335."""
HORIZON = 100
"""N of every drawn plant."""
F_KINDS = ("zero", "constant", "cos", "sin", "random")
TERMS = ("linear", "saturating", "cubic", "bilinear")
TRIES = 100
"""Sub-draws before a draw gives up (none has needed more than a few)."""


class Term:
    """f(x(k), x(k−τ)) of a drawn plant: a ``kind`` of :data:`TERMS` in state ``i`` with gain ``c``
    (``bilinear``: times the delayed state ``j``), ``(batch, n)``. (A plain class: a dataclass would be
    read as a structured config where the plant is built.)"""

    def __init__(self, kind: str, c: float, i: int, j: int, n: int) -> None:
        self.kind, self.c, self.i, self.j, self.n = kind, c, i, j, n

    def __repr__(self) -> str:
        return f"Term({self.kind!r}, c={self.c:.3f}, i={self.i}, j={self.j})"

    def __call__(self, x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        xi = x[..., self.i]
        if self.kind == "saturating":
            v = self.c * (torch.tanh(xi) - xi)
        elif self.kind == "cubic":
            v = -self.c * xi**3
        else:
            v = self.c * xi * x_del[..., self.j]
        e = torch.zeros(self.n, dtype=x.dtype)
        e[self.i] = 1.0
        return v.unsqueeze(-1) * e


@dataclass(frozen=True)
class Draw:
    """One kept draw: the plant's settings for :func:`~dhp_torch.dynamics.builders.linear_plant`, its
    delay, and what the suite's table says of it."""

    settings: dict
    delay: int | dict
    stable: bool
    F: str
    f: str


def _radius(M: np.ndarray) -> float:
    return float(np.abs(np.linalg.eigvals(M)).max())


def _candidate(rng: np.random.Generator, index: int, wide: bool = False) -> Draw:
    """One draw of the generator of the module docstring (not yet checked); ``wide``: n 5-6 and m up to
    3, the rest as drawn."""
    n = int(rng.integers(5, 7) if wide else rng.integers(1, 5))
    m = int(rng.integers(1, min(n, 3 if wide else 2) + 1))
    tau = int(rng.integers(1, 5))
    M = rng.standard_normal((n, n))
    A = rng.uniform(0.8, 1.1) * M / _radius(M)
    Ad = 0.1 * rng.uniform(0.0, 1.0) * rng.standard_normal((n, n))
    B = rng.uniform(0.3, 1.2) * rng.standard_normal((n, m))
    kind = F_KINDS[int(rng.integers(len(F_KINDS)))]
    H, E1, E2 = (
        0.1 * rng.standard_normal((n, 1)),
        0.5 * rng.standard_normal((1, n)),
        0.3 * rng.standard_normal((1, m)),
    )
    uncertainty = {"kind": kind}
    if kind == "constant":
        uncertainty["value"] = float(rng.uniform(-1.0, 1.0))
    if kind == "random":
        uncertainty["seed"] = index
    term = TERMS[int(rng.integers(len(TERMS)))]
    i, j = int(rng.integers(n)), int(rng.integers(n))
    f = None if term == "linear" else Term(term, float(rng.uniform(0.1, 0.5)), i, j, n)
    x0 = rng.uniform(-1.0, 1.0, n)
    x0 = x0 / np.abs(x0).max()
    varying = bool(rng.uniform() < 0.25)
    delay: int | dict = {"a": 1, "b": tau + 1, "seed": index} if varying else tau
    b = tau + 1 if varying else tau
    settings = dict(
        A=A.tolist(),
        Ad=Ad.tolist(),
        B=B.tolist(),
        H=H.tolist(),
        E1=E1.tolist(),
        E2=E2.tolist(),
        Ed=np.zeros((1, n)).tolist(),
        uncertainty=uncertainty,
        f=f,
        x0=x0.tolist(),
        gamma2=0.1,
        horizon=HORIZON,
        name=_name(index, wide),
    )
    return Draw(settings, delay, _radius(augment(A, Ad, B, b)[0]) < 1, kind, term)


def _kept(draw: Draw) -> bool:
    """The suite's criterion: the nominal augmented LQR exists and settles the true plant from φ within
    half the horizon."""
    plant, delay = linear_plant(**draw.settings), make_delay(draw.delay)
    try:
        lqr = AugmentedLQR(plant, delay)
    except (ValueError, np.linalg.LinAlgError, ArithmeticError):
        return False
    m = simulate(plant, lqr, delay).metrics(plant)
    return bool(m["settled"]) and m["settling_time"] is not None and 2 * m["settling_time"] <= HORIZON


def _name(index: int, wide: bool) -> str:
    return f"{'wide' if wide else 'fresh'}_{index:02d}"


@functools.cache
def draw(index: int, wide: bool = False) -> Draw:
    """Draw ``index`` of the module docstring (``wide``: of the wide draws): the first sub-draw the
    criterion keeps."""
    seed = WIDE_SEED if wide else FRESH_SEED
    for t in range(TRIES):
        candidate = _candidate(np.random.default_rng([seed, index, t]), index, wide)
        if _kept(candidate):
            return candidate
    raise RuntimeError(f"{_name(index, wide)}: no draw of {TRIES} was kept")


def fresh_plant(index: int, wide: bool = False) -> Plant:
    """The true plant of draw ``index`` (``wide``: of the wide draws)."""
    return linear_plant(**draw(index, wide).settings)


def benchmark(index: int, wide: bool = False) -> Benchmark:
    """Draw ``index`` as a row of the suite (a plant of equations)."""
    d = draw(index, wide)
    build = functools.partial(fresh_plant, index, wide)
    functools.update_wrapper(build, fresh_plant)
    return Benchmark(_name(index, wide), build, d.delay, "equations", d.stable, d.F, d.f)


def fresh_names(count: int = FRESH_COUNT) -> tuple[str, ...]:
    return tuple(_name(i, False) for i in range(count))


def wide_names(count: int = WIDE_COUNT) -> tuple[str, ...]:
    return tuple(_name(i, True) for i in range(count))


def fresh_benchmark(name: str) -> Benchmark | None:
    """The benchmark of a ``fresh_NN`` or ``wide_NN`` name (``None`` for any other name)."""
    prefix, _, digits = name.partition("_")
    if prefix not in ("fresh", "wide") or not digits.isdigit():
        return None
    return benchmark(int(digits), wide=prefix == "wide")


__all__ = [
    "FRESH_COUNT",
    "WIDE_COUNT",
    "fresh_benchmark",
    "fresh_names",
    "fresh_plant",
    "wide_names",
]
