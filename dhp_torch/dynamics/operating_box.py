"""The operating box sized from the plant's own closed loop, when the user gives none (issue 35).

The box ±box.x, ±box.u is where the model network is identified, where the training states are drawn
and where the verification starts its rollouts. A fixed box (±1.5, ±2) or the recorded data's range
is not sized from the plant: a box much wider than the closed loop's path asks the networks to fit
states no controller visits (and, with a strong nonlinearity, states no bounded input brings back),
while an input box smaller than the inputs the plant needs leaves the model blind where it matters.

Sizing, from samples only (never the plant's matrices):

1. a least-squares linear model x(k+1) ≈ A x(k) + Ad x(k−τ) + B u(k) of transitions in the initial
   box (a plant of equations: :data:`SIZING_SAMPLES` samples drawn as the identification draws them,
   on a fixed stream; recorded data: the share of its transitions nearest the origin that
   :func:`near_radius` keeps, since a linear model is a model at the origin);
2. that model's delay-augmented LQR at the window's delay b (the cost of eq. (2)) and its closed loop
   from the plant's φ over the horizon;
3. box.x = :data:`MARGIN_X` × the largest |x_i(k)| of that path (one half-width for every state),
   box.u = the larger of the initial input box and :data:`MARGIN_U` × the largest |u_j(k)|.

The box grows beyond the initial one only as far as the linear model that sized it holds: a plant of
equations whose box would grow is sampled in the grown box too, and where the linear model's relative
residual there is more than :data:`GROWTH_RESIDUAL` × its residual in the initial box (a nonlinearity
the linear path did not see), the box stays the initial one (``capped`` in the record, one line says
so; :func:`linear_holds`).

Recorded data keep, for the identification, the transitions nearest the box: those whose x(k) and
x(k−τ) lie within the larger of box.x and the :data:`NEAR_QUANTILE` quantile of their distance
max(‖x(k)‖∞, ‖x(k−τ)‖∞), and at least :data:`NEAR_MIN` of them (a recording of an unstable plant
under random inputs runs far outside the closed loop's path, and a model fitted there is poor near
the origin).

The same closed loop sizes the iteration budget when the user gives none (``trainer.i_max=null``, the
default): :func:`iteration_budget`, i_max = max(:data:`I_MAX_FLOOR`, ⌈:data:`SETTLING_FACTOR` · t_s⌉)
with t_s the path's settling time. From V₀ = 0 the i-th iterate of Algorithm 1 is an i-step cost, so a
plant that settles in t_s steps needs more than t_s iterations before the critic can stop changing.

The margins, the quantile and the budget's factor were chosen on the development half of the plant
suite (:mod:`dhp_torch.benchmarks`) and judged on its held-out half (docs/results.md). A user's own
``plant.box`` and ``trainer.i_max`` are used as given.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.core.constants import DTYPE
from dhp_torch.core.metrics import settling_time
from dhp_torch.data.recording import Transitions
from dhp_torch.dynamics.clock import OMEGA_FIT, OMEGA_FITS
from dhp_torch.dynamics.spread import relative_spread
from dhp_torch.models.identification import IdentificationSettings, sample_transitions
from dhp_torch.plants import DataPlant, Plant

log = logging.getLogger(__name__)

MARGIN_X = 1.25
"""box.x over the largest state of the sizing model's closed loop from φ."""
MARGIN_U = 1.5
"""box.u over the largest input of that closed loop (never below the initial input box)."""
NEAR_QUANTILE = 0.25
"""Recorded data: at least this share of the transitions is kept for the identification …"""
NEAR_MIN = 2000
"""… and at least this many (all of a smaller recording)."""
SIZING_SAMPLES = 2000
"""Transitions of a plant of equations the sizing model is fitted on (a fixed stream, seed 0)."""
I_MAX_FLOOR = 40
"""The sized iteration budget is never below this (the paper's examples' budget) …"""
WINDOW_I_MAX_FLOOR = 120
"""… or below this where the default chose the window view (``algo.state: null``,
:func:`~dhp_torch.dynamics.state.sized_view`; recorded as ``trainer.i_max_floor``). A window critic
with its linear part has n(b+1) more weights to settle: on the development half's two plants that read
the clock, one seed of each stopped at 40 iterations; with 80 every seed converged, after 24-55. Raised
to 120 when both views came to train at a constant τ ≥ 3: a window of ``bilinear_delayed_tau3``
(development) converged after 96, so the model's rank keeps it (+9.2 % → +2.5 % of J*); no held-out
cell and none of draws 192-239 moved (docs/research/plant_suite_views.md)."""
GROWTH_RESIDUAL = 1.5
"""How much the sizing model's relative residual may grow from the initial box to a grown box before
the box is kept at the initial one. Chosen on 48 plants drawn at random (:mod:`dhp_torch.benchmarks.fresh`,
draws 0-47, seen before the choice): the three whose default diverged on every seed, each with a
cubic term and a grown box (x ±1.88-2.76), had ratios 2.00-6.48; the other eight whose box grew, 1.00-
1.35; 1.5 is the round value in that gap. No suite plant's ratio is above 1.02, so no suite cell
moves; it was judged on draws 48-95, first trained after it at 82973d7
(docs/research/plant_suite_fresh.md)."""
GROWTH_FLOOR = 0.01
"""… measured against at least this relative residual: a model that explains all but 1 % of x(k+1) in
the grown box holds there, however small its residual inside (an exactly linear plant's is rounding)."""
SETTLING_FACTOR = 2.0
"""The sized i_max over the settling time of the sizing model's closed loop from φ (on the development
half, the slowest plant, t_s = 70, converged after 62-107 iterations)."""


@dataclass(frozen=True)
class SizedBox:
    """The sized box and what it came from (metrics.json's ``operating_box``)."""

    x: float
    u: float
    initial_x: float
    initial_u: float
    peak_x: float
    peak_u: float
    settling: int | None = None
    residual: float | None = None
    grown_residual: float | None = None
    capped: bool | None = None
    near: float | None = None
    kept: int | None = None
    of: int | None = None

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if v is not None}

    def line(self, name: str) -> str:
        kept = (
            ""
            if self.near is None
            else (
                f"; identification on the {self.kept} of {self.of} recorded transitions"
                f" within ±{self.near:.3g}"
            )
        )
        capped = (
            ""
            if not self.capped
            else (
                f"; x kept at the initial box: the linear model's relative residual grows from "
                f"{self.residual:.3g} to {self.grown_residual:.3g} in the grown box (more than "
                f"{GROWTH_RESIDUAL:g}×)"
            )
        )
        return (
            f"{name}: operating box sized from the closed loop of its least-squares linear model's LQR from "
            f"φ: x ±{self.x:.3g}, u ±{self.u:.3g} (the initial box was x ±{self.initial_x:.3g}, "
            f"u ±{self.initial_u:.3g}; the path's largest |x| {self.peak_x:.3g}, |u| {self.peak_u:.3g})"
            f"{kept}{capped}"
        )


def linear_fit(
    x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, x_next: torch.Tensor
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, Ad, B) of the least-squares fit x(k+1) ≈ A x(k) + Ad x(k−τ) + B u(k), each ``(N, ·)``."""
    n = x.shape[1]
    Z = torch.cat((x, x_del, u), dim=1).double().numpy()
    Theta, *_ = np.linalg.lstsq(Z, x_next.double().numpy(), rcond=None)
    return Theta[:n].T, Theta[n : 2 * n].T, Theta[2 * n :].T


def sizing_model(linear: tuple[np.ndarray, np.ndarray, np.ndarray], plant: Plant) -> SimpleNamespace:
    """The fitted (A, Ad, B) as a plant :class:`~dhp_torch.algorithms.classical.AugmentedLQR` designs
    for, with the plant's cost of eq. (2)."""
    return SimpleNamespace(
        nominal_linear=lambda: tuple(torch.as_tensor(M, dtype=DTYPE) for M in linear),
        Q=plant.Q,
        R=plant.R,
        gamma2=plant.gamma2,
    )


def closed_loop_peaks(
    A: np.ndarray, Ad: np.ndarray, B: np.ndarray, plant: Plant, b: int
) -> tuple[float, float, int | None]:
    """Largest |x_i(k)| and |u_j(k)| of the delay-augmented LQR of (A, Ad, B) at delay b, from φ, and
    the path's settling time (the metrics' criterion; ``None``: not within the horizon)."""
    lqr = AugmentedLQR(sizing_model((A, Ad, B), plant), tau=b)
    K, Phi, Gamma = lqr.K.numpy(), lqr.Phi, lqr.Gamma
    z = plant.initial_history(b).numpy().reshape(-1)
    peak_x, peak_u = float(np.abs(z).max()), 0.0
    path = [z[: plant.n]]
    for _ in range(plant.horizon):
        u = -K @ z
        peak_u = max(peak_u, float(np.abs(u).max()))
        z = Phi @ z + Gamma @ u
        peak_x = max(peak_x, float(np.abs(z[: plant.n]).max()))
        path.append(z[: plant.n])
    return peak_x, peak_u, settling_time(np.stack(path))


def size_box(plant: Plant, fit: dict) -> SizedBox:
    """The box of the module's rule from the sizing model ``fit`` of :func:`remember_fit`."""
    initial_x, initial_u = float(plant.box_x.max()), float(plant.box_u.max())
    if fit["linear"] is None:  # no stabilising LQR
        why = fit["error"]
        log.warning("%s: the operating box is kept (its linear model has no LQR: %s)", plant.name, why)
        return SizedBox(initial_x, initial_u, initial_x, initial_u, float("nan"), float("nan"))
    peak_x, peak_u, t_s = fit["peak_x"], fit["peak_u"], fit["settling"]
    if not np.isfinite(peak_x) or not np.isfinite(peak_u):
        return SizedBox(initial_x, initial_u, initial_x, initial_u, peak_x, peak_u)
    u = max(initial_u, MARGIN_U * peak_u)
    return SizedBox(MARGIN_X * peak_x, u, initial_x, initial_u, peak_x, peak_u, t_s)


def sized_plant(plant: Plant, b: int, size: bool = True) -> Plant:
    """A plant of equations with no box of its own gets the sized box for the window's delay ``b``
    (``size=False``, ``sizing=paper``: it keeps the initial box ±1.5 / ±2).

    In place: the agent's plant stays the object the user passed (``agent.plant is plant``); sizing
    again for another ``b`` starts from the initial box, so the box depends only on (plant, b).
    """
    if isinstance(plant, DataPlant) or getattr(plant, "recording", None) is not None:
        return plant  # recorded data: sized and fitted on its transitions (size_recorded, fitted)
    auto = getattr(plant, "box_auto", False)
    if auto and not size and plant.box_record is not None:  # sized for an earlier agent: the initial box
        plant.box_x, plant.box_u = plant.box_initial
        plant.box_record = None
    if not auto or not size:  # the user's box or the initial one: the sizing model is fitted in it
        if plant.sizing is None or plant.sizing["b"] != b:
            remember_fit(plant, sizing_samples(plant), b)
        return plant
    if plant.box_record is not None and plant.box_record.get("b") == b:
        return plant
    if plant.box_record is None:
        plant.box_initial = (plant.box_x, plant.box_u)
    plant.box_x, plant.box_u = plant.box_initial
    initial = sizing_samples(plant)
    box = size_box(plant, remember_fit(plant, initial, b))
    plant.box_x = torch.full((plant.n,), box.x, dtype=DTYPE)
    plant.box_u = torch.full((plant.m,), box.u, dtype=DTYPE)
    if box.x > box.initial_x:  # grown: only as far as the linear model holds
        box = linear_holds(box, plant.sizing["linear"], initial, sizing_samples(plant))
        plant.box_x = torch.full((plant.n,), box.x, dtype=DTYPE)
    plant.box_record = {**box.as_dict(), "b": b}
    log.info(box.line(plant.name))
    return plant


def relative_residual(linear: tuple[np.ndarray, ...], transitions: tuple[torch.Tensor, ...]) -> float:
    """RMS of x(k+1) − (A x(k) + Ad x(k−τ) + B u(k)) over the RMS of x(k+1), on ``transitions``."""
    A, Ad, B = linear
    x, x_del, u, x_next = (t.double().numpy() for t in transitions[:4])
    error = x_next - (x @ A.T + x_del @ Ad.T + u @ B.T)
    return float(np.sqrt((error**2).mean() / max((x_next**2).mean(), 1e-300)))


def linear_holds(
    box: SizedBox, linear: tuple[np.ndarray, ...], initial: tuple[torch.Tensor, ...], grown: tuple
) -> SizedBox:
    """``box`` (grown beyond the initial x) with the residuals of the sizing model on the ``initial``
    box's transitions and on the ``grown`` box's; x kept at the initial box where the second is more
    than :data:`GROWTH_RESIDUAL` × the first (at least :data:`GROWTH_FLOOR`; ``capped``)."""
    inside, outside = relative_residual(linear, initial), relative_residual(linear, grown)
    capped = outside > GROWTH_RESIDUAL * max(inside, GROWTH_FLOOR)
    x = box.initial_x if capped else box.x  # the box's line says so (SizedBox.line)
    return replace(box, x=x, residual=inside, grown_residual=outside, capped=capped)


def sizing_samples(plant: Plant, steps: bool = False) -> tuple[torch.Tensor, ...]:
    """The transitions (x, x_del, u, x_next) the sizing model of a plant of equations is fitted on:
    :data:`SIZING_SAMPLES` drawn in its present box as the identification draws them, on a fixed stream
    (and their steps k, with ``steps``: the same draws)."""
    with torch.random.fork_rng():  # an i.i.d. F(k) may draw from the global stream: leave it untouched
        torch.manual_seed(0)
        generator = torch.Generator().manual_seed(0)
        k_max = IdentificationSettings().k_max
        return sample_transitions(plant, SIZING_SAMPLES, k_max, generator, steps)


def sampled_period(plant: Plant) -> dict | None:
    """Whether F(k) of a plant of equations shows a period in its sizing samples (with their steps k,
    :func:`sizing_samples`): the record of the frequency fit a phase-aware identification runs
    (``omega``, ``fit_gain``, ``gain_needed``, ``identifiable``), or ``None`` where that fit is not
    registered (the research members register when :mod:`dhp_torch.variants` is imported). It changes
    no setting: a run that plans with the spread reports it
    (:func:`~dhp_torch.pipeline.settings.with_period`)."""
    if OMEGA_FIT not in OMEGA_FITS:
        return None
    x, x_del, u, x_next, k = sizing_samples(plant, steps=True)
    record = OMEGA_FITS.get(OMEGA_FIT).estimate(k, torch.cat((x, x_del, u), dim=-1), x_next)[1]
    keep = ("omega", "fit_gain", "gain_needed", "identifiable")
    return {key: record[key] for key in keep}


def remember_fit(plant: Plant, transitions: tuple[torch.Tensor, ...], b: int) -> dict:
    """Fit the sizing model on ``transitions`` and keep it on the plant (``plant.sizing``): ``{"b",
    "linear": (A, Ad, B) or None, "settling", "peak_x", "peak_u", "error", "spread"}``: its LQR's path
    from φ, its settling time and largest |x|, |u| (:func:`closed_loop_peaks`), or why there is none, and
    the share of x(k+1) no smooth function of the inputs explains
    (:func:`~dhp_torch.dynamics.spread.relative_spread`).

    The stages before the loop (the source, a recording's identification) fit it; the loop reads it and
    never samples the plant itself."""
    nan, error = float("nan"), ""
    try:
        linear = linear_fit(*transitions)
        peak_x, peak_u, t_s = closed_loop_peaks(*linear, plant, b)
    except (ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:  # no stabilising LQR
        linear, peak_x, peak_u, t_s, error = None, nan, nan, None, str(exc)
    spread = relative_spread(*transitions)
    plant.sizing = dict(
        b=b, linear=linear, settling=t_s, peak_x=peak_x, peak_u=peak_u, error=error, spread=spread
    )
    return plant.sizing


def fitted(plant: Plant, b: int) -> dict | None:
    """The plant's sizing model for delay b: the one a stage before the loop fitted, else (a recording
    whose transitions are made) fitted now on its transitions nearest the origin, else ``None``."""
    record = plant.sizing
    if record is not None and record["b"] == b:
        return record
    made = getattr(plant, "transitions", None) if getattr(plant, "recording", None) is not None else None
    if made is None:
        return None
    return remember_fit(plant, made.within(near_radius(made, 0.0)).as_tuple(), b)


def iteration_budget(plant: Plant, b: int, floor: int | None = None) -> dict:
    """The iteration budget of a training with no ``trainer.i_max`` of its own, and what it came from.

    ``{"i_max", "settling"}``: i_max = max(``floor``, ⌈:data:`SETTLING_FACTOR` · t_s⌉), t_s the
    settling time of the sizing model's LQR from φ (:func:`fitted`: the box's model, or the same fit on
    the plant's samples in its own box or on a recording's transitions nearest the origin); a path that
    does not settle within the horizon N counts as t_s = N. No sizing model, or one without an LQR:
    i_max = ``floor``, ``settling`` ``None``. ``floor``: the run's ``trainer.i_max_floor``
    (:data:`WINDOW_I_MAX_FLOOR` where the default chose the window view), recorded as ``floor``;
    ``None``: :data:`I_MAX_FLOOR`.
    """
    record = fitted(plant, b)
    given = {} if floor is None else {"floor": floor}
    floor = I_MAX_FLOOR if floor is None else floor
    if record is None or record["linear"] is None:
        return {"i_max": floor, "settling": None, **given}
    t_s = record["settling"]
    steps = plant.horizon if t_s is None else t_s
    return {"i_max": max(floor, math.ceil(SETTLING_FACTOR * steps)), "settling": t_s, **given}


def sizing_lqr(plant: Plant, b: int) -> AugmentedLQR | None:
    """The sizing model's delay-augmented LQR at delay b (the verification's reference design), or
    ``None`` without a sizing model (:func:`fitted`) or a stabilising LQR."""
    record = fitted(plant, b)
    if record is None or record["linear"] is None:
        return None
    return AugmentedLQR(sizing_model(record["linear"], plant), tau=b)


def near_radius(transitions: Transitions, box_x: float) -> float:
    """The radius the identification's recorded transitions are kept within (see the module)."""
    share = max(NEAR_QUANTILE, min(1.0, NEAR_MIN / len(transitions)))
    return max(box_x, float(torch.quantile(transitions.radius(), share)))


def size_recorded(plant: DataPlant, b: int) -> dict:
    """A plant of recorded data with no box.x of its own: its box sized and its transitions kept near
    it (:meth:`DataPlant.make_transitions` made them already); the record (metrics.json).

    The linear model is a model at the origin: it is fitted on the nearest transitions (the share of
    :func:`near_radius`), not on a random-input run far outside, where a strong nonlinearity or an
    unstable mode has taken the recording.
    """
    made = plant.transitions
    nearest = made.within(near_radius(made, 0.0))
    box = size_box(plant, remember_fit(plant, nearest.as_tuple(), b))
    near = near_radius(made, box.x)
    plant.box_x = torch.full((plant.n,), box.x, dtype=DTYPE)
    plant.box_u = torch.full((plant.m,), box.u, dtype=DTYPE)
    plant.box_auto = False
    kept = plant.keep_near(near)
    box = replace(box, near=near, kept=len(kept), of=len(made))
    log.info(box.line(plant.name))
    plant.box_record = box.as_dict()
    return plant.box_record
