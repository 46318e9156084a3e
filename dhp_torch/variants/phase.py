"""The phase of a periodic uncertainty: ``algo.phase`` (harmonics) and ``algo.omega``.

When F(k) of eq. (1) is periodic in the step k (Example 1: F = cos k, Example 2: sin k), a controller
that treats it as noise is bounded away from the clairvoyant optimum (``experiments/phase_gain.py``
measures by how much), while the step k itself is known at run time. A phase-aware run carries the
clock c(k) = [cos θ(k), sin θ(k)], θ(k) = ω k, beside the state:

- ω is learnt from the identification samples, which carry their step k (:func:`estimate_omega`),
  unless ``algo.omega`` gives it;
- the model network reads [x(k), x(k−τ(k)), u(k), c(k)] and its linear part is scheduled on θ;
  the clock's successor is exact, c(k+1) = R(ω) c(k) (:class:`~dhp_torch.models.networks.ModelNet`);
- the critic and the action read their view's state and c(k), with linear parts
  Σ_j φ_j(θ) L_jᵀ X scheduled on the harmonics φ(θ) = [1, cos θ, sin θ, …, cos hθ, sin hθ]
  (:func:`harmonics`), and are anchored at the physical origin for every θ: λ̂(0, θ) = 0, û(0, θ) = 0
  (:class:`HarmonicFeatures`, the member ``harmonic`` of :data:`~dhp_torch.models.features.FEATURES`).

Whether the samples show a period at all is judged from the frequency fit's gain
(:func:`identifiability`): a phase-aware run on a plant whose F(k) has none (i.i.d. random, zero,
constant) is refused in one line naming ``algo.phase`` (:func:`check_identifiable`), since any ω the
search returns there is a spurious peak of the noise.

Inside the training the windows are clocked: each entry x(k−j) carries the clock of its step k − j
as two more columns (:func:`clocked`), so that shifting a window shifts its clock too
(:class:`ClockColumns`, the member ``clock`` of :data:`~dhp_torch.dynamics.state.COLUMNS`). Outside it
(the simulator, the verification on the model, a deployed controller) the state is the plant's own and
the clock is built from k.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import torch

from dhp_torch.core.constants import HARMONICS_MAX, OMEGA_GRID
from dhp_torch.core.errors import ConfigError
from dhp_torch.dynamics.clock import (
    CLOCK,
    OMEGA_FIT,
    OMEGA_FITS,
    at_steps,
    clock,
    clocked,
    draw_phases,
    harmonics,
    per_member,
    per_row,
    rotate,
    window_clocks,
)
from dhp_torch.dynamics.state import COLUMNS, StateView
from dhp_torch.models.features import FEATURES
from dhp_torch.models.networks import ModelNet, TanhNet
from dhp_torch.variants.phase_deploy import ClockDeployment

__all__ = [
    "CLOCK",
    "F_MIN",
    "MIN_GAIN",
    "ClockColumns",
    "HarmonicFeatures",
    "at_steps",
    "check_identifiable",
    "clock",
    "clocked",
    "draw_phases",
    "estimate_omega",
    "harmonics",
    "identifiability",
    "per_member",
    "per_row",
    "rotate",
    "window_clocks",
]

MIN_GAIN = 0.1
"""The least fit gain 1 − phased_mse / blind_mse that counts as a period (:func:`identifiability`).
Measured on 10⁴ samples (``model.samples``' default), sample seeds 0-2 each
(``experiments/phase_identifiable.py``): the periodic F(k) of the examples and the reactor gain
0.64-1.0, the plants without a period (i.i.d. random F, Example 2's f alone) 0.010-0.017."""
F_MIN = 10.0
"""The least F statistic of the phased fit's 2p extra regressors per output on N samples,
(gain / 2p) / ((1 − gain) / (N − 3p)), that counts as a period: chance alone gives about 1, the
measured aperiodic plants 2.4-4.1 (the ω search picks the luckiest frequency). It is what decides on
few samples, where the phased fit's many regressors gain much by chance; on 10⁴ :data:`MIN_GAIN` does."""
EXPLAINED = 1e-12
"""A phase-blind residual below this share of the targets' mean square leaves nothing for a period to
explain (a noise-free plant without uncertainty): the gain is then 0."""


def regressors(X: torch.Tensor) -> torch.Tensor:
    """The phase-blind regressors p = [1, X, X_i X_j (i ≤ j)] of the frequency fit: second order, so
    that a smooth nonlinearity (Example 2's f) does not hide the periodic part in the residual."""
    i, j = torch.triu_indices(X.shape[-1], X.shape[-1])
    return torch.cat((torch.ones_like(X[..., :1]), X, X[..., i] * X[..., j]), dim=-1)


def residual(omega: float, k: np.ndarray, P: np.ndarray, T: np.ndarray) -> float:
    """Mean squared residual of x(k+1) regressed by least squares on [P, cos(ωk) P, sin(ωk) P]."""
    c, s = np.cos(omega * k)[:, None], np.sin(omega * k)[:, None]
    A = np.concatenate((P, c * P, s * P), axis=1)
    coef, *_ = np.linalg.lstsq(A, T, rcond=None)
    return float(((A @ coef - T) ** 2).mean())


def identifiability(blind: float, phased: float, target_ms: float, samples: int, p: int) -> dict:
    """Whether a frequency fit found a period: its fit gain and the gain it needed.

    Parameters
    ----------
    blind, phased
        The mean squared residuals of the phase-blind and the phased fits.
    target_ms
        The targets' mean square (a residual below :data:`EXPLAINED` × it leaves nothing to explain).
    samples, p
        N transitions and the phase-blind regressors per output (the phased fit has 3p).

    Returns
    -------
    dict
        ``fit_gain`` 1 − phased / blind, ``gain_needed`` max(:data:`MIN_GAIN`, c / (1 + c)) with
        c = :data:`F_MIN` · 2p / (N − 3p) (the gain whose F statistic is :data:`F_MIN`), and
        ``identifiable``: gain ≥ needed.
    """
    gain = 0.0 if blind <= EXPLAINED * target_ms else 1.0 - phased / blind
    dof = samples - 3 * p
    c = F_MIN * 2 * p / dof if dof > 0 else math.inf
    needed = max(MIN_GAIN, 1.0 if math.isinf(c) else c / (1 + c))
    return {"fit_gain": gain, "gain_needed": needed, "identifiable": bool(gain >= needed)}


def check_identifiable(records: Sequence[dict]) -> None:
    """Refuse a phase-aware run whose ω search found no period in some member's samples.

    ``records``: the members' :func:`estimate_omega` records (a given ``algo.omega`` is the user's own
    knowledge and is not judged). Raises :class:`~dhp_torch.core.errors.ConfigError` on ``algo.phase``."""
    for j, r in enumerate(records):
        if r.get("given") or r["identifiable"]:
            continue
        who = f" of member {j}" if len(records) > 1 else ""
        raise ConfigError(
            "algo.phase",
            f"the samples{who} show no period in F(k): the phased fit cuts the phase-blind residual by "
            f"{100 * r['fit_gain']:.1f} % ({r['blind_mse']:.4g} → {r['phased_mse']:.4g}; a period needs "
            f"≥ {100 * r['gain_needed']:.0f} %), so ω = {r['omega']:.4g} is a spurious peak; use "
            "algo.phase=0 (the phase-blind controller) or give algo.omega",
        )


def estimate_omega(k: torch.Tensor, X: torch.Tensor, x_next: torch.Tensor) -> tuple[float, dict]:
    """ω of a periodic F(k) from transitions (k, X = [x, x(k−τ), u], x(k+1)) at integer steps ``k`` ``(N,)``.

    The model class is x(k+1) ≈ G₀ p + cos(ωk) G_c p + sin(ωk) G_s p (eq. (1) with F(k) =
    cos(ωk + ψ) is exactly this with p = [X, 1], ψ absorbed in G_c, G_s; :func:`regressors` adds
    the second-order terms). Two stages:

    1. the residual r of the phase-blind fit x(k+1) ≈ G₀ p carries cos(ωk)(G_c p) + sin(ωk)(G_s p), so
       the periodogram |Σ_s y_s e^{−iωk_s}|² of every product y = r_i p_j, summed, peaks at ω. The steps
       are integers: binned by k, each sum is one FFT (:func:`numpy.fft.rfft`), zero-padded to
       :data:`OMEGA_GRID` × the span of k, a grid over [0, π] (ω and 2π − ω give the same F(k) at
       integer k) four times finer than the peak's half-width;
    2. the exact least-squares residual of the phased fit is minimised over ω by a bounded scalar
       search within one grid step of the peak (:func:`scipy.optimize.minimize_scalar`): over steps up
       to 10⁴ an ω off by 10⁻⁴ already loses the phase.

    Returns ω and a record: the phase-blind and the phased fits' mean squared residuals (a plant
    without a periodic F(k) shows no gain), the coarse peak, the grid step and whether a period was
    found (:func:`identifiability`: ``fit_gain``, ``gain_needed``, ``identifiable``).
    """
    from scipy.optimize import minimize_scalar

    kk = k.detach().cpu().numpy().astype(np.int64)
    P = regressors(X).detach().cpu().numpy()
    T = x_next.detach().cpu().numpy()
    coef, *_ = np.linalg.lstsq(P, T, rcond=None)
    r = T - P @ coef
    blind = float((r**2).mean())
    k0 = kk - kk.min()
    span = int(k0.max()) + 1
    M = OMEGA_GRID * span
    products = (r[:, :, None] * P[:, None, :]).reshape(len(kk), -1)
    binned = np.zeros((span, products.shape[1]))
    np.add.at(binned, k0, products - products.mean(0))
    power = (np.abs(np.fft.rfft(binned, n=M, axis=0)) ** 2).sum(-1)
    power[0] = 0.0  # ω = 0 is the phase-blind fit itself
    step = 2 * math.pi / M
    peak = step * int(np.argmax(power))
    lo, hi = max(peak - step, 1e-12), min(peak + step, math.pi)
    kf = kk.astype(np.float64)
    best = minimize_scalar(
        residual, bounds=(lo, hi), args=(kf, P, T), method="bounded", options={"xatol": 1e-10}
    )
    omega = float(best.x)
    phased = residual(omega, kf, P, T)
    record = {
        "omega": omega,
        "coarse_peak": peak,
        "grid_step": step,
        "blind_mse": blind,
        "phased_mse": phased,
        **identifiability(blind, phased, float((T**2).mean()), len(kk), P.shape[1]),
    }
    return omega, record


@OMEGA_FITS.register(OMEGA_FIT)
class Periodogram:
    """ω from the periodogram of the phase-blind residual (:func:`estimate_omega`), judged by
    :func:`check_identifiable`: the member of :data:`~dhp_torch.dynamics.clock.OMEGA_FITS` the
    identification of a phase-aware model uses."""

    estimate = staticmethod(estimate_omega)
    check = staticmethod(check_identifiable)


@FEATURES.register("harmonic")
class HarmonicFeatures:
    """A phase-aware network's linear part and anchor: the member of
    :data:`~dhp_torch.models.features.FEATURES` for ``phase`` = h ≥ 1 harmonics.

    The last two inputs are the clock c = [cos θ, sin θ]. The tanh layer is anchored at the physical
    origin for every θ, F̂(X) = wᵀ(tanh(vᵀX + b) − tanh(vᵀ[0, c] + b)), and the linear part (always
    present) is scheduled on θ, Σ_j φ_j(θ) L_jᵀ X_x with X_x the inputs but the clock and φ the 2h + 1
    harmonics (:func:`harmonics`): Φ = φ(θ) ⊗ X_x, the block of φ_0 = 1 first.
    """

    linear = True
    identity = False

    def __init__(self, phase: int) -> None:
        self.phase = phase

    def check(self, net: TanhNet) -> None:
        """Refuse a network with no input beside the clock, or whose tanh layer reads x(k−τ(k))."""
        if net.delayed_n:
            problem = "delayed is not built for a phase-aware network (algo.phase=0)"
            raise ConfigError(".hidden_input", problem)
        if net.in_dim <= CLOCK:
            problem = f"a phase-aware network needs inputs beside the clock, got {net.in_dim}"
            raise ConfigError(".phase", problem)

    def width(self, in_dim: int) -> int:
        """(2h + 1)·(in − 2) columns of φ(θ) ⊗ X_x."""
        return (2 * self.phase + 1) * (in_dim - CLOCK)

    def features(self, X: torch.Tensor) -> torch.Tensor:
        """φ(θ) ⊗ X_x ``(..., (2h+1)·(in−2))`` of inputs X = [X_x, c] ``(..., in)``."""
        phi = harmonics(X[..., -CLOCK:], self.phase)
        return (phi.unsqueeze(-1) * X[..., :-CLOCK].unsqueeze(-2)).flatten(-2)

    def hidden(self, net: TanhNet, X: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        """tanh(vᵀX + b) − tanh(vᵀ[0, c] + b): F̂(0, θ) = 0 for every θ."""
        b = 0.0 if net.b is None else net.b
        anchor = torch.tanh(X[..., -CLOCK:] @ net.v[:, -CLOCK:] + b)
        return torch.tanh(X @ net.v + b) - anchor

    def anchor_inputs(self, net: TanhNet, Xt: torch.Tensor) -> torch.Tensor:
        """X̃₀ = [0, c, 1]: a fit's inputs X̃ with the physical inputs zeroed."""
        X0t = torch.zeros_like(Xt)
        clock_and_bias = slice(net.in_dim - CLOCK, Xt.shape[-1])
        X0t[..., clock_and_bias] = Xt[..., clock_and_bias]
        return X0t


@COLUMNS.register("clock")
class ClockColumns(ClockDeployment):
    """A phase-aware window entry: x(k−j) and the clock c(k−j) of its step, ``(..., n + 2)``; the networks
    read x(k)'s clock last. The member of :data:`~dhp_torch.dynamics.state.COLUMNS` for ``phase`` ≥ 1;
    its parts around the training are :class:`~dhp_torch.variants.phase_deploy.ClockDeployment`'s."""

    width = CLOCK

    @staticmethod
    def at_steps(view: StateView, window: torch.Tensor, k: torch.Tensor | int) -> torch.Tensor:
        """Each entry of a plain window at step(s) k with the clock of its own step (:func:`clocked`)."""
        if view.omega is None:
            raise ValueError("this phase-aware view has no frequency ω yet: identify the model first")
        rows = window.shape[:-2]  # (members, batch) or a member-major (members·batch,)
        omega = per_member(view.omega, rows) if len(rows) == 2 else per_row(view.omega, rows[0])
        return clocked(window, omega, k)

    @staticmethod
    def bind(view: StateView, omega) -> StateView:
        """The view with its members' ω, as the model network holds them."""
        if omega is None:
            raise ValueError("a phase-aware run needs a phase-aware model network (with its ω)")
        return dataclasses.replace(view, omega=tuple(float(w) for w in omega))

    @staticmethod
    def append(view: StateView, X: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        """X with the clock of x(k) appended."""
        return torch.cat((X, window[..., 0, view.n :]), dim=-1)

    @staticmethod
    def info(view: StateView) -> dict:
        """The harmonics and the members' ω."""
        return {"phase": view.phase, "omega": list(view.omega or [])}

    @staticmethod
    def read(info: dict) -> dict:
        """The ``phase`` and ``omega`` a checkpoint recorded, checked (a damaged one: ``ValueError``)."""
        phase, omega = info["phase"], info.get("omega")
        if isinstance(phase, bool) or not isinstance(phase, int) or not 1 <= phase <= HARMONICS_MAX:
            raise ValueError(f"the view's 'phase' must be 1 … {HARMONICS_MAX} harmonics, got {phase!r}")
        good = lambda w: not isinstance(w, bool) and isinstance(w, float | int) and 0 < w <= math.pi  # noqa: E731
        if not isinstance(omega, list) or not omega or not all(good(w) for w in omega):
            raise ValueError(
                f"the view's 'omega' must be a list of ω in (0, π], one per member, got {omega!r}"
            )
        return {"phase": phase, "omega": tuple(float(w) for w in omega)}

    @staticmethod
    def step(model: ModelNet, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """[x̂(k+1), R(ω) c(k)] of clocked states: the model reads x(k)'s clock (x(k−τ(k))'s is not
        read) and steps it on exactly, never learnt."""
        if model.omega is None:
            raise ValueError("this phase-aware model network has no frequency ω yet: identify it first")
        n, c = model.n, x[..., model.n :]
        x_next = model.network(torch.cat((x[..., :n], x_del[..., :n], u, c), dim=-1))
        if c.ndim != 3 and model.members > 1:
            raise ValueError("a phase-aware model ensemble steps (members, batch, n+2) states")
        omega = per_member(model.omega, c.shape[:-1]) if c.ndim == 3 else float(model.omega[0])
        return torch.cat((x_next, rotate(c, omega)), dim=-1)

    @staticmethod
    def model_spec(model: ModelNet) -> dict:
        """The members' ω."""
        return {"omega": list(model.omega or [])}

    @staticmethod
    def stage_cost(cost, view: StateView, planning):
        """U(k) on the state part of clocked entries; it plans with ``algo.uncertainty=none`` only (the
        plant's structured F term and the model ensemble know no clock)."""
        if planning.active:
            raise ConfigError(
                "algo.phase",
                f"a phase-aware run plans with algo.uncertainty=none (the clock carries F(k)'s phase); "
                f"got {planning.mode}",
            )
        physical = view.physical
        return lambda x, u, x_del: cost(physical(x), u, physical(x_del))

    @staticmethod
    def identify(k, X: torch.Tensor, x_next: torch.Tensor, omega: float | None):
        """X with the clock of its steps k, at the given ``omega`` (``algo.omega``) or at ω learnt from
        these samples (the member of :data:`OMEGA_FITS`); and (ω, its record)."""
        if k is None:
            raise ConfigError(
                "algo.phase",
                "needs the step k of every transition; recorded data carry none (use algo.phase=0)",
            )
        fit = OMEGA_FITS.get(OMEGA_FIT)
        w, record = (omega, {"omega": omega, "given": True}) if omega else fit.estimate(k, X, x_next)
        return torch.cat((X, at_steps(w, k)), dim=-1), (w, record)

    @staticmethod
    def judge(learnt: list) -> None:
        """No period in some member's samples, no phase-aware run (:func:`check_identifiable`)."""
        OMEGA_FITS.get(OMEGA_FIT).check([record for _, record in learnt])

    @staticmethod
    def keep(model: ModelNet, learnt: list) -> None:
        """The members' ω, held by the model as ``omega``."""
        model.omega = tuple(w for w, _ in learnt)

    @staticmethod
    def draw(generators: Sequence[torch.Generator], shape: tuple[int, ...]) -> torch.Tensor:
        """The phases θ ``(E, *shape)`` of the newest entries, one draw per member (:func:`draw_phases`)."""
        return torch.stack([draw_phases(g, shape) for g in generators])

    @staticmethod
    def attach(window: torch.Tensor, theta: torch.Tensor, omega: Sequence[float] | None) -> torch.Tensor:
        """Windows ``(E, B, L, n)`` with the clocks of phases θ ``(E, B)`` at the members' ω appended."""
        if omega is None:
            raise ValueError("a phased state source needs its ω (bind_clock) before it is sampled")
        clocks = window_clocks(theta, window.shape[-2], per_member(omega, theta.shape))
        return torch.cat((window, clocks.expand(*window.shape[:-1], CLOCK)), dim=-1)
