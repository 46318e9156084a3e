"""The frozen model network as a plant, x(k+1) = x̂(k+1): where V_i(x0) is rolled out on the model."""

from __future__ import annotations

import copy

import torch

from dhp_torch.networks import ModelNet
from dhp_torch.plants.base import Plant


class ModelPlant(Plant):
    """x(k+1) = model(x(k), x(k−τ(k)), u(k)); cost, horizon and φ are those of ``plant``.

    Shapes as for every plant: ``(batch, n), (batch, n), (batch, m), (batch,)`` → ``(batch, n)``.
    """

    def __init__(self, model: ModelNet, plant: Plant) -> None:  # no validation: plant is valid
        self.__dict__.update(copy.copy(plant.__dict__))
        self.name = f"model of {plant.name}"
        self.model = model

    def step(self, x: torch.Tensor, x_del: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.model(x, x_del, u)

    def nominal_linear(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The model's Jacobians at the origin, (∂x̂/∂x, ∂x̂/∂x_del, ∂x̂/∂u)."""
        zeros = (torch.zeros(self.n, dtype=torch.float64),) * 2 + (torch.zeros(self.m, dtype=torch.float64),)
        J = torch.autograd.functional.jacobian(
            lambda x, xd, u: self.model(x[None], xd[None], u[None])[0], zeros
        )
        return J[0], J[1], J[2]
