"""Planning under uncertainty: ``algo.uncertainty=none|expected|worst_case|ensemble``.

The plant says how its uncertainty enters (:meth:`~dhp_torch.plants.Plant.uncertainty_structure`):
x(k+1) = nominal + H F(k) g(x(k), x(k−τ), u(k)) with F(k)ᵀF(k) ≤ I; for eq. (1)
g = E1 x(k) + Ed x(k−τ) + E2 u(k). Inside the targets (26)/(12) and (28) the next state becomes

    x̂(k+1; F) = model(x(k), x(k−τ), u(k)) + H F g(x(k), x(k−τ), u(k)),

the model network standing for the mean plant and F for what the data cannot pin down:

- ``none`` (the paper): F = 0, certainty equivalence.
- ``expected``: the targets are averaged over F, E_F[…], with ``draws`` = M values of F per training
  state (a weighted rule, see :class:`PlanningUncertainty`).
- ``worst_case``: F maximises the next value V̂_i(x̂(k+1; F)) (a zero-sum game: u minimises, F
  maximises), by conditional-gradient ascent (:meth:`PlanningUncertainty.worst`).
- ``ensemble``, the data-driven alternative for a plant whose H, E are unknown: the next states are
  the sigma points of a probabilistic model ensemble identified on the same transitions
  (:mod:`dhp_torch.models.ensemble`), the targets their weighted mean, as for ``expected``.

Shapes: states ``(members, batch, ·)``; F ``(..., M, p, p)`` broadcast to ``(members, batch, M, p, p)``;
the M next states of a state are folded into the batch, ``(members, batch·M, ·)``, state-major.
"""

from __future__ import annotations

import numpy as np
import torch

from dhp_torch.config import ConfigError, integer, one_of, random_seed
from dhp_torch.core.constants import DTYPE
from dhp_torch.plants import Plant

MODES = ("none", "expected", "worst_case", "ensemble")
STRUCTURED = ("expected", "worst_case")
"""The modes that need the plant's declared structure (H, g)."""
DISTRIBUTIONS = ("scalar", "arcsine", "diagonal", "ball")
SCALAR = ("scalar", "arcsine")
"""The laws of F = f I: the same admissible set, |f| ≤ 1, and deterministic quadrature rules."""


class PlanningUncertainty:
    """The admissible F of a plant and how the targets use them.

    Parameters
    ----------
    plant
        Must declare its structure (H, g) unless ``mode`` is ``none``.
    mode
        ``none``, ``expected``, ``worst_case`` or ``ensemble`` (module docstring).
    draws
        M, the values of F per training state in ``expected``.
    distribution
        The admissible set and, for ``expected``, the law of F:

        - ``scalar``: F = f I_p with f uniform in [−1, 1] (the examples' form); E_F is the M-point
          Gauss–Legendre rule, deterministic and exact for targets polynomial of degree ≤ 2M − 1 in f.
        - ``arcsine``: F = f I_p with f = cos θ, θ uniform: the law of cos k or sin k over the steps k
          (density 1/(π√(1 − f²)), variance 1/2); E_F is the M-point Gauss–Chebyshev rule, nodes
          cos((2j − 1)π / 2M) with weights 1/M, exact to the same degree.
        - ``diagonal``: F = diag(f_1, …, f_p), independent f_j uniform in [−1, 1] (a full matrix with
          independent entries would leave FᵀF ≤ I); M Monte Carlo draws in antithetic pairs (F, −F).
        - ``ball``: F in the unit spectral-norm ball, F = U diag(s) Vᵀ with Haar-random U, V and
          singular values s_j independent uniform in [0, 1]; M Monte Carlo draws in antithetic pairs.
    adversary_steps
        Conditional-gradient steps of the adversary in ``worst_case``.
    seed
        ``algo.draw_seed``: seed of the Monte Carlo draws (``diagonal``, ``ball``), fresh at every target.
    models
        ``algo.models``: K, the members of the model ensemble of ``ensemble`` (for each seed member).
    """

    def __init__(
        self,
        plant: Plant,
        mode: str = "none",
        draws: int = 8,
        distribution: str = "scalar",
        adversary_steps: int = 3,
        seed: int = 0,
        models: int = 5,
    ) -> None:
        self.mode = one_of(mode, "algo.uncertainty", MODES)
        self.K = integer(models, "algo.models", minimum=1)
        self.M = integer(draws, "algo.draws", minimum=1)
        self.distribution = one_of(distribution, "algo.distribution", DISTRIBUTIONS)
        self.adversary_steps = integer(adversary_steps, "algo.adversary_steps", minimum=1)
        self.seed = random_seed(seed, "algo.draw_seed")
        self.structure = plant.uncertainty_structure()
        if self.mode in STRUCTURED and self.structure is None:
            raise ConfigError(
                "algo.uncertainty",
                f"{self.mode!r} needs the plant's uncertainty structure, but plant {plant.name!r} declares "
                "none (eq. (1): give plant.H, E1, E2, Ed); use algo.uncertainty=ensemble (learnt from data) "
                "or none",
            )
        self.generator = torch.Generator().manual_seed(self.seed)
        if self.structure is not None:
            self.H = self.structure.H
            self.p = self.structure.p
        if self.mode == "expected" and self.distribution in SCALAR:
            if self.distribution == "scalar":
                nodes, weights = np.polynomial.legendre.leggauss(self.M)
            else:
                nodes, weights = np.polynomial.chebyshev.chebgauss(self.M)
                weights = 2 * weights / np.pi  # Σ = π → 2, as Gauss–Legendre's
            eye = torch.eye(self.p, dtype=DTYPE)
            self._nodes = torch.as_tensor(nodes, dtype=DTYPE)[:, None, None] * eye  # (M, p, p)
            self._weights = torch.as_tensor(weights / 2, dtype=DTYPE)  # Σ = 1

    @property
    def active(self) -> bool:
        return self.mode != "none"

    def delta(self, F: torch.Tensor, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """H F g(x, x_del, u): ``(..., M, p, p)`` with states ``(E, B, ·)`` → ``(E, B, M, n)``."""
        g = self.structure.term(x, x_del, u)  # (E, B, p)
        return (F @ g[..., None, :, None]).squeeze(-1) @ self.H.T

    def sample(self, E: int, B: int) -> tuple[torch.Tensor, torch.Tensor]:
        """F ``(M, p, p)`` or ``(E, B, M, p, p)`` and its weights ``(M,)`` (sum 1) for E_F."""
        if self.distribution in SCALAR:
            return self._nodes, self._weights
        half = (self.M + 1) // 2
        shape = (E, B, half, self.p)
        gen = self.generator
        if self.distribution == "diagonal":
            F = torch.diag_embed(2 * torch.rand(shape, generator=gen, dtype=DTYPE) - 1)
        else:
            U = _haar((E, B, half, self.p, self.p), gen)
            V = _haar((E, B, half, self.p, self.p), gen)
            s = torch.rand(shape, generator=gen, dtype=DTYPE)
            F = U @ torch.diag_embed(s) @ V.transpose(-1, -2)
        F = torch.cat((F, -F), dim=2)[:, :, : self.M]
        return F, torch.full((self.M,), 1.0 / self.M, dtype=DTYPE)

    def maximiser(self, a: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """argmax over admissible F of aᵀ F g = ⟨a gᵀ, F⟩ (linear maximisation), ``(E, B, 1, p, p)``.

        ``scalar``, ``arcsine``: sign(aᵀg) I; ``diagonal``: diag(sign(a_j g_j)); ``ball``: a gᵀ / (‖a‖ ‖g‖),
        the maximiser of a linear function over the spectral-norm ball (its dual norm is the nuclear norm).
        """
        if self.distribution in SCALAR:
            F = torch.sign((a * g).sum(-1))[..., None, None] * torch.eye(self.p, dtype=a.dtype)
        elif self.distribution == "diagonal":
            F = torch.diag_embed(torch.sign(a * g))
        else:
            na, ng = a.norm(dim=-1, keepdim=True), g.norm(dim=-1, keepdim=True)
            an = torch.where(na > 0, a / na.clamp_min(1e-300), 0.0)
            gn = torch.where(ng > 0, g / ng.clamp_min(1e-300), 0.0)
            F = an[..., :, None] * gn[..., None, :]
        return F.unsqueeze(-3)

    def worst(self, next_costate, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, x_nominal):
        """F maximising V̂_i(x̂(k+1; F)) at every state, ``(E, B, 1, p, p)``, by conditional-gradient ascent.

        DHP gives only λ̂_i = ∂V̂_i/∂x(k+1). From F = 0, each step maximises the linearisation
        V̂_i(x̂(k+1; F_t)) + λ̂_i(x̂(k+1; F_t))ᵀ H (F − F_t) g over the admissible set, F_{t+1} = the
        oracle's answer for a = Hᵀλ̂_i(x̂(k+1; F_t)) (:meth:`maximiser`). For a convex V̂_i every step
        ascends (V̂ lies above its tangent), and the answer is an extreme point of the set, where a
        convex function attains its maximum; for a quadratic V̂ and scalar F the first step is exact.
        ``next_costate(x_next)`` returns ∂V̂_i/∂x(k+1) ``(E, B, n)``; ``x_nominal`` is the model's x̂(k+1).
        """
        with torch.no_grad():
            g = self.structure.term(x, x_del, u)
            F = torch.zeros(*x.shape[:-1], 1, self.p, self.p, dtype=x.dtype)
            for _ in range(self.adversary_steps):
                x_next = x_nominal + self.delta(F, x, x_del, u).squeeze(-2)
                a = next_costate(x_next) @ self.H
                F = self.maximiser(a, g)
        return F


def average(values: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Σ_j w_j values[:, b·M + j] : ``(E, B·M, …)`` and ``(M,)`` → ``(E, B, …)``."""
    E, BM, M = values.shape[0], values.shape[1], weights.numel()
    values = values.reshape(E, BM // M, M, *values.shape[2:])
    return (values * weights.view(M, *([1] * (values.ndim - 3)))).sum(2)


def _haar(shape: tuple[int, ...], gen: torch.Generator) -> torch.Tensor:
    """Haar-distributed orthogonal matrices: QR of a Gaussian matrix with the signs of diag(R) fixed."""
    Q, R = torch.linalg.qr(torch.randn(shape, generator=gen, dtype=DTYPE))
    return Q * torch.sign(torch.diagonal(R, dim1=-2, dim2=-1)).unsqueeze(-2)
