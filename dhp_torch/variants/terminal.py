"""The dual-mode controller: a trained action away from the origin, a local law of its model near it.

``controller=dual_mode controller.run_dir=… controller.weight=c controller.radius=r``. Near the origin
the plant is its linearisation, and the J-optimal law of a linear delay system reads the whole window
z(k) = [x(k), …, x(k−τ)]; the paper's action reads x(k) and x(k−τ) only. So, while the window is small,

    ‖z(k) / box_x‖∞ < r,

the controller solves eq. (28) with the critic replaced by the quadratic value of the local LQR:

    u(k) = argmin_u  uᵀRu + ẑ(k+1)ᵀ P_c ẑ(k+1),   ẑ(k+1) = [x̂(k+1), x(k), …, x(k−τ+1)],

x̂(k+1) the run's identified model (nonlinear), P_c the Riccati solution of the LQR of that model's
linearisation at the origin on z (state weight c·Q − γ²I, as :class:`~dhp_torch.algorithms.classical.
AugmentedLQR` designs it for the plant's nominal part). On a linear model it is that LQR, u = −K_c z.
c = 1 is the locally J-optimal law; c > 1 a faster one (a shorter tail at a small price in J). Elsewhere
it plays the trained action. The law knows what the training knew (its samples, through the model)
and reads τ + 1 states at run time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.algorithms.classical import augment
from dhp_torch.config import ConfigError, integer, number
from dhp_torch.core.constants import DTYPE
from dhp_torch.dynamics.delays import ConstantDelay, DelaySchedule
from dhp_torch.models.networks import ModelNet
from dhp_torch.plants import Plant
from dhp_torch.runs.checkpoint import NETWORKS_FILE, NetworkController, trained_run


def linearisation(model: ModelNet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per member, (∂x̂(k+1)/∂x(k), ∂x̂(k+1)/∂x(k−τ), ∂x̂(k+1)/∂u(k)) at the origin: ``(E, n, n)``,
    ``(E, n, n)``, ``(E, n, m)``, by autograd through the model network."""
    E, n, m = model.members, model.n, model.m
    x0 = torch.zeros(E, 1, n, dtype=DTYPE)
    u0 = torch.zeros(E, 1, m, dtype=DTYPE)
    jac = torch.autograd.functional.jacobian(model, (x0, x0, u0))
    members = torch.arange(E)
    return tuple(J[members, 0, :, members, 0].numpy() for J in jac)  # member j's rows depend on j only


def local_value(
    plant: Plant, model: ModelNet, tau: int, weight: float
) -> tuple[torch.Tensor, torch.Tensor, list[bool]]:
    """Per member, (P_c, K_c) of the LQR of the model's linearisation on z, ``(E, N, N)``, ``(E, m, N)``,
    and whether that LQR exists. A member whose linearisation has none (a model that is not
    stabilisable at the origin, as a diverged training's can be) gets zeros and plays its trained
    action everywhere."""
    import control  # python-control only where an LQR is designed

    n, m = plant.n, plant.m
    N = n * (tau + 1)
    Qz = np.zeros((N, N))
    Qz[:n, :n] = weight * plant.Q.numpy() - plant.gamma2 * np.eye(n)
    Ps, Ks, found = [], [], []
    for A, Ad, B in zip(*linearisation(model), strict=True):
        Phi, Gamma = augment(A, Ad, B, tau)
        try:
            K, P, _ = control.dlqr(Phi, Gamma, Qz, plant.R.numpy())
            ok = bool(np.isfinite(K).all() and np.isfinite(P).all())
        except (ValueError, np.linalg.LinAlgError):
            ok = False
        Ps.append(np.asarray(P) if ok else np.zeros((N, N)))
        Ks.append(np.asarray(K) if ok else np.zeros((m, N)))
        found.append(ok)
    return torch.as_tensor(np.stack(Ps), dtype=DTYPE), torch.as_tensor(np.stack(Ks), dtype=DTYPE), found


class DualMode(Controller):
    """The local law above while ‖z(k)/box_x‖∞ < ``radius``, the trained action otherwise.

    The batch is member-major like :class:`~dhp_torch.runs.checkpoint.NetworkController`'s: rows j·B … (j+1)·B
    − 1
    are member j's histories, played with member j's model and P_c. The local u is found by
    ``newton_steps`` Newton steps from −K_c z (exact on a linear model) and kept in ±``box_u``, the
    input box the model was identified in. A member whose model has no local LQR plays its trained
    action everywhere (``info()["local_law"]`` says which).
    """

    name = "dual_mode"

    def __init__(
        self,
        trained: NetworkController,
        model: ModelNet,
        plant: Plant,
        tau: int,
        weight: float,
        radius: float,
        newton_steps: int = 4,
    ) -> None:
        self.trained, self.model, self.tau, self.radius = trained, model, tau, radius
        self.weight, self.newton_steps = weight, newton_steps
        self.P, self.K, self.found = local_value(plant, model, tau, weight)
        self.R, self.box_x, self.box_u = plant.R, plant.box_x, plant.box_u
        self.history_len = max(tau, trained.history_len)
        self.members = trained.members

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        u = self.trained(k, x_del, window[:, : self.trained.history_len + 1])
        z = window[:, : self.tau + 1]
        near = (z.abs() / self.box_x).amax((-1, -2)) < self.radius
        near &= torch.tensor(self.found).repeat_interleave(z.shape[0] // self.members)
        if not bool(near.any()):
            return u
        return torch.where(near.unsqueeze(-1), self.local(z), u)

    def local(self, z: torch.Tensor) -> torch.Tensor:
        """argmin_u uᵀRu + ẑ(k+1)ᵀ P_c ẑ(k+1) at every window ``z`` ``(E·B, τ+1, n)``."""
        E = self.model.members
        z = z.unflatten(0, (E, -1))  # (E, B, τ+1, n)
        x, x_del, older = z[:, :, 0], z[:, :, self.tau], z[:, :, : self.tau].flatten(-2)
        u = _in_box(-torch.einsum("emN,ebN->ebm", self.K, z.flatten(-2)), self.box_u)  # even for 0 steps
        m = u.shape[-1]
        for _ in range(self.newton_steps):
            u = u.detach().requires_grad_(True)
            with torch.enable_grad():
                z_next = torch.cat((self.model(x, x_del, u), older), dim=-1)
                value = ((u @ self.R) * u).sum(-1) + torch.einsum("ebi,eij,ebj->eb", z_next, self.P, z_next)
                (g,) = torch.autograd.grad(value.sum(), u, create_graph=True)
                rows = [torch.autograd.grad(g[..., i].sum(), u, retain_graph=i < m - 1)[0] for i in range(m)]
            H = torch.stack(rows, dim=-2).detach()
            step = torch.linalg.solve(
                H + 1e-9 * torch.eye(m, dtype=H.dtype), g.detach().unsqueeze(-1)
            ).squeeze(-1)
            step = torch.where(torch.isfinite(step).all(-1, keepdim=True), step, 0.0)  # a singular H: stay
            u = _in_box(u.detach() - step, self.box_u)
        return u.flatten(0, 1)

    def info(self) -> dict:
        info = {"tau": self.tau, "weight": self.weight, "radius": self.radius, "K": self.K.tolist()}
        return info if all(self.found) else {**info, "local_law": self.found}


def _in_box(u: torch.Tensor, box_u: torch.Tensor) -> torch.Tensor:
    """u clipped to ±``box_u``, the input box the model was identified in."""
    return torch.maximum(torch.minimum(u, box_u), -box_u)


@dataclass(frozen=True)
class DualModeSettings:
    """``controller.{weight, radius, newton_steps}`` (evaluate app) or ``eval.dual_mode.*`` (train app)."""

    weight: float = 1.0
    radius: float = 0.3
    newton_steps: int = 4

    @classmethod
    def from_config(cls, cfg: Mapping | None, key: str) -> DualModeSettings | None:
        """The checked settings of ``cfg`` (keys named ``key.weight`` …); ``None`` for ``None``."""
        if cfg is None:
            return None
        if not isinstance(cfg, Mapping):
            raise ConfigError(key, f"a mapping of weight, radius, newton_steps, or null; got {cfg!r}")
        unknown = sorted(set(cfg) - {f.name for f in fields(cls)})
        if unknown:
            raise ConfigError(f"{key}.{unknown[0]}", "not a setting; allowed: weight, radius, newton_steps")
        return cls(
            weight=number(cfg.get("weight", cls.weight), f"{key}.weight", minimum=1.0),
            radius=number(cfg.get("radius", cls.radius), f"{key}.radius", minimum=0.0),
            newton_steps=integer(cfg.get("newton_steps", cls.newton_steps), f"{key}.newton_steps", minimum=0),
        )


def check_dual_mode(
    delay: DelaySchedule | None, phase: int, reads_delay: bool, delay_key: str, key: str
) -> int:
    """τ of the local law: the evaluation delay must be constant with τ ≥ 1, the controller neither
    phase-aware (the local model reads no clock) nor one that ``reads_delay``, scheduled on τ(k) (one
    local law, not one per τ)."""
    if not isinstance(delay, ConstantDelay) or delay.tau < 1:
        got = "none" if delay is None else delay.label()
        raise ConfigError(
            delay_key,
            f"the dual-mode law needs a constant delay τ ≥ 1 (its local law is that τ's LQR); got {got}",
        )
    if phase:
        raise ConfigError(key, "not for a phase-aware run (algo.phase): the local law's model reads no clock")
    if reads_delay:
        raise ConfigError(
            key, "not for an action scheduled on the delay (algo.action.per_delay): no local law per τ"
        )
    return delay.tau


def dual_mode(
    trained: NetworkController, model: ModelNet, plant: Plant, tau: int, settings: DualModeSettings
) -> DualMode:
    """:class:`DualMode` of a trained controller and its identified model (a model ensemble of
    ``algo.uncertainty=ensemble`` is called, and so linearised, as its nominal network)."""
    return DualMode(trained, model, plant, tau, settings.weight, settings.radius, settings.newton_steps)


def dual_mode_controller(
    plant: Plant,
    delay: DelaySchedule | None = None,
    run_dir: str | None = None,
    weight: float = DualModeSettings.weight,
    radius: float = DualModeSettings.radius,
    newton_steps: int = DualModeSettings.newton_steps,
) -> DualMode:
    """``controller=dual_mode``: :class:`DualMode` of a training run directory, its settings checked."""
    settings = DualModeSettings.from_config(
        {"weight": weight, "radius": radius, "newton_steps": newton_steps}, "controller"
    )
    trained, nets = trained_run(plant, delay, run_dir)
    tau = check_dual_mode(delay, trained.view.phase, trained.reads_delay, "delay", "controller.run_dir")
    if "model" not in nets:
        raise ConfigError("controller.run_dir", f"{Path(run_dir) / NETWORKS_FILE} holds no model network")
    return dual_mode(trained, nets["model"], plant, tau, settings)
