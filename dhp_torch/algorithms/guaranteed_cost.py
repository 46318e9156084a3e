r"""Guaranteed-cost state feedback u = K x(k) by an LMI, the Table 2 comparator of [8].

The text of [8] is not available; this project uses a standard delay-independent design for the
linear part of eq. (1) with norm-bounded uncertainty (f is ignored). For a constant delay d and
ξ(k) = [x(k); x(k−d)] the closed loop is

    x(k+1) = (M + H F(k) N) ξ(k),   M = [A + BK, Ad],   N = [E1 + E2 K, Ed],   |F(k)| ≤ 1.

Derivation
----------
Lyapunov-Krasovskii functional V(k) = x(k)ᵀP x(k) + Σ_{i=k−d}^{k−1} x(i)ᵀS x(i), P, S ≻ 0.
Decrease condition, for every admissible F:

    ΔV + x(k)ᵀ(Q − γ²I)x(k) + u(k)ᵀR u(k) ≤ 0, i.e.
    D(F) = (M + HFN)ᵀ P (M + HFN) + diag(−P + S + Q − γ²I + KᵀRK, −S) ⪯ 0.          (D)

*The −γ² term of eq. (2) is included.* With W(k) = V(k) − γ² Σ_{i=k−d}^{k−1} x(i)ᵀx(i),
ΔW = ΔV − γ²x(k)ᵀx(k) + γ²x(k−d)ᵀx(k−d), so (D) reads ΔW + ℓ(k) ≤ 0 with ℓ(k) the stage cost
of eq. (2). Summing over k = 0 … N−1 gives J_N ≤ W(0) − W(N) ≤ W(0) for *every* horizon N,
because W(N) ≥ 0 once S ⪰ γ²I (imposed below). Since Q − γ²I ≻ 0, (D) also gives
ΔV ≤ −x(k)ᵀ(Q − γ²I)x(k), so x(k) → 0. The guaranteed bound is

    J ≤ W(0) = x0ᵀP x0 + Σ_{i=−d}^{−1} φ(i)ᵀ(S − γ²I) φ(i).

LMI: a Schur complement on P (the block −P⁻¹) and on S, Q − γ²I = L_QᵀL_Q, R = L_RᵀL_R in the
first block, then the congruence diag(X, Z, I, …) with X = P⁻¹, Z = S⁻¹, Y = KX, turns (D)
into Θ0 + ΓFΛ + (ΓFΛ)ᵀ ⪯ 0 with Γ = [0; 0; H; 0; 0; 0], Λ = [E1X + E2Y, EdZ, 0, 0, 0, 0] and

    Θ0 = ⎡ −X   0    (AX+BY)ᵀ   X    X L_Qᵀ   YᵀL_Rᵀ ⎤
         ⎢  ·  −Z    (Ad Z)ᵀ    0    0        0      ⎥
         ⎢  ·   ·    −X         0    0        0      ⎥
         ⎢  ·   ·     ·        −Z    0        0      ⎥
         ⎢  ·   ·     ·         ·   −I        0      ⎥
         ⎣  ·   ·     ·         ·    ·       −I      ⎦.

Petersen's lemma: this holds for every p×p FᵀF ⪯ I, so for the scalar F(k) I_p, if for a scalar
ε > 0, Θ0 + εΓΓᵀ + ε⁻¹ΛᵀΛ ⪯ 0 (for p = 1 that is exactly |F| ≤ 1; for p > 1 it is conservative);
one more Schur complement gives the LMI in (X, Z, Y, ε):

    ⎡ Θ0 + εΓΓᵀ   Λᵀ  ⎤
    ⎣ Λ          −εI  ⎦ ⪯ 0,     X ≻ 0,  Z ≻ 0,  Z ⪯ γ⁻²I (S ⪰ γ²I),  ε > 0.               (LMI)

It does not depend on d; the bound does, through the history. The SDP minimises

    α + tr(M_φ) − γ² Σ_{i=−d}^{−1} φ(i)ᵀφ(i)  s.t.  (LMI),  [[α, x0ᵀ], [x0, X]] ⪰ 0,
    [[M_φ, L_φᵀ], [L_φ, Z]] ⪰ 0,

where L_φ L_φᵀ = Σ_{i=−d}^{−1} φ(i)φ(i)ᵀ, so tr(M_φ) ≥ Σ φ(i)ᵀZ⁻¹φ(i) (L_φ = √d x0 for φ ≡ x0).
Without uncertainty (H = 0 or E1, E2, Ed = 0) the Γ, Λ blocks are dropped.

Post-check: vᵀD(F)v = ‖P^{1/2}(M + HFN)v‖² + const is convex in the scalar F, so λ_max(D(F)) is
convex and its maximum over [−1, 1] is at F = ±1; (D) is verified there in numpy with
P = X⁻¹, S = Z⁻¹, K = YX⁻¹ before the gain is accepted.

Failures: the cost rows make the feasible set shrink towards X, Z → 0, so an infeasible (LMI) is
only weakly infeasible and the solver tends to stall rather than certify it. Whenever the solve
or the post-check fails, a phase-1 SDP without the cost rows (homogeneous, normalised by
tr X + tr Z = 1) decides: margin t* ≥ 0 means infeasible, t* < 0 means feasible but badly
conditioned. Example 1 is infeasible: at F = −1 its B + ΔB is 0 and (A, Ad) at F = −1 admit no
such functional.

Scope: the bound covers the linear part (f = 0) under a *constant* delay d. For a time-varying
τ(k) the functional above is not the right one and this derivation claims no bound; the bound
reported is the one for constant τ = d.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, NamedTuple, NoReturn

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.config import ConfigError, integer, number, one_of
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.plants import Plant

if TYPE_CHECKING:  # cvxpy (0.6 s to import) is imported where an LMI is solved, not at the apps' start
    import cvxpy as cp

SOLVERS = ("CLARABEL", "SCS")
"""SDP solvers tried through cvxpy; CLARABEL falls back to SCS when it is not installed."""
SOLVER_OPTIONS = {"CLARABEL": {}, "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200_000}}
COND_MAX = 1e8
"""A solution with cond(X) or cond(Z) above this is rejected as badly conditioned."""
CHECK_RTOL = 1e-6
"""Post-check tolerance on λ_max(D(±1)), relative to max(1, ‖P‖, ‖S‖): the solver's accuracy."""
MARGIN_TOL = 1e-7
"""Phase 1 calls the LMI infeasible when its best margin t* is above −MARGIN_TOL."""
EQ1_FIELDS = ("A", "Ad", "B", "H", "E1", "E2", "Ed")


class Eq1(NamedTuple):
    """The numpy data of the design: eq. (1)'s linear part and the weights, Q_eff = Q − γ²I."""

    A: np.ndarray
    Ad: np.ndarray
    B: np.ndarray
    H: np.ndarray
    E1: np.ndarray
    E2: np.ndarray
    Ed: np.ndarray
    Q_eff: np.ndarray
    R: np.ndarray

    @property
    def uncertain(self) -> bool:
        """False when H F (E1, E2, Ed) vanishes: then the Petersen blocks are dropped."""
        return bool(np.any(self.H) and (np.any(self.E1) or np.any(self.E2) or np.any(self.Ed)))


class GuaranteedCost(Controller):
    """u(k) = K x(k) with the guaranteed bound J ≤ W(0) of the module docstring, by cvxpy.

    Parameters
    ----------
    plant
        A plant of eq. (1) (``DelayedLinearPlant``); only A, Ad, B, H, E1, E2, Ed, Q, R, γ² and
        the initial history φ are used, f is ignored.
    delay
        The evaluation delay; used only to default ``tau``.
    tau
        d of the bound (the LMI itself is delay-independent). Default: the delay's bound b, i.e.
        τ for a ``ConstantDelay`` and b for Rand[a, b] (for which the bound is not guaranteed).
    solver
        ``CLARABEL`` (default; SCS if Clarabel is not installed) or ``SCS``.
    eps_pd
        Lower bound on the eigenvalues of X, Z and on ε (strictness of ≻ 0).

    Attributes
    ----------
    K : (m, n) torch tensor
        The gain of u = K x.
    bound : float
        x0ᵀP x0 + Σ_{i=−d}^{−1} φ(i)ᵀ(S − γ²I)φ(i), the guaranteed J for the plant's φ.
    P, S : (n, n) numpy arrays
        X⁻¹ and Z⁻¹, the weights of the functional V.
    epsilon : float or None
        Petersen's ε (None without uncertainty).

    Raises
    ------
    ConfigError
        For a plant without eq. (1)'s structure, an infeasible LMI, or a solution that is badly
        conditioned or fails the post-check; never a silently wrong gain.
    """

    name = "guaranteed_cost"

    def __init__(
        self,
        plant: Plant,
        delay: DelaySchedule | None = None,
        tau: int | None = None,
        solver: str = "CLARABEL",
        eps_pd: float = 1e-8,
    ) -> None:
        missing = [f for f in EQ1_FIELDS if not hasattr(plant, f)]
        if missing:
            raise ConfigError(
                "controller",
                f"guaranteed_cost needs a plant of eq. (1) with H, E1, E2, Ed (DelayedLinearPlant); "
                f"{type(plant).__name__} lacks {', '.join(missing)}",
            )
        if tau is None:
            if delay is None:
                raise ConfigError("controller.tau", "set controller.tau or pass an evaluation delay")
            tau = delay.bound
        self.tau = integer(tau, "controller.tau", minimum=0)
        self.solver = _pick_solver(one_of(str(solver).upper(), "controller.solver", SOLVERS))
        self.eps_pd = number(eps_pd, "controller.eps_pd", minimum=0.0, strict=True)
        self.gamma2 = plant.gamma2
        n = plant.n
        Q_eff = plant.Q.numpy() - self.gamma2 * np.eye(n)  # ≻ 0: the plant checks γ² < λ_min(Q)
        self.eq1 = Eq1(*(getattr(plant, f).numpy() for f in EQ1_FIELDS), Q_eff, plant.R.numpy())
        hist = plant.initial_history(self.tau).numpy()  # φ(0) = x0, φ(−1), …, φ(−d)
        x0, phi = hist[0], hist[1:]

        X, Z, Y, self.epsilon, self.status = self._solve(x0, phi)
        for label, M in (("X", X), ("Z", Z)):
            if np.linalg.cond(M) > COND_MAX:
                self._fail(f"cond({label}) = {np.linalg.cond(M):.3g} > {COND_MAX:g}")
        self.P = _sym(np.linalg.inv(X))
        self.S = _sym(np.linalg.inv(Z))
        K = Y @ self.P  # K = Y X⁻¹
        self._check_decrease(K)
        self.K = torch.as_tensor(K, dtype=DTYPE)
        S_eff = self.S - self.gamma2 * np.eye(n)
        self.bound = float(x0 @ self.P @ x0 + np.einsum("si,ij,sj->", phi, S_eff, phi))

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        return window[:, 0] @ self.K.T

    def info(self) -> dict:
        return {
            "K": self.K.tolist(),
            "bound": self.bound,
            "tau": self.tau,
            "solver": self.solver,
            "status": self.status,
        }

    def _solve(self, x0: np.ndarray, phi: np.ndarray):
        """(X, Z, Y, ε, status) minimising the bound subject to (LMI); raises ConfigError."""
        import cvxpy as cp

        e, n, gamma2 = self.eq1, self.eq1.A.shape[0], self.gamma2
        X, Z, eps, Y, cons = self._variables(positive=self.eps_pd)
        cons.append(_theta(e, X, Z, Y, eps, with_cost=True) << 0)
        if gamma2 > 0:
            cons.append(Z << np.eye(n) / gamma2)  # S ⪰ γ²I: W(N) ≥ 0, the bound holds for every N
        alpha = cp.Variable((1, 1))
        cons.append(cp.bmat([[alpha, x0[None]], [x0[:, None], X]]) >> 0)  # α ≥ x0ᵀX⁻¹x0
        objective = alpha[0, 0] - gamma2 * float((phi * phi).sum())
        L_phi = _factor(phi.T @ phi)  # L_φ L_φᵀ = Σ φ(i)φ(i)ᵀ
        if L_phi.shape[1]:
            M_phi = cp.Variable((L_phi.shape[1],) * 2, symmetric=True)
            cons.append(cp.bmat([[M_phi, L_phi.T], [L_phi, Z]]) >> 0)  # tr M_φ ≥ Σ φᵀZ⁻¹φ
            objective = objective + cp.trace(M_phi)
        status = self._run(cp.Problem(cp.Minimize(objective), cons))
        if status != cp.OPTIMAL:
            self._fail(f"solver {self.solver} returned status {status}", status)
        eps_value = float(eps.value) if e.uncertain else None
        return _sym(X.value), _sym(Z.value), np.asarray(Y.value), eps_value, status

    def _variables(self, positive: float):
        import cvxpy as cp

        e = self.eq1
        n, m = e.B.shape
        X = cp.Variable((n, n), symmetric=True)
        Z = cp.Variable((n, n), symmetric=True)
        eps = cp.Variable() if e.uncertain else None
        cons = [X >> positive * np.eye(n), Z >> positive * np.eye(n)]
        if e.uncertain:
            cons.append(eps >= positive)
        return X, Z, eps, cp.Variable((m, n)), cons

    def _run(self, prob: cp.Problem) -> str:
        import cvxpy as cp

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "inaccurate": handled by status
                prob.solve(solver=self.solver, **SOLVER_OPTIONS[self.solver])
        except cp.SolverError:
            return "solver_error"
        return prob.status

    def _margin(self) -> tuple[float, str]:
        """Phase 1: t* = min λ_max of (LMI) without the cost rows, over tr X + tr Z = 1.

        The cost rows make the feasible set shrink towards X, Z → 0, where an infeasible LMI is
        only weakly infeasible and the solver stalls; without them the LMI is homogeneous, so
        t* < 0 exactly when a strictly feasible point exists, and a scaled-down copy of it then
        satisfies (LMI) with the cost rows too.
        """
        import cvxpy as cp

        X, Z, eps, Y, cons = self._variables(positive=0.0)
        theta = _theta(self.eq1, X, Z, Y, eps, with_cost=False)
        t = cp.Variable()
        cons += [theta << t * np.eye(theta.shape[0]), cp.trace(X) + cp.trace(Z) == 1]
        status = self._run(cp.Problem(cp.Minimize(t), cons))
        return (float(t.value) if status == cp.OPTIMAL else float("nan")), status

    def _fail(self, reason: str, status: str | None = None) -> NoReturn:
        """Raise the ConfigError that says whether the LMI is infeasible or badly conditioned."""
        import cvxpy as cp

        t, phase1 = self._margin()
        status = status or self.status
        if phase1 == cp.OPTIMAL and t > -MARGIN_TOL:
            raise ConfigError(
                "controller",
                f"guaranteed-cost LMI infeasible (status {status}; no strictly feasible point: "
                f"phase-1 margin t* = {t:.3g} > −{MARGIN_TOL:g}): no gain K guarantees the cost "
                f"for this A, Ad, B, H, E1, E2, Ed under |F(k)| ≤ 1",
            )
        detail = f"phase-1 margin t* = {t:.3g}" if phase1 == cp.OPTIMAL else f"phase 1 {phase1}"
        raise ConfigError(
            "controller",
            f"guaranteed-cost LMI solution is badly conditioned: {reason} ({detail}); try "
            f"another controller.solver or rescale the plant",
        )

    def _check_decrease(self, K: np.ndarray) -> None:
        """Verify P ≻ 0, S ⪰ γ²I and (D) at F = ±1, its worst case by convexity in F."""
        e, P, S = self.eq1, self.P, self.S
        n = e.A.shape[0]
        tol = CHECK_RTOL * max(1.0, np.linalg.norm(P, 2), np.linalg.norm(S, 2))
        lowest = min(np.linalg.eigvalsh(P).min(), np.linalg.eigvalsh(S - self.gamma2 * np.eye(n)).min())
        if np.linalg.eigvalsh(P).min() <= 0 or lowest < -tol:
            self._fail(f"P ≻ 0 and S ⪰ γ²I fail (λ_min = {lowest:.3g})")
        M = np.hstack((e.A + e.B @ K, e.Ad))
        N = np.hstack((e.E1 + e.E2 @ K, e.Ed))
        for F in (-1.0, 1.0):
            MF = M + F * e.H @ N
            D = MF.T @ P @ MF
            D[:n, :n] += -P + S + e.Q_eff + K.T @ e.R @ K
            D[n:, n:] -= S
            worst = float(np.linalg.eigvalsh(_sym(D)).max())
            if worst > tol:
                self._fail(
                    f"the decrease condition (D) fails at F = {F:+g} (λ_max = {worst:.3g} > {tol:.3g})"
                )


def _theta(e: Eq1, X, Z, Y, eps, with_cost: bool) -> cp.Expression:
    """The symmetric matrix of (LMI); ``with_cost=False`` drops the Q − γ²I and R rows (phase 1).

    Without those rows every block is linear in (X, Z, Y, ε): the matrix is homogeneous.
    """
    import cvxpy as cp

    n, m = e.B.shape
    p = e.H.shape[1]
    AXBY = e.A @ X + e.B @ Y
    # Each block row below the first three: (its first three blocks, its diagonal block).
    tail = [([X, _zeros(n, n), _zeros(n, n)], -Z)]
    if with_cost:
        L_Q = np.linalg.cholesky(e.Q_eff).T  # L_QᵀL_Q = Q − γ²I
        L_R = np.linalg.cholesky(e.R).T
        tail.append(([L_Q @ X, _zeros(n, n), _zeros(n, n)], -np.eye(n)))
        tail.append(([L_R @ Y, _zeros(m, n), _zeros(m, n)], -np.eye(m)))
    if e.uncertain:  # Petersen's lemma: Λ and −εI
        tail.append(([e.E1 @ X + e.E2 @ Y, e.Ed @ Z, _zeros(p, n)], -eps * np.eye(p)))
    head = [
        [-X, _zeros(n, n), AXBY.T],
        [_zeros(n, n), -Z, (e.Ad @ Z).T],
        [AXBY, e.Ad @ Z, (-X + eps * (e.H @ e.H.T)) if e.uncertain else -X],  # −X + εHHᵀ
    ]
    sizes = [diag.shape[0] for _, diag in tail]
    rows = [[*row, *(first[i].T for first, _ in tail)] for i, row in enumerate(head)]
    for i, (first, diag) in enumerate(tail):
        rows.append([*first, *(diag if j == i else _zeros(sizes[i], c) for j, c in enumerate(sizes))])
    theta = cp.bmat(rows)
    return (theta + theta.T) / 2


def _zeros(rows: int, cols: int) -> np.ndarray:
    return np.zeros((rows, cols))


def _pick_solver(solver: str) -> str:
    import cvxpy as cp

    installed = cp.installed_solvers()
    if solver in installed:
        return solver
    if solver == "CLARABEL" and "SCS" in installed:
        warnings.warn("Clarabel is not installed; guaranteed_cost falls back to SCS", stacklevel=3)
        return "SCS"
    raise ConfigError("controller.solver", f"{solver} is not installed; installed: {', '.join(installed)}")


def _sym(M: np.ndarray) -> np.ndarray:
    return (M + M.T) / 2


def _factor(G: np.ndarray, rtol: float = 1e-12) -> np.ndarray:
    """L with L Lᵀ = G for a PSD G, keeping only its nonzero eigen-directions ``(n, rank)``."""
    w, U = np.linalg.eigh(G)
    keep = w > rtol * max(1.0, float(w.max(initial=0.0)))
    return U[:, keep] * np.sqrt(w[keep])
