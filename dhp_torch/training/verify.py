"""The verification stage: does a learned controller work on the model network it was trained on?

"The critic stopped changing" (‖critic_{i+1} − critic_i‖ < ε, Algorithm 1) says nothing about the
controller: a critic can settle on a fixed point whose greedy policy destabilises the model. This stage
checks the controller itself, on the identified model only (never the true plant, which a controller
designer does not have), under the training delay schedule (under each of its constant delays in turn
for ``delay=taus1_4``-style schedules, :class:`~dhp_torch.dynamics.delays.ConstantDelays`):

- closed-loop rollouts u(k) = û(k) of eq. (27) on x(k+1) = x̂(k+1) from the plant's initial history φ
  and from ``histories`` constant histories φ(s) = x0 drawn uniformly in the operating box (a fixed set
  per member seed, the same inside an ensemble as alone);
- per rollout: it *settles* (the metrics' criterion: from some step on ‖x(j)‖∞ ≤ 2 % of ‖x(0)‖∞ up to
  the horizon), it stays *inside* ``box_scale`` × the operating box, and the largest |u_l(k)| relative
  to the input box the model was identified on;
- its model cost: the mean J of eq. (2) over the set (``inf`` if a rollout diverged) and J from φ.

A controller is *verified* when at least ``min_settled`` of the *required* rollouts settle and stay
inside, and max |u| ≤ (1 + ``u_margin``) × the input box on them. The trainer keeps, per member, the
verified iterate of least model cost over the set (:class:`~dhp_torch.training.trainer.ADPTrainer`),
not the last.

The required rollouts (``require=reference``, the default) are the one from φ and those from which a
*reference* design settles the same model inside the box without leaving the training ``region``: the
sizing model's delay-augmented LQR (:func:`~dhp_torch.dynamics.operating_box.sizing_lqr`). A box sized
from a closed loop can hold corners from which no simple design settles the model (on a plant with a
second equilibrium, say); a controller is asked to do at least what that design does, not more. The
region is where the training fits its networks (``trainer.successor_scale`` × ``state_scale`` × the
box, 2× by default: a state whose successor leaves it is not fitted); a rollout the reference settles
only through states beyond it checks the model's and the networks' extrapolation, not the controller
they were fitted to be (``strong_bilinear_cubic``: from 9 of 33 histories the LQR passes 2-4× the
box, and seed 0's paper's view, within 1 % of J* on the plant, was refused there). Where the reference
settles every rollout, or there is none, every rollout is required, as with ``require=all``. The
reference is designed and rolled out once, at the first check in which a rollout fails or |u| exceeds
its bound (a controller that passes on every rollout never needs it), and the reason of a failed check
counts its rollouts beside the controller's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.config import affordable
from dhp_torch.config.settings.verify import VerifySettings
from dhp_torch.core.metrics import costs, settled
from dhp_torch.dynamics.delays import ConstantDelay, ConstantDelays, DelaySchedule
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.plants import Plant

VERIFY_STREAM = 0x5E7F1ED
"""Mixed into a member's seed for its verification histories, so they are not its training states."""

__all__ = ["Verification", "Verifier", "VerifySettings"]


@dataclass
class Verification:
    """What the verification found for one member's controller (JSON-ready by :meth:`as_dict`)."""

    verified: bool
    rollouts: int
    settled: int
    inside: int
    diverged: int
    u_max_ratio: float
    V_mean: float
    V_phi: float | None
    reason: str = ""
    reference_settled: int | None = None
    required: int | None = None

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["V_mean"] = None if not math.isfinite(self.V_mean) else self.V_mean
        out["u_max_ratio"] = None if not math.isfinite(self.u_max_ratio) else self.u_max_ratio
        return out


class Verifier:
    """Closed-loop checks of a controller on a model plant (:class:`~dhp_torch.plants.model.ModelPlant`).

    Parameters
    ----------
    model_plant
        The identified model as a plant (cost, φ, boxes and horizon of the true plant, never its
        dynamics); with ``members`` model members its batch is member-major.
    delay
        The training delay schedule.
    history_len
        Past states the controller reads beyond x(k) (its view's ``history_len``).
    seeds
        One per member: the seed its fixed set of histories is drawn from.
    settings
        :class:`VerifySettings`.
    reference
        Called once, at the first failed check (the model is identified by then): the reference
        controller whose rollouts the reason counts beside the controller's (``None``: none).
    region
        Half-widths ``(n,)`` of the training region: a rollout of the reference that leaves it is not
        required (``None``: no bound).
    """

    def __init__(
        self,
        model_plant: Plant,
        delay: DelaySchedule,
        history_len: int,
        seeds: Sequence[int | None],
        settings: VerifySettings | None = None,
        reference: Callable[[], Controller | None] | None = None,
        region: torch.Tensor | None = None,
    ) -> None:
        self.plant, self.delay = model_plant, delay
        self.region = region
        self.reference = reference
        self._reference_masks: torch.Tensor | None = None
        self.settings = s = settings or VerifySettings()
        self.members = E = len(seeds)
        n = model_plant.n
        L = max(delay.bound, history_len) + 1
        affordable(
            E * (s.histories + 1) * (model_plant.horizon + L) * n * 3,
            "verify.histories",
            "the verification rollouts",
        )
        phi = model_plant.initial_history(L - 1)  # (L, n)
        sets = []
        for j, seed in enumerate(seeds):
            g = torch.Generator().manual_seed(
                int(
                    np.random.SeedSequence([seed if seed is not None else j, VERIFY_STREAM]).generate_state(
                        1
                    )[0]
                )
            )
            x0 = (2 * torch.rand(s.histories, n, generator=g, dtype=phi.dtype) - 1) * model_plant.box_x
            sets.append(torch.cat((phi.unsqueeze(0), x0.unsqueeze(1).expand(s.histories, L, n))))
        self.phi = torch.stack(sets)  # (members, 1 + histories, L, n)
        self.box = s.box_scale * model_plant.box_x
        self.box_u = model_plant.box_u

    def schedules(self) -> list[DelaySchedule]:
        """The delays the rollouts run under: the training schedule, or each of the constant delays of
        a :class:`~dhp_torch.dynamics.delays.ConstantDelays` in turn (a controller for a delay range must work
        at every one of them, not under the blocks one horizon happens to see)."""
        if isinstance(self.delay, ConstantDelays):
            return [ConstantDelay(tau) for tau in self.delay.taus]
        return [self.delay]

    def check(
        self, controller: Controller, members: Sequence[int] | None = None
    ) -> list[Verification | None]:
        """Roll ``controller`` (``members`` members, member-major batch) out on the model; one result each.

        ``members``: judge only these (the running members of an ensemble); the others get ``None``.
        Only they are rolled out, each at a place in the batch of the same parity as its own
        (:func:`parity_batch`), so that its numbers are those of the whole batch to the last bit. Under
        several schedules (:meth:`schedules`) every history is rolled out under each, and the counts and
        the mean cost are over all those rollouts."""
        E = self.phi.shape[0]
        judged = list(range(E)) if members is None else [int(j) for j in members]
        x, u, x_del, diverged = self.rollouts(controller, judged)
        H1 = x.shape[1]
        inside, settles = self.criteria(x, diverged)
        # J of eq. (2) of every rollout at once (None: diverged)
        Q, R = self.plant.Q.cpu().numpy(), self.plant.R.cpu().numpy()
        J = costs(x.cpu().numpy(), u.cpu().numpy(), x_del.cpu().numpy(), Q, R, self.plant.gamma2)
        J_ok = torch.from_numpy(np.isfinite(J)) & ~diverged
        settled_in = settles & inside
        u_ratio = (u.abs() / self.box_u).nan_to_num(0.0).flatten(2).amax(-1)  # (E, H1), before any divergence
        s, out = self.settings, [None] * E
        for row, j in enumerate(judged):
            ok = int(settled_in[row].sum())
            ratio = float(u_ratio[row].max())
            V_mean = float(np.mean(J[row])) if bool(J_ok[row].all()) else math.inf
            reasons = []
            asks = ok < H1 or ratio > 1 + s.u_margin  # a controller that passes on every rollout never asks
            masks = self.reference_masks() if asks else None
            reference = None if masks is None else int(masks[j].sum())
            need = None if masks is None else self.required(masks[j])  # the rollouts that must settle
            if need is not None:
                ratio = float(u_ratio[row][need].max())
            required = None if need is None else int(need.sum())
            n_need = H1 if required is None else required
            ok_need = ok if need is None else int((settled_in[row] & need).sum())
            if ok_need < math.ceil(s.min_settled * n_need - 1e-9):
                n_gone = int(diverged[row].sum())
                reasons.append(
                    f"{ok}/{H1} rollouts on the model settle inside {s.box_scale:g}× the box"
                    + (f" ({n_gone} diverge)" if n_gone else "")
                    + ("" if reference is None else f"; the sizing model's LQR: {reference}/{H1}")
                    + ("" if n_need == H1 else f"; required: {ok_need}/{n_need} (φ, those it settles)")
                )
            if ratio > 1 + s.u_margin:
                reasons.append(f"max |u| is {ratio:.2f}× the input box (allowed {1 + s.u_margin:g}×)")
            out[j] = Verification(
                verified=not reasons,
                rollouts=H1,
                settled=ok,
                inside=int(inside[row].sum()),
                diverged=int(diverged[row].sum()),
                u_max_ratio=ratio,
                V_mean=V_mean,
                V_phi=float(J[row, 0]) if bool(J_ok[row, 0]) else None,  # φ under the (first) schedule
                reason="; ".join(reasons),
                reference_settled=reference,
                required=required,
            )
        return out

    def rollouts(self, controller: Controller, judged: Sequence[int]) -> tuple[torch.Tensor, ...]:
        """x, u, x(k−τ) and diverged of every history of the members ``judged`` under every schedule,
        ``(len(judged), H·schedules, …)``."""
        E, H = self.phi.shape[:2]
        plant, src, rows = self.plant, list(range(E)), list(judged)
        if len(judged) < E and hasattr(controller, "select") and hasattr(plant, "select"):
            src, rows = parity_batch(judged)
            plant, controller = plant.select(src), controller.select(src)
        xs, us, xds, gone = [], [], [], []
        for schedule in self.schedules():
            traj = simulate(plant, controller, schedule, phi=self.phi[src].flatten(0, 1))
            xs.append(traj.x.reshape(len(src), H, *traj.x.shape[1:])[rows])
            us.append(traj.u.reshape(len(src), H, *traj.u.shape[1:])[rows])
            xds.append(traj.x_del.reshape(len(src), H, *traj.x_del.shape[1:])[rows])
            gone.append(traj.diverged.reshape(len(src), H)[rows])
        return torch.cat(xs, 1), torch.cat(us, 1), torch.cat(xds, 1), torch.cat(gone, 1)

    def criteria(self, x: torch.Tensor, diverged: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Which rollouts stay inside ``box_scale`` × the box, and which settle (the metrics' t_s)."""
        inside = (torch.isfinite(x) & (x.abs() <= self.box)).flatten(2).all(-1) & ~diverged
        return inside, torch.from_numpy(settled(x.cpu().numpy())) & ~diverged

    def reference_masks(self) -> torch.Tensor | None:
        """Per member, which rollouts the reference design settles inside, ``(members, H·schedules)``
        bool (designed and rolled out once, then cached; ``None``: no reference)."""
        if self._reference_masks is None and self.reference is not None:
            controller, self.reference = self.reference(), None
            if controller is not None:
                with torch.random.fork_rng(), torch.no_grad():  # it draws nothing of the training's
                    x, _, _, diverged = self.rollouts(controller, list(range(self.phi.shape[0])))
                inside, settles = self.criteria(x, diverged)
                self._reference_masks = settles & inside
                if self.region is not None:
                    near = (x.abs() <= self.region).flatten(2).all(-1)
                    self._reference_masks &= near
        return self._reference_masks

    def required(self, settled_by_reference: torch.Tensor) -> torch.Tensor | None:
        """A member's required rollouts under ``require=reference``, from its row of
        :meth:`reference_masks`: φ's under every schedule and those the reference settles; ``None``
        (every one) under ``require=all``."""
        if self.settings.require == "all":
            return None
        need = settled_by_reference.clone()
        need[:: self.phi.shape[1]] = True  # φ under each schedule
        return need


def parity_batch(judged: Sequence[int]) -> tuple[list[int], list[int]]:
    """(the members to roll out, in order; where each of ``judged`` is among them): each judged member
    j at a place of j's parity, the member before it filling a gap.

    A batched matmul of this build's BLAS (MKL) can give member j's rows a different last bit at a
    place of the other parity (measured: 178 of 200 random subsets of 16 members, for some shapes);
    at a place of its own parity the rows were the whole batch's bit for bit in every case measured.
    The fillers are rolled out and not judged; ``judged`` may come in any order."""
    src, place = [], {}
    for j in sorted({int(j) for j in judged}):
        if len(src) % 2 != j % 2:
            src.append(j - 1)  # j − 1 ≥ len(src): every place so far is at most its member's index
        place[j] = len(src)
        src.append(j)
    return src, [place[int(j)] for j in judged]
