"""Model network identification (Section 4.1): sample the true plant, fit x̂(k+1), freeze.

Sampling (documented in the README): x(k) and x(k−τ) independently uniform in the plant's
operating box [−box.x, box.x]ⁿ, u(k) uniform in [−box.u, box.u]ᵐ, and the step k uniform in
{0, …, k_max−1} so that F(k) (cos k, sin k, sin(k·dt)) sweeps its whole range. The model cannot
see k: it learns the uncertain plant "on average" (PAPER-NOTES).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields

import torch
from torch.utils.tensorboard import SummaryWriter

from dhp_torch import DTYPE
from dhp_torch.config import ConfigError, affordable, integer, number
from dhp_torch.errors import TrainingDivergedError
from dhp_torch.networks import ModelNet
from dhp_torch.plants import Plant

TAG_TRAIN = "model/train_loss"
TAG_VAL = "model/val_loss"


@dataclass
class Identification:
    """Summary of one identification, written to metrics.json under ``model``."""

    samples: int
    train_mse: float
    val_mse: float
    val_rel_rmse: float
    epochs: int
    seconds: float
    checkpoint: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def sample_transitions(
    plant: Plant, samples: int, k_max: int, generator: torch.Generator
) -> tuple[torch.Tensor, ...]:
    """``samples`` transitions (x, x_del, u, x_next) of the true plant from the operating box."""

    def box(half: torch.Tensor) -> torch.Tensor:
        return (2 * torch.rand(samples, half.numel(), generator=generator, dtype=DTYPE) - 1) * half

    x, x_del, u = box(plant.box_x), box(plant.box_x), box(plant.box_u)
    k = torch.randint(0, k_max, (samples,), generator=generator)
    with torch.no_grad():
        x_next = plant.step(x, x_del, u, k)
    return x, x_del, u, x_next


@dataclass
class IdentificationSettings:
    """The settings of the identification (``model.*`` but ``net`` and ``checkpoint``), checked when built.

    Attributes
    ----------
    samples
        Transitions of the true uncertain plant (Section 4.1: 10 000).
    val_fraction
        Share held out for the validation error, in (0, 1).
    epochs, batch_size, lr
        Adam epochs, minibatch size and learning rate (cosine-annealed to 1 % of it).
    k_max
        The step k of each sample is uniform in {0, …, k_max − 1}, so F(k) sweeps its range.
    """

    samples: int = 10_000
    val_fraction: float = 0.2
    epochs: int = 300
    batch_size: int = 500
    lr: float = 1e-2
    k_max: int = 10_000

    def __post_init__(self) -> None:
        self.samples = integer(self.samples, "model.samples", minimum=10)
        self.val_fraction = number(self.val_fraction, "model.val_fraction", 0.0, strict=True)
        if self.val_fraction >= 1:
            raise ConfigError("model.val_fraction", f"must be in (0, 1), got {self.val_fraction}")
        self.epochs = integer(self.epochs, "model.epochs", minimum=1)
        self.batch_size = integer(self.batch_size, "model.batch_size", minimum=1)
        self.lr = number(self.lr, "model.lr", 0.0, strict=True)
        self.k_max = integer(self.k_max, "model.k_max", minimum=1)

    def check_memory(self, plant: Plant) -> None:
        """The samples (x, x(k−τ), u, x(k+1)) and their minibatch copies fit in memory."""
        affordable(self.samples * (3 * plant.n + plant.m) * 3, "model.samples", "the identification data")

    @classmethod
    def from_config(cls, cfg: Mapping) -> IdentificationSettings:
        """From a ``model:`` config without ``net`` and ``checkpoint``; an unknown key names itself."""
        names = [f.name for f in fields(cls)]
        for key in cfg:
            if key not in names:
                raise ConfigError(
                    f"model.{key}",
                    f"is not a setting of the identification; allowed: net, checkpoint, {', '.join(names)}",
                )
        return cls(**dict(cfg))


def identify_model(
    plant: Plant,
    net: ModelNet,
    generator: torch.Generator,
    settings: IdentificationSettings | None = None,
    writer: SummaryWriter | None = None,
    progress=None,
) -> Identification:
    """Fit ``net`` to sampled transitions with Adam (MSE), keep the best-on-validation weights, freeze."""
    s = settings or IdentificationSettings()
    samples, val_fraction, epochs, batch_size, lr, k_max = (
        s.samples,
        s.val_fraction,
        s.epochs,
        s.batch_size,
        s.lr,
        s.k_max,
    )
    s.check_memory(plant)
    start = time.perf_counter()
    x, x_del, u, x_next = sample_transitions(plant, samples, k_max, generator)
    n_val = max(1, round(val_fraction * samples))
    perm = torch.randperm(samples, generator=generator)
    val, tr = perm[:n_val], perm[n_val:]
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=lr * 0.01)

    def mse(idx: torch.Tensor) -> torch.Tensor:
        return ((net(x[idx], x_del[idx], u[idx]) - x_next[idx]) ** 2).mean()

    best = (float("inf"), None)
    for epoch in range(epochs):
        order = tr[torch.randperm(tr.numel(), generator=generator)]
        for batch in order.split(batch_size):
            opt.zero_grad()
            loss = mse(batch)
            loss.backward()
            opt.step()
        sched.step()
        with torch.no_grad():
            train_loss, val_loss = mse(tr).item(), mse(val).item()
        if not (math.isfinite(train_loss) and math.isfinite(val_loss)):
            raise TrainingDivergedError(f"model identification: non-finite loss at epoch {epoch}")
        if val_loss < best[0]:
            best = (val_loss, {k: v.clone() for k, v in net.state_dict().items()})
        if writer is not None:
            writer.add_scalar(TAG_TRAIN, train_loss, epoch)
            writer.add_scalar(TAG_VAL, val_loss, epoch)
        if progress is not None:
            progress.set_postfix(model_val=f"{val_loss:.2e}")
            progress.update(1)
    net.load_state_dict(best[1])
    net.requires_grad_(False)
    with torch.no_grad():
        train_mse, val_mse = mse(tr).item(), mse(val).item()
        rel = (mse(val) / (x_next[val] ** 2).mean()).sqrt().item()
    return Identification(
        samples=samples,
        train_mse=train_mse,
        val_mse=val_mse,
        val_rel_rmse=rel,
        epochs=epochs,
        seconds=time.perf_counter() - start,
    )
