"""The frozen model network as a plant, x(k+1) = x̂(k+1): where V_i(x0) is rolled out on the model."""

from __future__ import annotations

import copy

import torch

from dhp_torch.dynamics.clock import at_steps
from dhp_torch.models.networks import ModelNet
from dhp_torch.plants.base import Plant

COPIED = ("n", "m", "dt", "x0", "Q", "R", "gamma2", "horizon", "history", "box_x", "box_u")
"""What the model plant takes from the true plant: the cost, the horizon, φ and the box, never its
dynamics (A, B, F(k), f …), which the controller does not know."""


class ModelPlant(Plant):
    """x(k+1) = model(x(k), x(k−τ(k)), u(k)); cost, horizon and φ are those of ``plant``.

    Shapes as for every plant: ``(batch, n), (batch, n), (batch, m), (batch,)`` → ``(batch, n)``.
    A model with several members takes the batch as ``members × histories`` (member-major).
    """

    def __init__(self, model: ModelNet, plant: Plant) -> None:  # no validation: plant is valid
        for name in COPIED:
            setattr(self, name, getattr(plant, name))
        self.name = f"model of {plant.name}"
        self.model = model

    def select(self, index: list[int]) -> ModelPlant:
        """The model plant of the model's members ``index`` (a copy; the batch member-major as before)."""
        plant = copy.copy(self)
        plant.model = self.model.select(index)
        return plant

    def step(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        E = self.model.members
        x = self.model.columns.model_states(self.model, x, k)  # with the columns the model reads
        with torch.no_grad():
            if E == 1:
                return self.model(x, x_del, u)[..., : self.n]
            split = lambda t: t.reshape(E, -1, t.shape[-1])  # noqa: E731
            return self.model(split(x), split(x_del), split(u)).flatten(0, 1)[..., : self.n]

    def linear_at(self, k: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """A phase-aware model's Jacobians at the origin at each step ``k`` ``(N,)`` (member 0):
        (∂x̂/∂x, ∂x̂/∂x_del, ∂x̂/∂u), each ``(N, n, ·)``, by n backward passes over the batch of steps."""
        N, n, m = k.shape[0], self.n, self.m
        x = torch.zeros(N, n, dtype=torch.float64, requires_grad=True)
        x_del = torch.zeros(N, n, dtype=torch.float64, requires_grad=True)
        u = torch.zeros(N, m, dtype=torch.float64, requires_grad=True)
        model = self.model.member(0) if self.model.members > 1 else self.model
        with torch.enable_grad():
            clocked = torch.cat((x, at_steps(model.omega[0], k)), dim=-1)
            out = model(clocked, x_del, u)[..., :n]
            rows = [
                torch.autograd.grad(out[:, i].sum(), (x, x_del, u), retain_graph=i < n - 1) for i in range(n)
            ]
        return tuple(torch.stack([r[a] for r in rows], dim=1) for a in range(3))

    def nominal_linear(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The model's Jacobians at the origin, (∂x̂/∂x, ∂x̂/∂x_del, ∂x̂/∂u) (member 0); a phase-aware
        model has one per step instead (:meth:`linear_at`): its loop is not time-invariant."""
        self.model.columns.check_linear(self.model)
        zeros = (torch.zeros(self.n, dtype=torch.float64),) * 2 + (torch.zeros(self.m, dtype=torch.float64),)
        J = torch.autograd.functional.jacobian(
            lambda x, xd, u: self.model(x[None], xd[None], u[None]).reshape(-1, self.n)[0], zeros
        )
        return J[0], J[1], J[2]
