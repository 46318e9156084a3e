"""The three networks of Section 4, F̂(X) = wᵀ tanh(vᵀX), eq. (23): model, critic, action.

Each is one tanh hidden layer with a linear output, initial weights uniform in [−init, init]
(the paper: 0.5). With ``bias=True`` the hidden layer has a bias (X augmented by a constant 1, as
is usual in ADP implementations) and the output is anchored, F̂(X) − F̂(0), so that

- û(0, 0) = 0 (admissibility, Section 2) and λ̂(0) = 0, V̂(0) = 0 hold exactly, by construction;
- the network can still represent even functions (V = xᵀPx, Example 2's f), which the bias-free
  form of eq. (23) cannot: wᵀ tanh(vᵀX) is odd in X.

``bias=False`` is exactly eq. (23) (anchoring is then a no-op). Shapes: ``(batch, in_dim)`` in,
``(batch, out_dim)`` out.
"""

from __future__ import annotations

import torch
from torch import nn

from dhp_torch import DTYPE


class TanhNet(nn.Module):
    """F̂(X) = wᵀ tanh(vᵀX + b) − wᵀ tanh(b), eq. (23) anchored at X = 0."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int, bias: bool = True, init: float = 0.5) -> None:
        super().__init__()
        self.in_dim, self.hidden, self.out_dim, self.bias = in_dim, hidden, out_dim, bias
        self.v = nn.Linear(in_dim, hidden, bias=bias, dtype=DTYPE)
        self.w = nn.Linear(hidden, out_dim, bias=False, dtype=DTYPE)
        for p in self.parameters():
            nn.init.uniform_(p, -init, init)

    def forward(self, X: torch.Tensor) -> torch.Tensor:
        h = torch.tanh(self.v(X))
        if self.bias:
            h = h - torch.tanh(self.v.bias)  # anchored before w, so F̂(0) = w·0 = 0 exactly
        return self.w(h)

    def spec(self) -> dict:
        """Constructor arguments, stored in checkpoints."""
        return {"in_dim": self.in_dim, "hidden": self.hidden, "out_dim": self.out_dim, "bias": self.bias}


class ModelNet(TanhNet):
    """x̂(k+1) = F̂([x(k), x(k−τ(k)), u(k)]), eq. (24).

    ``(batch, n), (batch, n), (batch, m)`` → ``(batch, n)``.
    """

    def __init__(self, n: int, m: int, hidden: int = 8, bias: bool = True, init: float = 0.5) -> None:
        super().__init__(2 * n + m, hidden, n, bias, init)
        self.n, self.m = n, m

    def forward(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        return super().forward(torch.cat((x, x_del, u), dim=-1))


class CriticNet(TanhNet):
    """λ̂(x(k)) (DHP, out_dim = n, eq. (25)) or V̂(x(k)) (HDP, out_dim = 1); ``(batch, n)`` in."""

    def __init__(self, n: int, out_dim: int, hidden: int = 8, bias: bool = True, init: float = 0.5) -> None:
        super().__init__(n, hidden, out_dim, bias, init)
        self.n = n


class ActionNet(TanhNet):
    """û(k) = F̂([x(k), x(k−τ(k))]), eq. (27); ``(batch, n), (batch, n)`` → ``(batch, m)``."""

    def __init__(self, n: int, m: int, hidden: int = 8, bias: bool = True, init: float = 0.5) -> None:
        super().__init__(2 * n, hidden, m, bias, init)
        self.n, self.m = n, m

    def forward(self, x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        return super().forward(torch.cat((x, x_del), dim=-1))
