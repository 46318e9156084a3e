"""A probabilistic model ensemble: the data-driven alternative to a known H, E (``uncertainty=ensemble``).

When a plant's uncertainty structure is unknown, the spread of x(k+1) is learnt from the transitions
the model network is identified on (Section 4.1). Beside the paper's model network (the *nominal*,
which generates the training states by its rollouts), K members are identified on bootstrap
resamples of the same training share (samples drawn with replacement, counted as multiplicity
weights of the least-squares fit). Member k has

- a mean head μ_k(z), z = [x(k), x(k−τ(k)), u(k)], a network like the model network: the members'
  disagreement is the epistemic spread, what the finite sample leaves open;
- a covariance head Σ_k(z) ≈ E[r rᵀ | z] of its residuals r = x(k+1) − μ_k(z), fitted by least
  squares to the n(n+1)/2 entries of r rᵀ: the aleatoric spread, what F(k), which the model cannot
  see, does to x(k+1).

x(k+1) given z is the mixture (1/K) Σ_k N(μ_k(z), Σ_k(z)) (a probabilistic ensemble). Inside the
targets each member contributes the 2n sigma points x_{k,±i} = μ_k ± √n L_k e_i, L_k L_kᵀ = Σ_k
(Cholesky), each of weight 1/(2nK). They have each Gaussian's mean and covariance, so that for a
quadratic V̂ (a linear λ̂) the average is the exact mixture expectation, the action target's
E[(∂x(k+1)/∂u)ᵀ λ̂(x(k+1))] included: with x(k+1) = μ + L ε, ∂x(k+1)/∂u = ∂μ/∂u + (∂L/∂u) ε, and
the sigma points give μ_uᵀ λ̂(μ) + 2 tr(L_uᵀ P L) for λ̂ = 2P x, as E over ε ~ N(0, I) does.

A fitted Σ_k can be slightly indefinite where the true one is singular (no noise at z = 0, or a
rank-one H F g): it is shifted by its negative part, Σ_k + (max(0, −λ_min) + δ) I, δ = 10⁻⁹ of the
member's residual scale, before the factorisation (a batched, elementwise Cholesky, :func:`cholesky`;
λ_min only where Σ_k + δI is not positive definite).

Shapes: the ensemble has the nominal's ``members`` E (seed ensemble) and K models for each; the
heads hold E·K weight sets, member-major (rows j·K … j·K + K − 1 belong to seed member j).
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn

from dhp_torch.core.constants import DTYPE
from dhp_torch.models.lm import fit_least_squares
from dhp_torch.models.networks import ModelNet, TanhNet

FLOOR = 1e-9
"""δ of the positive-definite shift, relative to the member's residual scale (module docstring)."""


class ModelEnsemble(nn.Module):
    """The nominal model network and K probabilistic members (mean and covariance heads) per seed member.

    Called like a :class:`~dhp_torch.models.networks.ModelNet`, it is the nominal x̂(k+1) (rollouts, the
    successor check, V_i(x0) on the model); :meth:`draws` gives the next states of the targets.

    Parameters
    ----------
    nominal
        The paper's model network, ``members`` E.
    means
        The K mean heads of every member, a :class:`ModelNet` with E·K members.
    covariance
        The covariance heads, E·K members mapping z to the n(n+1)/2 packed lower-triangle entries.
    offset, scale
        ``(E·K, 1, n(n+1)/2)`` and ``(E·K, 1, 1)``: Σ_k(z) = scale · (head(z) + offset), the free output
        constant of the covariance fit (noise at z = 0 is allowed) and the residual scale it was
        fitted in.
    """

    def __init__(
        self,
        nominal: ModelNet,
        means: ModelNet,
        covariance: TanhNet,
        offset: torch.Tensor | None = None,
        scale: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        E, n = nominal.members, nominal.n
        if means.members % E or covariance.members != means.members:
            raise ValueError("the heads must hold K weight sets for every member of the nominal model")
        self.nominal, self.means, self.covariance = nominal, means, covariance
        self.K = means.members // E
        o = n * (n + 1) // 2
        self.register_buffer(
            "offset", torch.zeros(E * self.K, 1, o, dtype=DTYPE) if offset is None else offset
        )
        self.register_buffer("scale", torch.ones(E * self.K, 1, 1, dtype=DTYPE) if scale is None else scale)
        rows, cols = torch.tril_indices(n, n)
        self._rows, self._cols = rows, cols

    @classmethod
    def around(cls, nominal: ModelNet, K: int, hidden: int | None = None) -> ModelEnsemble:
        """An ensemble of K members per member of ``nominal``, heads of its size (weights set when
        identified, :func:`dhp_torch.models.identification.identify_model`)."""
        n, m, E = nominal.n, nominal.m, nominal.members
        hidden = nominal.hidden if hidden is None else hidden
        means = ModelNet(n, m, hidden, nominal.bias, nominal.init, members=E * K)
        covariance = TanhNet(2 * n + m, hidden, n * (n + 1) // 2, True, nominal.init, members=E * K)
        return cls(copy.deepcopy(nominal), means, covariance)

    # ------------------------------------------------------------------ what a ModelNet offers
    @property
    def members(self) -> int:
        return self.nominal.members

    @property
    def n(self) -> int:
        return self.nominal.n

    @property
    def m(self) -> int:
        return self.nominal.m

    @property
    def columns(self):
        """The nominal model's member of :data:`~dhp_torch.dynamics.state.COLUMNS`."""
        return self.nominal.columns

    def forward(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The nominal model's x̂(k+1)."""
        return self.nominal(x, x_del, u)

    def spec(self) -> dict:
        return {
            "kind": "ensemble",
            "nominal": self.nominal.spec(),
            "means": self.means.spec(),
            "covariance": self.covariance.spec(),
        }

    @classmethod
    def from_spec(cls, spec: dict) -> ModelEnsemble:
        """The structure a :meth:`spec` describes, weights to be loaded."""
        nominal, means = (ModelNet.from_spec(spec[key]) for key in ("nominal", "means"))
        c = spec["covariance"]
        covariance = TanhNet(c["in_dim"], c["hidden"], c["out_dim"], c["bias"], members=c["members"])
        return cls(nominal, means, covariance)

    def _rows_of(self, index: torch.Tensor) -> torch.Tensor:
        return (index[:, None] * self.K + torch.arange(self.K)).flatten()

    def select(self, index: torch.Tensor | list[int]) -> ModelEnsemble:
        """Members ``index`` (of the seed ensemble) with their K models each, a copy."""
        index = torch.as_tensor(index, dtype=torch.long)
        rows = self._rows_of(index)
        return ModelEnsemble(
            self.nominal.select(index),
            self.means.select(rows),
            self.covariance.select(rows),
            self.offset[rows].clone(),
            self.scale[rows].clone(),
        )

    def member(self, j: int) -> ModelEnsemble:
        return self.select([j])

    @classmethod
    def stack(cls, ensembles: list[ModelEnsemble]) -> ModelEnsemble:
        """One ensemble whose member j is ``ensembles[j]`` (each of one seed member), a copy."""
        return cls(
            TanhNet.stack([e.nominal for e in ensembles]),
            TanhNet.stack([e.means for e in ensembles]),
            TanhNet.stack([e.covariance for e in ensembles]),
            torch.cat([e.offset for e in ensembles]),
            torch.cat([e.scale for e in ensembles]),
        )

    # ------------------------------------------------------------------ the predictive law
    def head_inputs(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """z = [x, x_del, u] of ``(E, B, ·)`` states repeated for the K models, ``(E·K, B, 2n + m)``."""
        Z = torch.cat((x, x_del, u), dim=-1)
        E, K = self.members, self.K
        return Z.unsqueeze(1).expand(E, K, *Z.shape[1:]).reshape(E * K, *Z.shape[1:])

    def mean(self, Z: torch.Tensor) -> torch.Tensor:
        """μ_k(z) ``(E·K, B, n)``."""
        return TanhNet.forward(self.means, Z)

    def packed_covariance(self, Z: torch.Tensor) -> torch.Tensor:
        """Σ_k(z)'s packed lower triangle as fitted, ``(E·K, B, n(n+1)/2)``."""
        return self.scale * (TanhNet.forward(self.covariance, Z) + self.offset)

    def covariance_matrix(self, Z: torch.Tensor) -> torch.Tensor:
        """Σ_k(z) as fitted ``(E·K, B, n, n)`` (symmetric, possibly slightly indefinite)."""
        packed = self.packed_covariance(Z)
        n = self.n
        S = packed.new_zeros(*packed.shape[:-1], n, n)
        S[..., self._rows, self._cols] = packed
        S[..., self._cols, self._rows] = packed
        return S

    def factor(self, Z: torch.Tensor) -> torch.Tensor:
        """L_k(z) with L Lᵀ = Σ_k(z) shifted to positive definite (module docstring), ``(E·K, B, n, n)``."""
        S = self.covariance_matrix(Z)
        eye = torch.eye(self.n, dtype=S.dtype)
        floor = (FLOOR * self.scale[..., 0]).expand(S.shape[:-2])
        shifted = S + floor[..., None, None] * eye
        L, ok = cholesky(shifted)
        if not bool(ok.all()):  # λ_min + δ ≤ 0: only there the (costly) eigenvalue is needed
            bad = ~ok
            lowest = lowest_eigenvalue(S[bad])
            fixed = S[bad] + (torch.relu(-lowest) + floor[bad])[..., None, None] * eye
            L, _ = cholesky(shifted.index_put((bad,), fixed))
        return L

    def draws(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The K·2n sigma points of x(k+1) for each state, ``(E, B, K·2n, n)`` (model-major), differentiable
        in x, x_del and u; each has the weight 1/(2nK) (:meth:`weights`)."""
        Z = self.head_inputs(x, x_del, u)
        mu, L = self.mean(Z), self.factor(Z)
        n, E, K, B = self.n, self.members, self.K, Z.shape[1]
        spread = math.sqrt(n) * L.transpose(-1, -2)  # row i: √n L e_i
        points = mu.unsqueeze(-2) + torch.cat((spread, -spread), dim=-2)  # (E·K, B, 2n, n)
        return points.reshape(E, K, B, 2 * n, n).transpose(1, 2).reshape(E, B, K * 2 * n, n)

    def weights(self) -> torch.Tensor:
        """The weights of :meth:`draws`, ``(K·2n,)``, summing to 1."""
        count = self.K * 2 * self.n
        return torch.full((count,), 1.0 / count, dtype=DTYPE)


def cholesky(A: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(L, ok): the Cholesky factor of each symmetric ``(…, n, n)`` matrix, column by column in batched
    elementwise operations, and whether it was positive definite (``ok``; elsewhere L is not used).

    The same numbers as ``torch.linalg.cholesky``; for the many tiny matrices here (n ≤ a few, 10⁴-10⁵ of
    them) its per-matrix LAPACK calls and their backward cost about 15× this (measured for n = 2).
    """
    n = A.shape[-1]
    zero = A.new_zeros(A.shape[:-2])
    L = [[zero] * n for _ in range(n)]
    ok = torch.ones(A.shape[:-2], dtype=torch.bool)
    for j in range(n):
        d = A[..., j, j] - sum((L[j][k] ** 2 for k in range(j)), zero)
        ok &= d > 0
        L[j][j] = d.clamp_min(1e-300).sqrt()
        for i in range(j + 1, n):
            L[i][j] = (A[..., i, j] - sum((L[i][k] * L[j][k] for k in range(j)), zero)) / L[j][j]
    return torch.stack([torch.stack(row, -1) for row in L], -2), ok


def lowest_eigenvalue(S: torch.Tensor) -> torch.Tensor:
    """λ_min of symmetric ``(…, n, n)`` matrices: closed form for n ≤ 2 (the plants here), else
    ``torch.linalg.eigvalsh``, whose batched calls on tiny matrices, and their backward, are slow."""
    n = S.shape[-1]
    if n == 1:
        return S[..., 0, 0]
    if n == 2:
        a, b, d = S[..., 0, 0], S[..., 1, 0], S[..., 1, 1]
        return (a + d) / 2 - torch.sqrt((((a - d) / 2) ** 2 + b**2).clamp_min(1e-300))  # finite gradient at 0
    return torch.linalg.eigvalsh(S)[..., 0]


def bootstrap_generator(generator: torch.Generator) -> torch.Generator:
    """The generator of a member's bootstrap draws and head initial weights, derived from its run's
    generator without drawing from it (the nominal fit and the training states stay those of
    ``algo.uncertainty=none`` for the same seed)."""
    return torch.Generator().manual_seed((generator.initial_seed() * 0x9E3779B97F4A7C15 + 0xE5) % 2**63)


def fit_members(
    ensemble: ModelEnsemble,
    data: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor],
    generators: list[torch.Generator],
    iterations: int,
    rows: int | None = None,
    on_iteration=None,
) -> list[dict]:
    """Identify the K members of every seed member on bootstrap resamples of its training share.

    ``data`` = (X_tr, T_tr, X_val, T_val), ``(E, N, ·)``, the nominal's samples and split. Member k of
    seed member j draws N indices with replacement from ``bootstrap_generator(generators[j])`` (their
    counts are its weights) and its initial head weights from the same generator; the mean head is fit
    first, then the covariance head on that member's residuals, each by Levenberg–Marquardt keeping
    the weights with the lowest validation loss. Returns one summary per seed member: the models'
    validation MSE, the covariance heads' relative error on the noisy r rᵀ of the validation share,
    their mean tr Σ_k / n there (aleatoric) and the variance of μ_k across the models (epistemic).
    """
    X_tr, T_tr, X_val, T_val = data
    E, K, N = ensemble.members, ensemble.K, X_tr.shape[1]
    counts, inits = [], {name: [] for name, _ in _heads(ensemble)}
    for g in generators:
        gen = bootstrap_generator(g)
        for _ in range(K):
            counts.append(torch.bincount(torch.randint(0, N, (N,), generator=gen), minlength=N).to(DTYPE))
            for name, p in _heads(ensemble):
                shape = p.shape[1:]
                inits[name].append(
                    (2 * torch.rand(shape, generator=gen, dtype=DTYPE) - 1) * _init(ensemble, name)
                )
    with torch.no_grad():
        for name, p in _heads(ensemble):
            p.copy_(torch.stack(inits[name]))
    weight = torch.stack(counts)  # (E·K, N)
    per_model = lambda t: t.repeat_interleave(K, dim=0)  # noqa: E731  (E, …) → (E·K, …)
    X_tr, T_tr, X_val, T_val = (per_model(t) for t in (X_tr, T_tr, X_val, T_val))
    means, covariance = ensemble.means, ensemble.covariance
    mean_fit = fit_least_squares(
        means,
        X_tr,
        T_tr,
        weight,
        max_iter=iterations,
        val=(X_val, T_val),
        rows=rows,
        on_iteration=on_iteration,
    )
    with torch.no_grad():
        r_tr, r_val = T_tr - TanhNet.forward(means, X_tr), T_val - TanhNet.forward(means, X_val)
        S_tr, S_val = (_outer(r, ensemble) for r in (r_tr, r_val))
        scale = ((r_tr**2).sum(-1) * weight).sum(-1) / weight.sum(-1)  # E‖r‖² per model
        scale = torch.where(scale > 0, scale, torch.ones_like(scale))[:, None, None]
    cov_fit = fit_least_squares(
        covariance,
        X_tr,
        S_tr / scale,
        weight,
        max_iter=iterations,
        offset=True,
        val=(X_val, S_val / scale),
        rows=rows,
        on_iteration=on_iteration,
    )
    with torch.no_grad():
        ensemble.offset.copy_(cov_fit.offset)
        ensemble.scale.copy_(scale)
        ensemble.requires_grad_(False)
        fitted = ensemble.packed_covariance(X_val)
        cov_rel = (
            ((fitted - S_val) ** 2).mean((-1, -2)) / (S_val**2).mean((-1, -2)).clamp_min(1e-300)
        ).sqrt()
        n = ensemble.n
        rows, cols = ensemble._rows, ensemble._cols
        aleatoric = fitted[..., rows == cols].sum(-1).mean(-1) / n  # tr Σ_k / n on validation
        mu = (T_val - r_val).unflatten(0, (E, K))  # μ_k on validation, (E, K, N_val, n)
        epistemic = mu.var(1, unbiased=False).mean((-1, -2)) if K > 1 else torch.zeros(E, dtype=DTYPE)
    out = []
    for j in range(E):
        rows_j = slice(j * K, (j + 1) * K)
        out.append(
            {
                "models": K,
                "mean_val_mse": [float(v) for v in mean_fit.val_loss[rows_j]],
                "covariance_val_rel_rmse": [float(v) for v in cov_rel[rows_j]],
                "aleatoric_variance": [float(v) for v in aleatoric[rows_j]],
                "epistemic_variance": float(epistemic[j]),
            }
        )
    return out


def _heads(ensemble: ModelEnsemble):
    for prefix, net in (("means", ensemble.means), ("covariance", ensemble.covariance)):
        for name, p in net.named_parameters():
            yield f"{prefix}.{name}", p


def _init(ensemble: ModelEnsemble, name: str) -> float:
    return (ensemble.means if name.startswith("means") else ensemble.covariance).init


def _outer(r: torch.Tensor, ensemble: ModelEnsemble) -> torch.Tensor:
    """The packed lower triangle of r rᵀ, ``(…, n)`` → ``(…, n(n+1)/2)``."""
    return r[..., ensemble._rows] * r[..., ensemble._cols]
