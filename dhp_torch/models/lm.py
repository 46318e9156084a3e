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

from dhp_torch.models.networks import TanhNet

MU_START, MU_MIN, MU_MAX = 1e-1, 1e-12, 1e12
RIDGE = 1e-6
"""Weight of the ridge term ‖θ‖² beside each member's weighted MSE: it makes the minimiser unique.

The networks are over-parametrised along flat directions (a tanh unit in its linear regime with a
large output weight fits as well as a small unit with a moderate one); without the ridge a fit would
wander along them, so that rounding differences (an ensemble's batched products against a plain
run's) grow into different weights, and large weights extrapolate wildly outside the fitted region."""
MU_DOWN, MU_UP = 3.0, 4.0
SCHUR_MIN = 1500
"""From this many output-layer weights (hidden units and linear features, times outputs) on, a step is
solved through the Schur complement of the output block, whose damped matrix is M ⊗ I (:func:`_schur_step`),
instead of by one dense Cholesky factorisation: the same linear system, at O(P_V³ + F³) instead of
O((P_V + F·o)³) (a phase-aware window critic, F·o in the thousands). Below it the dense solve is kept,
so that the smaller networks' fits, and the numbers published from them, are unchanged."""


@dataclass
class Fit:
    """Result per member: final weighted MSE ``(E,)``, accepted steps ``(E,)``, the offset ``(E, 1, o)``."""

    loss: torch.Tensor
    steps: torch.Tensor
    offset: torch.Tensor | None = None
    val_loss: torch.Tensor | None = None


def _inputs(net: TanhNet, X: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
    """X̃ = [X_h, 1] for a biased network (so that X̃ V = X_h v + b), else X_h: X_h what the tanh layer
    reads (``net.hidden_features``: X, or [x(k), x(k−τ(k))] of a window)."""
    X = net.hidden_features(X, tau)
    return torch.cat((X, torch.ones_like(X[..., :1])), dim=-1) if net.bias else X


def _anchor_inputs(net: TanhNet, Xt: torch.Tensor) -> torch.Tensor | None:
    """X̃₀ = [X₀, 1] beside X̃, where the network's tanh layer is anchored, as the network gives it
    (:meth:`~dhp_torch.models.networks.TanhNet.anchor_inputs`; ``None``: X₀ = 0, the anchor tanh(b))."""
    return net.anchor_inputs(Xt)


def _forward(
    net: TanhNet,
    Xt: torch.Tensor,
    V: torch.Tensor,
    W: torch.Tensor,
    c,
    Phi: torch.Tensor | None = None,
    X0t: torch.Tensor | None = None,
) -> tuple[torch.Tensor, ...]:
    """(tanh(a), h, y) at X̃: a = X̃V, h = tanh(a) − tanh(b) (anchored) or tanh(a), y = hW (+ c).

    With a linear part the output layer's features are [h, Φ], Φ = ``net.linear_features`` (X itself,
    or X in the block of its τ(k) for a linear part per delay, or the features of the network's member
    of :data:`~dhp_torch.models.features.FEATURES`): W holds w over the L of the linear part. A network
    anchored away from X = 0 (``X0t``, its ``anchor_inputs`` X̃₀) has h = tanh(a) − tanh(a₀), a₀ = X̃₀V,
    and returns [tanh(a), tanh(a₀)] as its first value.
    """
    t = torch.tanh(Xt @ V)
    if X0t is not None:
        t0 = torch.tanh(X0t @ V)
        h, t = t - t0, torch.cat((t, t0), dim=-1)
    else:
        h = t - torch.tanh(V[:, -1:]) if net.bias else t
    if net.linear:
        h = torch.cat((h, Xt[..., : net.in_dim] if Phi is None else Phi), dim=-1)
    return t, h, h @ W + (0.0 if c is None else c)


def _features(net: TanhNet, X: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor | None:
    """Φ of the linear part at X (``None``: no linear part, or X itself, which X̃ then begins with)."""
    apart = net.parts.reads_delay or not net.features.identity or net.delayed_n  # Φ is not X̃'s head
    return net.linear_features(X, tau) if net.linear and apart else None


def _loss(y: torch.Tensor, T: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    return (((y - T) ** 2).sum(-1) * omega).sum(-1)


def gauss_newton(
    net: TanhNet,
    X: torch.Tensor,
    T: torch.Tensor,
    omega: torch.Tensor,
    V: torch.Tensor,
    W: torch.Tensor,
    c,
    rows: int | None = None,
    tau: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(A = JᵀΩJ ``(E, P, P)``, the gradient JᵀΩr ``(E, P)``, the loss ``(E,)``) at (V, W, c).

    ``omega`` ``(E, N)`` are the normalised weights (Σ = 1 per member); the parameter order is
    V (d × hidden, row-major, the bias last), W (hidden × out, row-major), then c (out) when given.
    ``rows``: see :func:`_normal_matrix`. ``tau``: each state's τ(k), for a network that reads it.
    """
    Xt = _inputs(net, X, tau)
    X0t = _anchor_inputs(net, Xt)
    t, h, y = _forward(net, Xt, V, W, c, _features(net, X, tau), X0t)
    A, grad = _normal_matrix(net, Xt, omega, V, W, c, t, h, y - T, rows, X0t)
    return A, grad, _loss(y, T, omega)


def _normal_matrix(net, Xt, omega, V, W, c, t, h, r, rows, X0t=None, structured=False):
    """JᵀΩJ and JᵀΩr from the layer's values (t, h) and residuals r at X̃.

    ``structured`` (no offset c): A as its blocks (A_VV, A_VW, HᵀΩH), A_WW = (HᵀΩH) ⊗ I never formed
    (:func:`_schur_step`).

    The one large array is √ω·g ``(E, N', d·hidden)``; every sum over the states is a batched matmul.
    ``rows``: build A from every ``N // rows``-th state only (renormalised), the gradient from all of
    them: an inexact Gauss–Newton matrix, still positive semi-definite, that costs a fraction of the
    exact one; the accept test on the full loss keeps the fit at the full-data optimum.
    A network anchored at X̃₀ (``X0t``) has g_ik = s_k x̃_ik − s⁰_k x̃⁰_ik, s⁰ = 1 − tanh²(a₀), per state.
    """
    E, N, d = Xt.shape
    hid, o, feats = V.shape[2], W.shape[2], W.shape[1]  # feats = hid (+ in_dim with the linear part)
    Wh = W[:, :hid]  # the tanh units' output weights (the linear part's rows do not enter ∂/∂V)
    if X0t is not None:
        t, t0 = t[..., :hid], t[..., hid:]
        S0 = 1 - t0 * t0
    S = 1 - t * t
    s0 = 1 - torch.tanh(V[:, -1:]) ** 2 if net.bias else None
    pick = slice(None) if rows is None or rows >= N else slice(None, None, N // rows)
    om = omega[:, pick] / omega[:, pick].sum(-1, keepdim=True).clamp_min(1e-300)
    sw = om.sqrt().unsqueeze(-1)  # (E, N', 1)
    Xs, Ss, hs = Xt[:, pick], S[:, pick], h[:, pick]
    Gw = ((Xs * sw).unsqueeze(-1) * Ss.unsqueeze(-2)).reshape(E, -1, d, hid)
    if X0t is not None:
        Gw = Gw - (X0t[:, pick] * sw).unsqueeze(-1) * S0[:, pick].unsqueeze(-2)  # ∂(−tanh(a₀))/∂V
    elif s0 is not None:
        Gw[:, :, -1, :] -= sw * s0  # ∂(−tanh(b))/∂b in the bias row
    Gw = Gw.reshape(E, -1, d * hid)
    Hw = hs * sw
    WWt = Wh @ Wh.transpose(1, 2)  # (E, hid, hid)
    A_VV = (Gw.transpose(1, 2) @ Gw) * WWt.repeat(1, d, d)
    eye_o = torch.eye(o, dtype=Xt.dtype, device=Xt.device)
    HtH = Hw.transpose(1, 2) @ Hw  # (E, feats, feats)
    Tm = (Gw.transpose(1, 2) @ Hw).reshape(E, d, hid, feats, 1)  # Σ ω g_ik h_l
    A_VW = (Tm * Wh.reshape(E, 1, hid, 1, o)).reshape(E, d * hid, feats * o)
    wr = r * omega.unsqueeze(-1)
    wR = wr @ Wh.transpose(1, 2)  # ω (r Wᵀ), (E, N, hid)
    grad_V = Xt.transpose(1, 2) @ (S * wR)
    if X0t is not None:
        grad_V = grad_V - X0t.transpose(1, 2) @ (S0 * wR)
    elif s0 is not None:
        grad_V[:, -1, :] -= s0[:, 0] * wR.sum(1)
    grad_W = h.transpose(1, 2) @ wr
    grads = [grad_V.reshape(E, -1), grad_W.reshape(E, -1)]
    if structured:
        assert c is None, "the structured normal equations have no offset"
        return (A_VV, A_VW, HtH), torch.cat(grads, dim=1)
    A_WW = (HtH[:, :, None, :, None] * eye_o[None, None, :, None, :]).reshape(E, feats * o, feats * o)
    blocks = [[A_VV, A_VW], [A_VW.transpose(1, 2), A_WW]]
    if c is not None:
        w1 = om.unsqueeze(-1)
        sum_h = (hs * w1).sum(1)  # (E, hid)
        sum_g = Xs.transpose(1, 2) @ (Ss * w1)  # (E, d, hid)
        if X0t is not None:
            sum_g = sum_g - X0t[:, pick].transpose(1, 2) @ (S0[:, pick] * w1)
        elif s0 is not None:
            sum_g[:, -1, :] -= s0[:, 0] * om.sum(-1, keepdim=True)
        A_Vc = (sum_g.unsqueeze(-1) * Wh.unsqueeze(1)).reshape(E, d * hid, o)
        A_Wc = (sum_h[:, :, None, None] * eye_o[None, None]).reshape(E, feats * o, o)
        A_cc = eye_o.expand(E, o, o) * om.sum(-1).view(E, 1, 1)
        blocks = [
            [A_VV, A_VW, A_Vc],
            [A_VW.transpose(1, 2), A_WW, A_Wc],
            [A_Vc.transpose(1, 2), A_Wc.transpose(1, 2), A_cc],
        ]
        grads.append(wr.sum(1))
    A = torch.cat([torch.cat(row, dim=2) for row in blocks], dim=1)
    return A, torch.cat(grads, dim=1)


def _dense_step(A: torch.Tensor, grad: torch.Tensor, mu: torch.Tensor, eye: torch.Tensor):
    """(δ, ok) with δ = −(A + μ·diag(A))⁻¹ g per member (Marquardt's scaling), by one Cholesky
    factorisation; a member whose damped matrix is not positive definite takes no step (ok false)."""
    E = A.shape[0]
    diag = torch.diagonal(A, dim1=1, dim2=2)
    damped = A + torch.diag_embed(mu.unsqueeze(-1) * (diag + 1e-12 * diag.amax(-1, keepdim=True) + 1e-300))
    L, info = torch.linalg.cholesky_ex(damped)
    ok = info == 0
    L = torch.where(ok.view(E, 1, 1), L, eye)
    return -torch.cholesky_solve(grad.unsqueeze(-1), L).squeeze(-1) * ok.unsqueeze(-1), ok


def _schur_step(blocks: tuple[torch.Tensor, ...], grad: torch.Tensor, mu: torch.Tensor, o: int):
    """:func:`_dense_step`'s δ and ok for A given as blocks (B = A_VV, C = A_VW, H = HᵀΩH), ridge included.

    The damped matrix is [[B_μ, C], [Cᵀ, M ⊗ I_o]] with B_μ = B + μ·diag(B), M = H + μ·diag(H) (A_WW's
    diagonal is H's repeated o times; the W parameters are ordered feature-major). It is positive
    definite iff M and the Schur complement S = B_μ − C (M⁻¹ ⊗ I) Cᵀ are, and then
    δ_V = −S⁻¹ (g_V − C (M⁻¹ ⊗ I) g_W), δ_W = −(M⁻¹ ⊗ I)(g_W − Cᵀ δ̃_V) with δ̃_V = −δ_V: two Cholesky
    factorisations of sizes P_V and F instead of one of P_V + F·o."""
    B, C, H = blocks
    E, P, F = B.shape[0], B.shape[1], H.shape[1]
    dB, dH = torch.diagonal(B, dim1=1, dim2=2), torch.diagonal(H, dim1=1, dim2=2)
    tiny = 1e-12 * torch.maximum(dB.amax(-1), dH.amax(-1)).unsqueeze(-1) + 1e-300
    M = H + torch.diag_embed(mu.unsqueeze(-1) * (dH + tiny))
    LM, info_M = torch.linalg.cholesky_ex(M)
    LM = torch.where((info_M == 0).view(E, 1, 1), LM, torch.eye(F, dtype=H.dtype))
    C4 = C.reshape(E, P, F, o)
    Z = torch.cholesky_solve(C4.transpose(1, 2).reshape(E, F, P * o), LM)  # (M⁻¹ ⊗ I) Cᵀ, F-major
    Z = Z.reshape(E, F, P, o).transpose(1, 2).reshape(E, P, F * o)
    S = B + torch.diag_embed(mu.unsqueeze(-1) * (dB + tiny)) - C @ Z.transpose(1, 2)
    g_V, g_W = grad[:, :P], grad[:, P:].reshape(E, F, o)
    y = torch.cholesky_solve(g_W, LM)  # (M⁻¹ ⊗ I) g_W
    LS, info_S = torch.linalg.cholesky_ex(S)
    ok = (info_M == 0) & (info_S == 0)
    LS = torch.where(ok.view(E, 1, 1), LS, torch.eye(P, dtype=B.dtype))
    a = torch.cholesky_solve((g_V - (C @ y.reshape(E, F * o, 1)).squeeze(-1)).unsqueeze(-1), LS)
    b = torch.cholesky_solve(g_W - (C4 * a.unsqueeze(-1)).sum(1), LM)
    return -torch.cat((a.squeeze(-1), b.reshape(E, -1)), dim=1) * ok.unsqueeze(-1), ok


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
    tol: float = 1e-7,
    offset: bool = False,
    active: torch.Tensor | None = None,
    val: tuple[torch.Tensor, torch.Tensor] | None = None,
    on_iteration=None,
    ridge: float = RIDGE,
    rows: int | None = None,
    tau: torch.Tensor | None = None,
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
    rows
        States the Gauss–Newton matrix is built from (:func:`_normal_matrix`); default all.
    tau
        ``(E, N)`` τ(k) of each state, which a linear part per delay (``net.delays``) or a tanh layer
        on x(k−τ(k)) (``net.delayed_n``) reads.
    """
    E = net.members
    with torch.no_grad():
        X = X.expand(E, *X.shape[-2:]) if X.ndim == 2 else X
        T = T.expand(E, *T.shape[-2:]) if T.ndim == 2 else T
        weight = torch.ones(X.shape[:2], dtype=X.dtype) if weight is None else weight
        omega = weight / weight.sum(-1, keepdim=True).clamp_min(1e-300)
        V = torch.cat((net.v, net.b), dim=1) if net.bias else net.v.clone()
        W = torch.cat((net.w, net.l), dim=1) if net.linear else net.w.clone()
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

        Xt = _inputs(net, X, tau)
        X0t = _anchor_inputs(net, Xt)
        Phi = _features(net, X, tau)
        if val is not None and net.reads_delay:
            raise ValueError("a validation set is not supported for a network that reads τ(k)")
        Xt_val = _inputs(net, val[0]) if val is not None else None
        Phi_val = _features(net, val[0], None) if val is not None else None
        X0t_val = _anchor_inputs(net, Xt_val) if val is not None else None

        def val_loss(th: torch.Tensor) -> torch.Tensor:
            y_val = _forward(net, Xt_val, *unpack(th), Phi_val, X0t_val)[2]
            return ((y_val - val[1]) ** 2).mean((-1, -2))

        best_val = val_loss(theta) if val is not None else None
        best_theta = theta.clone()
        eye = None

        def evaluate(th: torch.Tensor):
            """(t, h, r, objective) at th: one forward pass over every state."""
            t, h, y = _forward(net, Xt, *unpack(th), Phi, X0t)
            r = y - T
            return t, h, r, (((r * r).sum(-1) * omega).sum(-1)) + ridge * (th * th).sum(-1)

        structured = not offset and W.shape[1] * o >= SCHUR_MIN  # the output block's M ⊗ I solved apart

        def normal_equations(th: torch.Tensor, t, h, r):
            nonlocal eye
            A_, g_ = _normal_matrix(net, Xt, omega, *unpack(th), t, h, r, rows, X0t, structured)
            if structured:
                B, C, H = A_
                eye_B, eye_H = (torch.eye(M.shape[-1], dtype=M.dtype) for M in (B, H))
                return (B + ridge * eye_B, C, H + ridge * eye_H), g_ + ridge * th
            eye = torch.eye(A_.shape[-1], dtype=A_.dtype) if eye is None else eye
            return A_ + ridge * eye, g_ + ridge * th

        t, h, r, loss = evaluate(theta)
        A, grad = normal_equations(theta, t, h, r)
        for i in range(max_iter):
            if not running.any():
                break
            delta, ok = _schur_step(A, grad, mu, o) if structured else _dense_step(A, grad, mu, eye)
            candidate = theta + delta
            t_c, h_c, r_c, new_loss = evaluate(candidate)
            accept = running & ok & torch.isfinite(new_loss) & (new_loss < loss)
            relative = (loss - new_loss) / loss.clamp_min(1e-300)
            steps += accept.long()
            mu = torch.where(accept, (mu / MU_DOWN).clamp_min(MU_MIN), mu * MU_UP)
            running &= ~(accept & (relative < tol)) & (mu < MU_MAX)
            if accept.any():
                if bool(accept.all()):
                    theta, t, h, r, loss = candidate, t_c, h_c, r_c, new_loss
                else:
                    a1, a3 = accept.unsqueeze(-1), accept.view(E, 1, 1)
                    theta = torch.where(a1, candidate, theta)
                    t, h, r = (torch.where(a3, new, old) for new, old in ((t_c, t), (h_c, h), (r_c, r)))
                    loss = torch.where(accept, new_loss, loss)
                A_new, grad_new = normal_equations(theta, t, h, r)
                keep = accept.view(E, 1, 1)
                if structured:  # per block: each member keeps its own system
                    A = tuple(torch.where(keep, new, old) for new, old in zip(A_new, A, strict=True))
                else:
                    A = torch.where(keep, A_new, A)
                grad = torch.where(accept.unsqueeze(-1), grad_new, grad)
            v_now = None
            if val is not None:
                v_now = val_loss(theta)
                better = accept & (v_now < best_val)
                best_val = torch.where(better, v_now, best_val)
                best_theta = torch.where(better.unsqueeze(-1), theta, best_theta)
            if on_iteration is not None:
                on_iteration(i, loss, v_now)
        if val is not None:
            theta = best_theta
        loss = _loss(_forward(net, Xt, *unpack(theta), Phi, X0t)[2], T, omega)
        V_fit, W_fit, c_fit = unpack(theta)
        if net.bias:
            net.v.copy_(V_fit[:, :-1])
            net.b.copy_(V_fit[:, -1:])
        else:
            net.v.copy_(V_fit)
        net.w.copy_(W_fit[:, : net.hidden])
        if net.linear:
            net.l.copy_(W_fit[:, net.hidden :])
    return Fit(loss, steps, c_fit, best_val)
