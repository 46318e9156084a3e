"""Where the iteration of Algorithm 1 starts: V_0 = 0 (the paper) or the identified model's LQR.

``algo.start=zero`` is Algorithm 1 as printed: V_0 = 0, so u_0 = 0 (eq. (8)) and the i-th iterate is
an i-step cost; a plant that settles in 60 steps then needs about as many iterations before its
controller is any good, and the later iterates may drift.

``algo.start=lqr`` starts from the linear-quadratic solution of the identified model instead: each
member's model network is linearised at the origin (its Jacobians ∂x̂/∂x, ∂x̂/∂x(k−τ), ∂x̂/∂u at 0:
the samples only, never the plant's matrices), the delay-augmented LQR of that linear model is solved
at the window's delay b (:class:`~dhp_torch.algorithms.classical.AugmentedLQR`), and before iteration 0

- the action's linear part holds −K, u_0(z) = −K z;
- the critic's linear part holds the costate of the LQR's value of eq. (2),
  λ̂_0(z) = 2(P − γ²S) z with S the blocks of x(k−1) … x(k−b) (the window costate; the first n rows of
  it for the critic of ∂V/∂x(k));
- both tanh layers' output weights are 0, so the networks are exactly those linear maps.

For a linear-quadratic problem value iteration reaches the same fixed point from V_0 = 0 and from
this start (the known answer in tests/test_warm_start.py stays there); with the networks' fits that is
not guaranteed, and the plant suite measures what it does (docs/results.md). From this start the first
iterate is the model's LQR, and the iteration refines it for the nonlinearity, the uncertainty mode and
the delay schedule. It needs the window view with linear parts (``algo=dhp_window``; the
paper's critic of x(k) alone cannot hold 2Pz) and DHP's critic.
"""

from __future__ import annotations

import numpy as np
import torch

from dhp_torch.algorithms.classical import AugmentedLQR
from dhp_torch.config import ConfigError
from dhp_torch.models.networks import ActionNet, CriticNet
from dhp_torch.plants import Plant
from dhp_torch.plants.model import ModelPlant

STARTS = ("zero", "lqr")
"""``algo.start``: V_0 = 0 (Algorithm 1 as printed), or the identified model's LQR."""


def check_start(start: str, algorithm, critic_linear: bool, action_linear: bool) -> str:
    """``algo.start`` checked against the algorithm and its networks (one line naming what is missing)."""
    if start not in STARTS:
        raise ConfigError("algo.start", f"unknown option {start!r}; allowed: {', '.join(STARTS)}")
    if start == "zero":
        return start
    view = algorithm.view
    problem = None
    if view.kind != "window":
        problem = "needs the window view (algo.state=window): a critic of x(k) alone cannot hold 2Pz"
    elif algorithm.name != "dhp":
        problem = f"is DHP's (a critic of λ = ∂V/∂z); algo {algorithm.name} has a critic of V"
    elif not (critic_linear and action_linear):
        problem = "needs linear parts in critic and action (algo.critic.linear, algo.action.linear true)"
    else:
        problem = view.reads.lqr_start() or view.columns.lqr_start(view)
    if problem:
        raise ConfigError("algo.start", f"lqr {problem}")
    return start


def model_lqr(model: torch.nn.Module, plant: Plant, b: int) -> AugmentedLQR:
    """The delay-augmented LQR (at delay b) of one member's model network linearised at the origin."""
    return AugmentedLQR(ModelPlant(model, plant), tau=b)


def lqr_start(
    model: torch.nn.Module, plant: Plant, b: int, critic: CriticNet, action: ActionNet
) -> list[dict]:
    """Set every member's critic and action to its model's LQR (see the module); the record per member.

    ``critic`` outputs n(b+1) (∂V/∂z) or n (∂V/∂x(k)); ``action`` reads z = [x(k), …, x(k−b)]. A member
    whose linearised model has no stabilising LQR (not stabilisable) keeps V_0 = 0 and says so.
    """
    n = plant.n
    records = []
    for j in range(critic.members):
        member = model.member(j) if model.members > 1 else model
        try:
            lqr = model_lqr(member, plant, b)
        except (ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
            records.append({"start": "zero", "reason": f"the model's LQR failed: {exc}"})
            continue
        S = torch.zeros_like(lqr.P)
        S[n:, n:] = torch.eye(n * b, dtype=lqr.P.dtype)
        N = 2 * (lqr.P - plant.gamma2 * S)  # λ_0(z) = N z, symmetric
        with torch.no_grad():
            critic.l[j] = N[:, : critic.out_dim]  # z @ N[:, :out]: the window costate or its x(k) block
            critic.w[j] = 0.0
            action.l[j] = -lqr.K.T
            action.w[j] = 0.0
        Phi_cl = lqr.Phi - lqr.Gamma @ lqr.K.numpy()
        radius = float(np.abs(np.linalg.eigvals(Phi_cl)).max())
        records.append({"start": "lqr", "model_spectral_radius": radius, "K": lqr.K.tolist()})
    return records
