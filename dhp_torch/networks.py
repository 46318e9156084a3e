"""The three networks of Section 4, F̂(X) = wᵀ tanh(vᵀX), eq. (23): model, critic, action.

Each is one tanh hidden layer with a linear output, initial weights uniform in [−init, init]
(the paper: 0.5). With ``bias=True`` the hidden layer has a bias (X augmented by a constant 1, as
is usual in ADP implementations) and the output is anchored, F̂(X) − F̂(0), so that

- û(0) = 0 (admissibility, Section 2) and λ̂(0) = 0, V̂(0) = 0 hold exactly, by construction;
- the network can still represent even functions (V = xᵀPx, Example 2's f), which the bias-free
  form of eq. (23) cannot: wᵀ tanh(vᵀX) is odd in X.

``bias=False`` is exactly eq. (23) (anchoring is then a no-op).

Ensembles are a leading dimension: a network holds ``members`` independent sets of weights,
v ``(members, in, hidden)``, b ``(members, 1, hidden)``, w ``(members, hidden, out)``, and maps
``(members, batch, in)`` to ``(members, batch, out)`` in one batched matmul. A plain network is
members = 1; it also takes ``(batch, in)`` and returns ``(batch, out)``.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
from torch import nn

from dhp_torch.config import ConfigError, boolean, integer, number
from dhp_torch.constants import DTYPE


class TanhNet(nn.Module):
    """F̂(X) = wᵀ tanh(vᵀX + b) − wᵀ tanh(b), eq. (23) anchored at X = 0, for ``members`` at once.

    Parameters
    ----------
    in_dim, hidden, out_dim
        Layer sizes (≥ 1).
    bias
        Hidden bias with an anchored output (default), or exactly eq. (23).
    init
        Initial weights uniform in [−init, init] (> 0).
    members
        Number of independent weight sets (ensemble members).
    linear
        Add a linear part X L beside the tanh layer, F̂(X) = Lᵀ X + (eq. (23) anchored), L
        ``(members, in, out)`` starting at 0 (so the initial network is eq. (23)'s). For the critic of
        a delay window: λ = ∂V/∂z of a linear plant is 2Pz, of rank up to n(b+1), which a tanh layer of
        ``hidden`` < n(b+1) units cannot represent (its linearisation wᵀ diag(1 − tanh²(b)) vᵀ has rank
        ≤ hidden); the linear part carries it and the tanh units the nonlinearity.
    delays
        With ``linear``: one linear part per delay of this list, F̂(X, τ) = L_τᵀ X + (eq. (23)
        anchored), the tanh layer shared; :meth:`forward` then needs each row's τ(k). L is stored as
        ``(members, len(delays)·in, out)``, the block of τ's position in ``delays``; a τ not in the list
        takes the nearest listed one.
    """

    def __init__(
        self,
        in_dim: int,
        hidden: int,
        out_dim: int,
        bias: bool = True,
        init: float = 0.5,
        members: int = 1,
        linear: bool = False,
        delays: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        hidden = integer(hidden, ".hidden", minimum=1)
        init = number(init, ".init", 0.0, strict=True)
        bias, linear = boolean(bias, ".bias"), boolean(linear, ".linear")
        self.in_dim, self.hidden, self.out_dim = int(in_dim), hidden, int(out_dim)
        self.bias, self.init, self.members = bias, init, integer(members, "ensemble", minimum=1)
        E = self.members
        self.v = nn.Parameter(torch.empty(E, self.in_dim, hidden, dtype=DTYPE))
        self.b = nn.Parameter(torch.empty(E, 1, hidden, dtype=DTYPE)) if bias else None
        self.w = nn.Parameter(torch.empty(E, hidden, self.out_dim, dtype=DTYPE))
        for p in self.parameters():
            nn.init.uniform_(p, -init, init)
        self.linear = linear
        self.delays = _delay_list(delays, linear)
        blocks = 1 if self.delays is None else len(self.delays)
        self.l = (
            nn.Parameter(torch.zeros(E, blocks * self.in_dim, self.out_dim, dtype=DTYPE)) if linear else None
        )

    def linear_features(self, X: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        """What the linear part multiplies: X itself, or with ``delays`` the block vector that holds X
        in τ(k)'s block and zeros elsewhere (``(..., in)``, ``(...)`` → ``(..., len(delays)·in)``)."""
        if self.delays is None:
            return X
        if tau is None:
            raise ValueError("a critic with a linear part per delay needs each state's tau(k)")
        listed = torch.as_tensor(self.delays, dtype=torch.long)
        slot = (tau.to(torch.long).unsqueeze(-1) - listed).abs().argmin(-1)  # nearest listed delay
        if slot.ndim < X.ndim - 1:  # one τ per row of every member
            slot = slot.expand(X.shape[:-1])
        onehot = torch.nn.functional.one_hot(slot, len(self.delays)).to(X.dtype)
        return (onehot.unsqueeze(-1) * X.unsqueeze(-2)).flatten(-2)

    def forward(self, X: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
        """``(members, batch, in)`` → ``(members, batch, out)``; a plain network maps ``(..., in)`` →
        ``(..., out)``, and an ensemble takes ``(batch, in)`` too, for every member. ``tau``
        (the shape of X without its last axis): each row's τ(k), read only by a linear part per delay.

        Every shape goes through the same batched matmul, so that member j of an ensemble computes
        exactly what a plain network with its weights computes.
        """
        E = self.members
        if E == 1:
            shape = X.shape[:-1]
            X = X.reshape(1, -1, X.shape[-1])
            tau = None if tau is None else tau.reshape(1, -1)
        else:
            X = X.expand(E, *X.shape) if X.ndim == 2 else X
            if X.ndim != 3 or X.shape[0] != E:
                raise ValueError(f"expected (members={E}, batch, in), got {tuple(X.shape)}")
        if self.b is None:
            out = torch.tanh(X @ self.v) @ self.w
        else:
            out = (torch.tanh(X @ self.v + self.b) - torch.tanh(self.b)) @ self.w  # F̂(0) = w·0 = 0 exactly
        if self.l is not None:
            out = out + self.linear_features(X, tau) @ self.l
        return out.reshape(*shape, self.out_dim) if E == 1 else out

    def spec(self) -> dict:
        """Constructor arguments, stored in checkpoints."""
        return {
            "in_dim": self.in_dim,
            "hidden": self.hidden,
            "out_dim": self.out_dim,
            "bias": self.bias,
            "members": self.members,
            **({"linear": True} if self.linear else {}),
            **({"delays": list(self.delays)} if self.delays is not None else {}),
        }

    @classmethod
    def stack(cls, nets: list[TanhNet]) -> TanhNet:
        """One ensemble from networks of one class and size, their members in order (a copy)."""
        first = nets[0]
        net = copy.deepcopy(first)
        net.members = sum(n.members for n in nets)
        for name, _ in first.named_parameters():
            stacked = torch.cat([getattr(n, name).detach() for n in nets], dim=0)
            setattr(net, name, nn.Parameter(stacked, requires_grad=getattr(first, name).requires_grad))
        return net

    def select(self, index: torch.Tensor | list[int]) -> TanhNet:
        """The members ``index`` as an ensemble of their own (a copy)."""
        index = torch.as_tensor(index, dtype=torch.long)
        net = copy.deepcopy(self)
        net.members = len(index)
        for name, p in self.named_parameters():
            setattr(net, name, nn.Parameter(p.detach()[index].clone(), requires_grad=p.requires_grad))
        return net

    def assign(self, index: torch.Tensor | list[int], other: TanhNet) -> None:
        """Write ``other``'s members into members ``index`` of this network (the inverse of select)."""
        index = torch.as_tensor(index, dtype=torch.long)
        with torch.no_grad():
            for name, p in self.named_parameters():
                p[index] = getattr(other, name)

    def member(self, j: int) -> TanhNet:
        """Member j as a plain network (members = 1), a copy."""
        return self.select([j])


def at_delay(critic: nn.Module, f: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
    """critic(f), with each row's τ(k) for a critic whose linear part is per delay (any other critic,
    a user's module included, is called on f alone)."""
    return critic(f, tau) if getattr(critic, "delays", None) is not None else critic(f)


def _delay_list(delays: Sequence[int] | None, linear: bool) -> tuple[int, ...] | None:
    """The checked ``delays`` of a linear part per delay (``None``: one linear part)."""
    if delays is None:
        return None
    if not linear:
        raise ConfigError(".per_delay", "a linear part per delay needs .linear=true")
    if isinstance(delays, str) or not hasattr(delays, "__len__") or len(delays) == 0:
        raise ConfigError(".per_delay", f"expected a non-empty list of delays, got {delays!r}")
    listed = tuple(integer(t, ".per_delay", minimum=0) for t in delays)
    if len(set(listed)) != len(listed) or list(listed) != sorted(listed):
        raise ConfigError(".per_delay", f"expected distinct delays in increasing order, got {list(listed)}")
    return listed


class ModelNet(TanhNet):
    """x̂(k+1) = F̂([x(k), x(k−τ(k)), u(k)]), eq. (24).

    ``(..., n), (..., n), (..., m)`` → ``(..., n)`` with the member dimension leading when members > 1.
    """

    def __init__(
        self, n: int, m: int, hidden: int = 8, bias: bool = True, init: float = 0.5, members: int = 1
    ) -> None:
        super().__init__(2 * n + m, hidden, n, bias, init, members)
        self.n, self.m = n, m

    def forward(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        return super().forward(torch.cat((x, x_del, u), dim=-1))

    @classmethod
    def from_spec(cls, spec: dict) -> ModelNet:
        """The structure a :meth:`spec` describes (weights to be loaded)."""
        n = spec["out_dim"]
        return cls(n, spec["in_dim"] - 2 * n, spec["hidden"], spec["bias"], members=spec.get("members", 1))


class CriticNet(TanhNet):
    """λ̂ (DHP, out_dim = the input size, eq. (25)) or V̂ (HDP, out_dim = 1) of the critic's view.

    ``in_dim`` is what :mod:`dhp_torch.state` gives it: n for x(k) (the paper), n(b+1) for the window.
    ``linear``: a linear part beside the tanh layer (:class:`TanhNet`; ``algo.critic.linear``).
    ``per_delay``: one linear part per delay of the training schedule (``delays``, its distinct values,
    given by the pipeline), so that λ̂(z, τ) is the costate of a plant whose delay stays τ: the critic
    of a controller trained for a delay range (``algo.critic.per_delay``).
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden: int = 8,
        bias: bool = True,
        init: float = 0.5,
        members: int = 1,
        linear: bool = False,
        per_delay: bool = False,
        delays: Sequence[int] | None = None,
    ) -> None:
        per_delay = boolean(per_delay, ".per_delay")
        if per_delay and delays is None:
            raise ConfigError(".per_delay", "needs the training schedule's delays (built by the pipeline)")
        super().__init__(in_dim, hidden, out_dim, bias, init, members, linear, delays if per_delay else None)

    def spec(self) -> dict:
        return {**super().spec(), **({"per_delay": True} if self.delays is not None else {})}


class ActionNet(TanhNet):
    """û(k) = F̂(X), eq. (27): X = [x(k), x(k−τ(k))] (the paper) or the window z(k); ``m`` outputs."""

    def __init__(
        self, in_dim: int, m: int, hidden: int = 8, bias: bool = True, init: float = 0.5, members: int = 1
    ) -> None:
        super().__init__(in_dim, hidden, m, bias, init, members)
        self.m = m
