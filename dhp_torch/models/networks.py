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
import math
from collections.abc import Sequence

import torch
from torch import nn

from dhp_torch.config import ConfigError, boolean, integer, number
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.state import columns_of
from dhp_torch.models.features import features_of
from dhp_torch.models.parts import LINEAR_PARTS, parts_name, parts_of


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
        ``None``: one linear part. A list: the delays of the member of
        :data:`~dhp_torch.models.parts.LINEAR_PARTS` that says how many linear parts the network holds
        (:attr:`parts`): with ``linear``, one per delay of this list, F̂(X, τ) = L_τᵀ X + (eq. (23)
        anchored), the tanh layer shared (:mod:`dhp_torch.variants.per_delay`); :meth:`forward` then
        needs each row's τ(k).
    phase
        Harmonics h ≥ 1 of a phase-aware network (:mod:`dhp_torch.variants.phase`; 0: none). It chooses
        the member of :data:`~dhp_torch.models.features.FEATURES` that says what the linear part
        multiplies and where the tanh layer is anchored (:attr:`features`): ``plain`` for 0, X₀ = 0 and
        Φ(X) = X; ``harmonic`` for h ≥ 1, the last two inputs the clock c = [cos θ, sin θ], anchored at
        [0, c] for every θ, and a linear part (always present) Σ_j φ_j(θ) L_jᵀ X_x scheduled on θ.
    delayed_n
        0: the tanh layer reads all of X. n ≥ 1 (with ``linear``): X is a delay window z(k) =
        [x(k), …, x(k−b)] of n-vectors and the tanh layer reads [x(k), x(k−τ(k))] only, what the
        paper's action reads, while the linear part reads all of z; :meth:`forward` then needs each
        row's τ(k). The structure of a delay system's value: quadratic in the window, non-quadratic
        where the plant's nonlinearity acts, f(x(k−τ)) beside x(k) (``algo.critic.hidden_input``).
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
        phase: int = 0,
        delayed_n: int = 0,
    ) -> None:
        super().__init__()
        hidden = integer(hidden, ".hidden", minimum=1)
        init = number(init, ".init", 0.0, strict=True)
        bias, linear = boolean(bias, ".bias"), boolean(linear, ".linear")
        self.in_dim, self.hidden, self.out_dim = int(in_dim), hidden, int(out_dim)
        self.bias, self.init, self.members = bias, init, integer(members, "ensemble", minimum=1)
        E = self.members
        self.phase = integer(phase, ".phase", minimum=0)
        self.features = features_of(self.phase)
        self.delayed_n = _delayed_n(delayed_n, self.in_dim, linear)
        self.features.check(self)
        self.hidden_in = 2 * self.delayed_n if self.delayed_n else self.in_dim
        self.v = nn.Parameter(torch.empty(E, self.hidden_in, hidden, dtype=DTYPE))
        self.b = nn.Parameter(torch.empty(E, 1, hidden, dtype=DTYPE)) if bias else None
        self.w = nn.Parameter(torch.empty(E, hidden, self.out_dim, dtype=DTYPE))
        for p in self.parameters():
            nn.init.uniform_(p, -init, init)
        self.linear = linear or self.features.linear
        self.parts = parts_of(delays, self.linear)
        rows = self.parts.blocks * self.features.width(self.in_dim)
        self.l = nn.Parameter(torch.zeros(E, rows, self.out_dim, dtype=DTYPE)) if self.linear else None

    def linear_features(self, X: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
        """What the linear part multiplies: Φ(X) of :attr:`features` (X itself for the paper's), as
        :attr:`parts` lays it out for τ(k) (``(..., in)``, ``(...)`` → ``(..., blocks·width)``)."""
        return self.parts.features(self.features.features(X), tau)

    @property
    def delays(self) -> tuple[int, ...] | None:
        """The delays of :attr:`parts`' linear parts (``None``: one linear part)."""
        return self.parts.delays

    @property
    def reads_delay(self) -> bool:
        """Whether :meth:`forward` needs each row's τ(k) (:attr:`parts`' say, or ``delayed_n``)."""
        return self.parts.reads_delay or self.delayed_n > 0

    def hidden_features(self, X: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
        """What the tanh layer reads: X, or with ``delayed_n`` = n the pair [x(k), x(k−τ(k))] of the
        window X (``(..., n(b+1))``, ``(...)`` → ``(..., 2n)``; a τ(k) beyond b reads x(k−b))."""
        if not self.delayed_n:
            return X
        if tau is None:
            raise ValueError("a network whose tanh layer reads x(k−τ(k)) needs each state's tau(k)")
        n = self.delayed_n
        window = X.unflatten(-1, (self.in_dim // n, n))
        lag = tau.to(torch.long).clamp(0, window.shape[-2] - 1).expand(X.shape[:-1])
        x_del = torch.take_along_dim(window, lag[..., None, None].expand(*lag.shape, 1, n), dim=-2)
        return torch.cat((X[..., :n], x_del[..., 0, :]), dim=-1)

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
        out = self.features.hidden(self, X, tau) @ self.w  # anchored: F̂(X₀) = 0 exactly
        if self.l is not None:
            out = out + self.linear_features(X, tau) @ self.l
        return out.reshape(*shape, self.out_dim) if E == 1 else out

    def anchor_inputs(self, Xt: torch.Tensor) -> torch.Tensor | None:
        """X̃₀ = [X₀, 1] where the tanh layer is anchored, beside a fit's inputs X̃ = [X_h, 1]
        (:mod:`dhp_torch.models.lm`); ``None`` where X₀ = 0, the anchor tanh(b)."""
        return self.features.anchor_inputs(self, Xt)

    def spec(self) -> dict:
        """Constructor arguments, stored in checkpoints."""
        return {
            "in_dim": self.in_dim,
            "hidden": self.hidden,
            "out_dim": self.out_dim,
            "bias": self.bias,
            "members": self.members,
            **({"linear": True} if self.linear else {}),
            **self.parts.spec(),
            **({"phase": self.phase} if self.phase else {}),
            **({"delayed_n": self.delayed_n} if self.delayed_n else {}),
        }

    @classmethod
    def stack(cls, nets: list[TanhNet]) -> TanhNet:
        """One ensemble from networks of one class and size, their members in order (a copy)."""
        first = nets[0]
        net = copy.deepcopy(first)
        net.members = sum(n.members for n in nets)
        if getattr(first, "omega", None) is not None:  # a phase-aware model: each member's ω
            net.omega = tuple(w for n in nets for w in n.omega)
        for name, _ in first.named_parameters():
            stacked = torch.cat([getattr(n, name).detach() for n in nets], dim=0)
            setattr(net, name, nn.Parameter(stacked, requires_grad=getattr(first, name).requires_grad))
        return net

    def select(self, index: torch.Tensor | list[int]) -> TanhNet:
        """The members ``index`` as an ensemble of their own (a copy)."""
        index = torch.as_tensor(index, dtype=torch.long)
        net = copy.deepcopy(self)
        net.members = len(index)
        if getattr(self, "omega", None) is not None:
            net.omega = tuple(self.omega[int(i)] for i in index)
        for name, p in self.named_parameters():
            setattr(net, name, nn.Parameter(p.detach()[index].clone(), requires_grad=p.requires_grad))
        return net

    def assign(self, index: torch.Tensor | list[int], other: TanhNet) -> None:
        """Write ``other``'s members into members ``index`` of this network (the inverse of select)."""
        index = torch.as_tensor(index, dtype=torch.long)
        if getattr(self, "omega", None) is not None:
            omega = list(self.omega)
            for i, w in zip(index.tolist(), other.omega, strict=True):
                omega[i] = w
            self.omega = tuple(omega)
        with torch.no_grad():
            for name, p in self.named_parameters():
                p[index] = getattr(other, name)

    def member(self, j: int) -> TanhNet:
        """Member j as a plain network (members = 1), a copy."""
        return self.select([j])


def at_delay(critic: nn.Module, f: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
    """critic(f), with each row's τ(k) for a network that reads it (a linear part per delay, a tanh
    layer on x(k−τ(k))); any other network, a user's module included, is called on f alone."""
    return critic(f, tau) if getattr(critic, "reads_delay", False) else critic(f)


def _omegas(omega, members: int) -> tuple[float, ...]:
    """A phase-aware model's ω per member: one value for all, or a list of ``members`` in (0, π]."""
    values = list(omega) if isinstance(omega, list | tuple) else [omega] * members
    if len(values) != members:
        raise ConfigError(".omega", f"expected one ω per member ({members}), got {len(values)}")
    out = tuple(number(w, ".omega", 0.0, strict=True) for w in values)
    if any(w > math.pi for w in out):
        raise ConfigError(".omega", f"must be in (0, π], got {list(out)}")
    return out


def _per_delay(per_delay: bool, delays: Sequence[int] | None) -> Sequence[int] | None:
    """The ``delays`` of a critic's or an action's ``per_delay`` setting, as the member of
    :data:`~dhp_torch.models.parts.LINEAR_PARTS` it names gives them (``None``: one linear part)."""
    return LINEAR_PARTS.get(parts_name(boolean(per_delay, ".per_delay"))).from_per_delay(delays)


HIDDEN_INPUTS = ("window", "delayed")


def _hidden_input(hidden_input: str, n: int | None) -> int:
    """``delayed_n`` of a critic's ``hidden_input`` setting: 0 (``window``) or the state size n."""
    if hidden_input not in HIDDEN_INPUTS:
        raise ConfigError(".hidden_input", f"must be one of {', '.join(HIDDEN_INPUTS)}, got {hidden_input!r}")
    if hidden_input == "window":
        return 0
    if n is None:
        raise ConfigError(".hidden_input", "delayed needs the state size n (given by the pipeline)")
    return integer(n, ".hidden_input", minimum=1)


def _delayed_n(delayed_n: int, in_dim: int, linear: bool) -> int:
    """The checked ``delayed_n`` of a tanh layer on [x(k), x(k−τ(k))] (0: it reads all inputs)."""
    n = integer(delayed_n, ".hidden_input", minimum=0)
    if not n:
        return 0
    if not linear:
        raise ConfigError(".hidden_input", "delayed needs .linear=true (the linear part reads the window)")
    if in_dim % n or in_dim < 2 * n:
        problem = f"delayed needs a window of n={n}-vectors, b ≥ 1; got {in_dim} inputs"
        raise ConfigError(".hidden_input", problem)
    return n


class ModelNet(TanhNet):
    """x̂(k+1) = F̂([x(k), x(k−τ(k)), u(k)]), eq. (24).

    ``(..., n), (..., n), (..., m)`` → ``(..., n)`` with the member dimension leading when members > 1.

    The states may carry columns beside x, those of the member of
    :data:`~dhp_torch.dynamics.state.COLUMNS` that ``phase`` names (:attr:`columns`), which then says
    how the model steps (:meth:`forward`). A phase-aware model (harmonics h ≥ 1,
    :mod:`dhp_torch.variants.phase`) is x̂(k+1) = F̂([x(k), x(k−τ(k)), u(k), c(k)]) with the clock c(k) of
    frequency ``omega`` (learnt by the identification): it maps clocked states ``(..., n+2)`` (and u) to
    the clocked successor [x̂(k+1), R(ω) c(k)], the clock's step exact, never learnt.
    """

    def __init__(
        self,
        n: int,
        m: int,
        hidden: int = 8,
        bias: bool = True,
        init: float = 0.5,
        members: int = 1,
        phase: int = 0,
        omega: float | None = None,
    ) -> None:
        phase = integer(phase, ".phase", minimum=0)
        columns = columns_of(phase)
        super().__init__(2 * n + m + columns.width, hidden, n, bias, init, members, phase=phase)
        self.n, self.m, self.columns = n, m, columns
        self.omega = None if omega is None else _omegas(omega, self.members)

    def forward(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """x̂(k+1) of states ``(..., width)``, as :attr:`columns` steps them (the paper's F̂([x, x_del, u]))."""
        return self.columns.step(self, x, x_del, u)

    def network(self, X: torch.Tensor) -> torch.Tensor:
        """F̂(X) of eq. (23) at the model's inputs X ``(..., in_dim)``."""
        return super().forward(X)

    def spec(self) -> dict:
        return {**super().spec(), **self.columns.model_spec(self)}

    @classmethod
    def from_spec(cls, spec: dict) -> ModelNet:
        """The structure a :meth:`spec` describes (weights to be loaded)."""
        n, phase = spec["out_dim"], spec.get("phase", 0)
        m = spec["in_dim"] - 2 * n - columns_of(phase).width
        return cls(
            n,
            m,
            spec["hidden"],
            spec["bias"],
            members=spec.get("members", 1),
            phase=phase,
            omega=spec.get("omega"),
        )


class CriticNet(TanhNet):
    """λ̂ (DHP, out_dim = the input size, eq. (25)) or V̂ (HDP, out_dim = 1) of the critic's view.

    ``in_dim`` is what :mod:`dhp_torch.dynamics.state` gives it: n for x(k) (the paper), n(b+1) for the
    window.
    ``linear``: a linear part beside the tanh layer (:class:`TanhNet`; ``algo.critic.linear``).
    ``per_delay``: one linear part per delay of the training schedule (``delays``, its distinct values,
    given by the pipeline), so that λ̂(z, τ) is the costate of a plant whose delay stays τ: the critic
    of a controller trained for a delay range (``algo.critic.per_delay``, the member ``per_delay`` of
    :data:`~dhp_torch.models.parts.LINEAR_PARTS`).
    ``hidden_input``: ``window`` (the tanh layer reads all of the input) or ``delayed`` (a window
    critic with a linear part: the tanh layer reads [x(k), x(k−τ(k))] only, ``n`` the state size,
    given by the pipeline; :class:`TanhNet`'s ``delayed_n``).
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
        phase: int = 0,
        hidden_input: str = "window",
        n: int | None = None,
    ) -> None:
        delays = _per_delay(per_delay, delays)
        delayed_n = _hidden_input(hidden_input, n)
        super().__init__(in_dim, hidden, out_dim, bias, init, members, linear, delays, phase, delayed_n)


class ActionNet(TanhNet):
    """û(k) = F̂(X), eq. (27): X = [x(k), x(k−τ(k))] (the paper) or the window z(k); ``m`` outputs.

    ``phase``: X ends with the clock c(k), and the action has a linear part scheduled on θ
    (:class:`TanhNet`): a gain K(θ) of ``phase`` harmonics beside the tanh layer, û(0, θ) = 0.

    ``per_delay`` (with ``linear`` or ``phase``): one linear part per delay of the training schedule
    (``delays``, given by the pipeline), û(X, τ) = K_τᵀ X + (tanh layer, shared): a gain scheduled on
    the delay τ(k), which the controller then reads at run time (``algo.action.per_delay``)."""

    def __init__(
        self,
        in_dim: int,
        m: int,
        hidden: int = 8,
        bias: bool = True,
        init: float = 0.5,
        members: int = 1,
        phase: int = 0,
        linear: bool = False,
        per_delay: bool = False,
        delays: Sequence[int] | None = None,
    ) -> None:
        delays = _per_delay(per_delay, delays)
        super().__init__(in_dim, hidden, m, bias, init, members, linear, delays, phase)
        self.m = m
