"""The clock c(k) = [cos θ(k), sin θ(k)], θ(k) = ω k, that a phase-aware state carries: its arithmetic.

A phase-aware run (``algo.phase``, the research variant :mod:`dhp_torch.variants.phase`) appends the clock
to the state: a window entry is ``(n + 2)`` wide, a network's input ends with c(k), the model's clock steps
on exactly, c(k+1) = R(ω) c(k). The floors that handle those tensors (the state views, the sources of
training states, the networks and their fits, the plant's model) need the clock's arithmetic, and only
that: how ω is learnt and whether the samples show a period at all is the variant's, reached through
:data:`OMEGA_FITS`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from dhp_torch.core.constants import DTYPE
from dhp_torch.core.registry import Family

CLOCK = 2
"""Columns of the clock [cos θ, sin θ] appended to a clocked state."""


def clock(theta: torch.Tensor) -> torch.Tensor:
    """[cos θ, sin θ] ``(..., 2)`` of phases ``(...)``."""
    return torch.stack((torch.cos(theta), torch.sin(theta)), dim=-1)


Omega = float | torch.Tensor
"""One ω, or one per row (a tensor broadcastable to the rows' shape: ensemble members learn their own)."""


def per_member(omegas: Sequence[float], shape: tuple[int, ...]) -> Omega:
    """The members' ω for rows of ``shape``: one float for one member, else ``(E, 1, …)`` for rows
    ``(E, …)`` with the members leading (``len(shape)`` axes)."""
    if len(omegas) == 1:
        return float(omegas[0])
    return torch.tensor(omegas, dtype=DTYPE).reshape(-1, *([1] * (len(shape) - 1)))


def per_row(omegas: Sequence[float], rows: int) -> Omega:
    """The members' ω for a member-major batch of ``rows`` rows (``rows / E`` per member)."""
    if len(omegas) == 1:
        return float(omegas[0])
    return torch.tensor(omegas, dtype=DTYPE).repeat_interleave(rows // len(omegas))


def at_steps(omega: Omega, k: torch.Tensor | int) -> torch.Tensor:
    """The clock c(k) = [cos ωk, sin ωk] of steps ``k`` ``(...)`` → ``(..., 2)``."""
    k = torch.as_tensor(k, dtype=DTYPE)
    return clock(omega * k)


def rotate(c: torch.Tensor, omega: Omega) -> torch.Tensor:
    """c(k+1) = R(ω) c(k): the clock ``(..., 2)`` one step on (exact up to rounding)."""
    omega = torch.as_tensor(omega, dtype=c.dtype)
    cw, sw = torch.cos(omega), torch.sin(omega)
    return torch.stack((cw * c[..., 0] - sw * c[..., 1], sw * c[..., 0] + cw * c[..., 1]), dim=-1)


def harmonics(c: torch.Tensor, h: int) -> torch.Tensor:
    """φ(θ) = [1, cos θ, sin θ, …, cos hθ, sin hθ] ``(..., 2h+1)`` from the clock ``(..., 2)``.

    cos jθ + i sin jθ = (cos θ + i sin θ)ʲ, by the recursion of the complex power (no angle is formed,
    so the features are smooth in the clock's entries)."""
    one = torch.ones_like(c[..., :1])
    out, cj = [one], c
    for j in range(h):
        out.append(cj)
        if j + 1 < h:
            cj = torch.stack(
                (
                    cj[..., 0] * c[..., 0] - cj[..., 1] * c[..., 1],
                    cj[..., 0] * c[..., 1] + cj[..., 1] * c[..., 0],
                ),
                dim=-1,
            )
    return torch.cat(out, dim=-1)


def clocked(window: torch.Tensor, omega: Omega, k: torch.Tensor | int) -> torch.Tensor:
    """A window ``(..., L, n)`` of states x(k), …, x(k−L+1) at step(s) ``k`` (``(...)`` or an int) with
    the clock of each entry's own step appended: ``(..., L, n + 2)``. ``omega``: a float, or one per
    window (broadcastable to ``(...)``)."""
    L = window.shape[-2]
    k = torch.as_tensor(k, dtype=DTYPE)
    steps = k.unsqueeze(-1) - torch.arange(L, dtype=DTYPE)  # (..., L)
    omega = torch.as_tensor(omega, dtype=DTYPE).unsqueeze(-1)
    c = at_steps(omega, steps).expand(*window.shape[:-1], CLOCK)
    return torch.cat((window, c), dim=-1)


def draw_phases(generator: torch.Generator, shape: tuple[int, ...]) -> torch.Tensor:
    """Phases θ ``shape`` uniform in [0, 2π): where the training windows' clocks stand.

    The phase is drawn, not boxed: a box over [cos θ, sin θ] would give clocks off the unit circle
    and constant over the window, which no closed loop ever has."""
    return 2 * math.pi * torch.rand(*shape, generator=generator, dtype=DTYPE)


def window_clocks(theta: torch.Tensor, L: int, omega: Omega) -> torch.Tensor:
    """The clocks ``(..., L, 2)`` of windows whose newest entry is at phase θ ``(...)``: entry j at
    θ − jω (``omega`` a float or broadcastable to ``(...)``)."""
    omega = torch.as_tensor(omega, dtype=DTYPE).unsqueeze(-1)
    return clock(theta.unsqueeze(-1) - omega * torch.arange(L, dtype=DTYPE))


OMEGA_FITS: Family = Family("algo.phase")
"""How the identification learns ω from samples at known steps k (``algo.omega=null``): a member has
``estimate(k, X, x_next) -> (ω, record)`` and ``check(records)`` (refuse samples that show no period);
the phase-aware variant registers ``periodogram`` (:mod:`dhp_torch.variants.phase`)."""

OMEGA_FIT = "periodogram"
"""The member of :data:`OMEGA_FITS` the identification uses."""
