"""Weighted least squares for the networks of eq. (23), one Levenberg–Marquardt solver per ensemble member.

Every regression of the project is a fit of F̂(X) = wᵀ(tanh(vᵀX + b) − tanh(b)) to fixed targets:
the model network to plant transitions (Section 4.1), the action network to the per-state solutions of
eq. (28), the critic to the targets (26) / (12). For a network this small the Gauss–Newton matrix
JᵀΩJ is cheap when built from the layer structure instead of the full Jacobian: with x̃ = [X, 1],
h = tanh(a) − tanh(b), a = vᵀX + b, s = 1 − tanh²(a) and g_ik = s_k x̃_i (− (1 − tanh²(b_k)) in the
bias row), the derivatives are ∂y_j/∂V_ik = W_kj g_ik and ∂y_j/∂W_kj = h_k, so

    A_VV = (Gᵀ Ω G) ⊙ (1 1ᵀ ⊗ WWᵀ),   A_WW = (Hᵀ Ω H) ⊗ I,   A_VW[ik, lj] = Σ_n ω g_ik h_l W_kj,

and one batched solve per iteration serves every member. Each member has its own damping μ and its own
accept/reject decisions, so that a member's result does not depend on the others (an ensemble member
is the same computation as a run of its own). ``offset`` adds a free output constant c per member.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dhp_torch.networks import TanhNet

MU_START, MU_MIN, MU_MAX = 1e-1, 1e-12, 1e12
RIDGE = 1e-6
"""Weight of the ridge term ‖θ‖² beside each member's weighted MSE: it makes the minimiser unique.

The networks are over-parametrised along flat directions (a tanh unit in its linear regime with a
large output weight fits as well as a small unit with a moderate one); without the ridge a fit would
wander along them, so that rounding differences (an ensemble's batched products against a plain
run's) grow into different weights, and large weights extrapolate wildly outside the fitted region."""
MU_DOWN, MU_UP = 3.0, 4.0


@dataclass
class Fit:
    """Result per member: final weighted MSE ``(E,)``, accepted steps ``(E,)``, the offset ``(E, 1, o)``."""

    loss: torch.Tensor
    steps: torch.Tensor
    offset: torch.Tensor | None = None
    val_loss: torch.Tensor | None = None


def _features(net: TanhNet, X: torch.Tensor, V: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(h ``(E, N, hidden)``, g ``(E, N, d, hidden)``) at the stacked input weights V = [v; b]."""
    if net.bias:
        v, b = V[:, :-1], V[:, -1:]
        t = torch.tanh(X @ v + b)
        h = t - torch.tanh(b)
        Xt = torch.cat((X, torch.ones_like(X[..., :1])), dim=-1)
        g = (1 - t * t).unsqueeze(-2) * Xt.unsqueeze(-1)
        g[..., -1, :] -= 1 - torch.tanh(b) ** 2  # ∂(−tanh(b))/∂b
    else:
        t = torch.tanh(X @ V)
        h, g = t, (1 - t * t).unsqueeze(-2) * X.unsqueeze(-1)
    return h, g


def _loss(y: torch.Tensor, T: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    return (((y - T) ** 2).sum(-1) * omega).sum(-1)


def gauss_newton(
    net: TanhNet, X: torch.Tensor, T: torch.Tensor, omega: torch.Tensor, V: torch.Tensor, W: torch.Tensor, c
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(A = JᵀΩJ ``(E, P, P)``, the gradient JᵀΩr ``(E, P)``, the loss ``(E,)``) at (V, W, c).

    ``omega`` ``(E, N)`` are the normalised weights (Σ = 1 per member); the parameter order is
    V (d × hidden, row-major), W (hidden × out, row-major), then c (out) when given.
    """
    E, N, _ = X.shape
    h, g = _features(net, X, V)
    d, hid, o = V.shape[1], V.shape[2], W.shape[2]
    y = h @ W + (0.0 if c is None else c)
    r = y - T
    G = g.reshape(E, N, d * hid)
    wG = G * omega.unsqueeze(-1)
    WWt = W @ W.transpose(1, 2)  # (E, hid, hid)
    A_VV = (wG.transpose(1, 2) @ G) * WWt.repeat(1, d, d)
    wH = h * omega.unsqueeze(-1)
    HtH = wH.transpose(1, 2) @ h  # (E, hid, hid)
    eye_o = torch.eye(o, dtype=X.dtype, device=X.device)
    A_WW = torch.einsum("ekl,ij->ekilj", HtH, eye_o).reshape(E, hid * o, hid * o)
    Tm = torch.einsum("enik,enl->eikl", wG.reshape(E, N, d, hid), h)  # Σ ω g_ik h_l
    A_VW = torch.einsum("eikl,ekj->eiklj", Tm, W).reshape(E, d * hid, hid * o)
    grad_V = torch.einsum("enik,enk->eik", wG.reshape(E, N, d, hid), r @ W.transpose(1, 2))
    grad_W = wH.transpose(1, 2) @ r
    blocks = [[A_VV, A_VW], [A_VW.transpose(1, 2), A_WW]]
    grads = [grad_V.reshape(E, -1), grad_W.reshape(E, -1)]
    if c is not None:
        sum_h = wH.sum(1)  # (E, hid)
        sum_g = wG.reshape(E, N, d, hid).sum(1)  # (E, d, hid)
        A_Vc = (sum_g.unsqueeze(-1) * W.unsqueeze(1)).reshape(E, d * hid, o)
        A_Wc = torch.einsum("ek,ij->ekij", sum_h, eye_o).reshape(E, hid * o, o)
        A_cc = eye_o.expand(E, o, o) * omega.sum(-1).view(E, 1, 1)
        blocks = [
            [A_VV, A_VW, A_Vc],
            [A_VW.transpose(1, 2), A_WW, A_Wc],
            [A_Vc.transpose(1, 2), A_Wc.transpose(1, 2), A_cc],
        ]
        grads.append((r * omega.unsqueeze(-1)).sum(1))
    A = torch.cat([torch.cat(row, dim=2) for row in blocks], dim=1)
    return A, torch.cat(grads, dim=1), _loss(y, T, omega)


def _split(theta: torch.Tensor, shapes: list[tuple[int, ...]]) -> list[torch.Tensor]:
    out, start = [], 0
    for shape in shapes:
        size = shape[0] * shape[1]
        out.append(theta[:, start : start + size].reshape(-1, *shape))
        start += size
    return out


def fit_least_squares(
    net: TanhNet,
    X: torch.Tensor,
    T: torch.Tensor,
    weight: torch.Tensor | None = None,
    max_iter: int = 30,
    tol: float = 1e-9,
    offset: bool = False,
    active: torch.Tensor | None = None,
    val: tuple[torch.Tensor, torch.Tensor] | None = None,
    on_iteration=None,
    ridge: float = RIDGE,
) -> Fit:
    """Fit ``net`` (in place) to targets T ``(E, N, out)`` at inputs X ``(E, N, in)`` by Levenberg–Marquardt.

    Parameters
    ----------
    weight
        ``(E, N)`` non-negative weights (a 0 state does not count); default all 1. The loss of a member
        is its weighted mean of ‖F̂(X) − T‖².
    max_iter, tol
        At most ``max_iter`` iterations; a member stops once an accepted step lowers its loss by less
        than ``tol`` relative, or its damping runs out (μ > 1e12).
    offset
        Fit a free output constant c per member beside the weights; returned, not stored in ``net``.
    active
        ``(E,)`` members to fit; the others keep their weights.
    val
        ``(X_val, T_val)``: keep, per member, the weights with the lowest validation loss seen.
    on_iteration
        ``on_iteration(i, loss, val_loss)`` after every iteration (``val_loss`` None without ``val``).
    ridge
        Weight of ‖θ‖² added to each member's loss (:data:`RIDGE`); the returned loss is the MSE alone.
    """
    E = net.members
    with torch.no_grad():
        X = X.expand(E, *X.shape[-2:]) if X.ndim == 2 else X
        T = T.expand(E, *T.shape[-2:]) if T.ndim == 2 else T
        weight = torch.ones(X.shape[:2], dtype=X.dtype) if weight is None else weight
        omega = weight / weight.sum(-1, keepdim=True).clamp_min(1e-300)
        V = torch.cat((net.v, net.b), dim=1) if net.bias else net.v.clone()
        W = net.w.clone()
        o = W.shape[2]
        c = torch.zeros(E, 1, o, dtype=X.dtype) if offset else None
        shapes = [tuple(V.shape[1:]), tuple(W.shape[1:])] + ([(1, o)] if offset else [])
        theta = torch.cat(
            [V.reshape(E, -1), W.reshape(E, -1)] + ([c.reshape(E, -1)] if offset else []), dim=1
        )
        running = torch.ones(E, dtype=torch.bool) if active is None else active.clone()
        mu = torch.full((E,), MU_START, dtype=X.dtype)
        steps = torch.zeros(E, dtype=torch.long)

        def unpack(th: torch.Tensor):
            parts = _split(th, shapes)
            return parts[0], parts[1], (parts[2] if offset else None)

        def predict(th: torch.Tensor, Xs: torch.Tensor) -> torch.Tensor:
            Vs, Ws, cs = unpack(th)
            return _hidden(net, Xs, Vs) @ Ws + (0.0 if cs is None else cs)

        def val_loss(th: torch.Tensor) -> torch.Tensor:
            return ((predict(th, val[0]) - val[1]) ** 2).mean((-1, -2))

        best_val = val_loss(theta) if val is not None else None
        best_theta = theta.clone()

        def objective(th: torch.Tensor) -> torch.Tensor:
            return _loss(predict(th, X), T, omega) + ridge * (th * th).sum(-1)

        def normal_equations(th: torch.Tensor):
            A_, g_, _ = gauss_newton(net, X, T, omega, *unpack(th))
            eye = torch.eye(A_.shape[-1], dtype=A_.dtype)
            return A_ + ridge * eye, g_ + ridge * th, objective(th)

        A, grad, loss = normal_equations(theta)
        for i in range(max_iter):
            if not running.any():
                break
            diag = torch.diagonal(A, dim1=1, dim2=2)
            damped = A + torch.diag_embed(
                mu.unsqueeze(-1) * (diag + 1e-12 * diag.amax(-1, keepdim=True) + 1e-300)
            )
            L, info = torch.linalg.cholesky_ex(damped)
            ok = info == 0  # a member whose damped matrix is not positive definite takes no step
            L = torch.where(ok.view(E, 1, 1), L, torch.eye(L.shape[-1], dtype=L.dtype))
            delta = -torch.cholesky_solve(grad.unsqueeze(-1), L).squeeze(-1) * ok.unsqueeze(-1)
            candidate = theta + delta
            new_loss = objective(candidate)
            accept = running & ok & torch.isfinite(new_loss) & (new_loss < loss)
            relative = (loss - new_loss) / loss.clamp_min(1e-300)
            theta = torch.where(accept.unsqueeze(-1), candidate, theta)
            steps += accept.long()
            mu = torch.where(accept, (mu / MU_DOWN).clamp_min(MU_MIN), mu * MU_UP)
            running &= ~(accept & (relative < tol)) & (mu < MU_MAX)
            v_now = None
            if val is not None:
                v_now = val_loss(theta)
                better = accept & (v_now < best_val)
                best_val = torch.where(better, v_now, best_val)
                best_theta = torch.where(better.unsqueeze(-1), theta, best_theta)
            if accept.any():
                A_new, grad_new, loss_new = normal_equations(theta)
                keep = accept.view(E, 1, 1)
                A = torch.where(keep, A_new, A)
                grad = torch.where(accept.unsqueeze(-1), grad_new, grad)
                loss = torch.where(accept, loss_new, loss)
            if on_iteration is not None:
                on_iteration(i, loss, v_now)
        if val is not None:
            theta = best_theta
        loss = _loss(predict(theta, X), T, omega)
        V_fit, W_fit, c_fit = unpack(theta)
        if net.bias:
            net.v.copy_(V_fit[:, :-1])
            net.b.copy_(V_fit[:, -1:])
        else:
            net.v.copy_(V_fit)
        net.w.copy_(W_fit)
    return Fit(loss, steps, c_fit, best_val)


def _hidden(net: TanhNet, X: torch.Tensor, V: torch.Tensor) -> torch.Tensor:
    if net.bias:
        v, b = V[:, :-1], V[:, -1:]
        return torch.tanh(X @ v + b) - torch.tanh(b)
    return torch.tanh(X @ V)
