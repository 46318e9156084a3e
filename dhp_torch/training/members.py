"""Member bookkeeping of the iteration: statuses, the best verified iterate, the resume state.

The loop of Algorithm 1 (:class:`~dhp_torch.training.trainer.ADPTrainer`) fits and measures; this module
decides what its rows mean for each member (running, converged, diverged, …; :data:`STATUSES`),
keeps a copy of each member's best verified networks (:mod:`dhp_torch.training.verify`), and writes what a
resumed run needs to go on as if it had never stopped, and the records of training.json.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field

import torch

from dhp_torch.core.constants import DIVERGENCE_LIMIT
from dhp_torch.core.verdict import ensemble_verdict
from dhp_torch.models.networks import ActionNet, CriticNet
from dhp_torch.training.verify import VerifySettings

STATUSES = (
    "running",
    "converged",
    "unstable_on_model",
    "unverified",
    "stopped_at_i_max",
    "diverged",
    "interrupted",
)
"""How a member's iteration ended. ``converged``: the critic change fell below ε *and* that iterate's
controller passed the verification on the model (:mod:`dhp_torch.training.verify`); ``unstable_on_model``: the
critic stopped changing but its controller fails the verification; ``unverified``: the critic stopped
changing with the verification switched off; ``stopped_at_i_max``, ``diverged``, ``interrupted``."""
EXPLOSION = 1e3
"""A member whose V_i(x0) on the model grows beyond this many times its first value has diverged."""


@dataclass
class IterationLog:
    """What one iteration reports for one member (a row of training.json)."""

    i: int
    change: float
    relative_change: float
    critic_loss: float
    action_loss: float
    V_model: float | None
    V_true: float | None  # the diagnostic trainer.true_rollout only (an oracle), else None
    V_critic: float | None = None
    states_used: float | None = None
    seconds: float = 0.0
    verified: bool | None = None
    settled: int | None = None
    u_max_ratio: float | None = None
    V_verify: float | None = None


@dataclass
class MemberResult:
    """One member's iterations and outcome; ``seed`` is the member's seed."""

    seed: int | None = None
    iterations: list[IterationLog] = field(default_factory=list)
    status: str = "running"
    reason: str = ""
    kept: int | None = None
    """The iteration whose networks the member ends with: its verified iterate of least model cost
    (:mod:`dhp_torch.training.verify`), else the last."""
    verification: dict | None = None
    """The kept iterate's :class:`~dhp_torch.training.verify.Verification` (``None`` if never verified)."""

    @property
    def verified(self) -> bool:
        return bool(self.verification and self.verification.get("verified"))

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"


@dataclass
class TrainingResult:
    """Every member's result; the plain-run attributes read member 0."""

    members: list[MemberResult]
    seconds: float = 0.0

    iterations = property(lambda self: self.members[0].iterations)
    status = property(lambda self: self.members[0].status)
    reason = property(lambda self: self.members[0].reason)
    converged = property(lambda self: self.members[0].converged)
    diverged = property(lambda self: self.members[0].diverged)


class MemberBook:
    """Every member's record and best verified iterate, beside the loop that fits them.

    Parameters
    ----------
    action, critic
        The networks being trained (``members`` leading entries); the book copies them.
    seeds
        The members' seeds, for the record (``None``: unnamed).
    verify
        The verification settings: whether iterates are checked and which verified one is kept.
    patience
        How many iterations in a row a member's V_i(x0) on the model may explode before it has
        diverged (``trainer.patience``; 1: the first such iterate stops it).
    """

    def __init__(
        self,
        action: ActionNet,
        critic: CriticNet,
        seeds: list[int | None],
        verify: VerifySettings,
        patience: int = 1,
    ) -> None:
        self.members = critic.members
        self.verify, self.patience = verify, patience
        self.exploded = [0] * self.members  # per member: iterations in a row whose V_i(x0) exploded
        self.result = TrainingResult([MemberResult(seed) for seed in seeds])
        self.first_V: list[float | None] = [None] * self.members
        E = self.members  # no verified iterate yet: per member its model cost (inf), iteration, check
        self.best_V = [math.inf] * E
        self.best_i: list[int | None] = [None] * E
        self.best_check: list[dict | None] = [None] * E
        self.best_action = copy.deepcopy(action).requires_grad_(False)
        self.best_critic = copy.deepcopy(critic).requires_grad_(False)

    @property
    def active(self) -> torch.Tensor:
        """``(members,)``: the members still iterating."""
        return torch.tensor([m.status == "running" for m in self.result.members])

    def keep(self, j: int, i: int, check, action: ActionNet, critic: CriticNet) -> None:
        """Iterate i is member j's best verified one so far: keep a copy of its networks."""
        index = torch.tensor([j])
        self.best_action.assign(index, action.select(index))
        self.best_critic.assign(index, critic.select(index))
        self.best_V[j], self.best_i[j], self.best_check[j] = check.V_mean, i, check.as_dict()

    def judge(
        self, j: int, row: IterationLog, check, small: bool, action: ActionNet, critic: CriticNet
    ) -> None:
        """Member j's status after its iteration ``row``: diverged, a kept verified iterate, converged.

        ``check``: the verification of its controller (``None`` when off or at i = 0); ``small``: its
        critic change is below ε.
        """
        member, i = self.result.members[j], row.i
        reason = self.diverged(row, j)
        if reason:
            member.status, member.reason = "diverged", reason
            return
        if check is not None and check.verified:
            if check.V_mean < self.best_V[j] or self.verify.keep == "last":
                self.keep(j, i, check, action, critic)
        # at i = 0 the action network has not been fitted (u_0 = 0): nothing has converged yet
        if i > 0 and small:
            if check is None:
                member.status = "unverified"
                member.reason = (
                    "the critic stopped changing; its controller was not verified (verify.enabled=false)"
                )
            elif check.verified:
                member.status = "converged"
            else:
                member.status = "unstable_on_model"
                member.reason = (
                    f"the critic stopped changing at iteration {i}, but its controller fails "
                    f"on the model: {check.reason}"
                )

    def exploding(self, t: torch.Tensor, what: str, idx: torch.Tensor) -> torch.Tensor:
        """Members ``idx`` whose ``t`` (their rows) is non-finite or beyond the divergence limit have
        diverged and stop; returns which of ``idx`` are still running."""
        bad = ~(torch.isfinite(t) & (t.abs() <= DIVERGENCE_LIMIT)).flatten(1).all(-1)
        for row in torch.nonzero(bad).flatten().tolist():
            member = self.result.members[int(idx[row])]
            if member.status == "running":
                at = len(member.iterations)
                member.status = "diverged"
                member.reason = f"exploding {what} (> {DIVERGENCE_LIMIT:g} or non-finite) at iteration {at}"
        if bad.any():
            t.nan_to_num_(0.0, 0.0, 0.0)  # a diverged member's values must not reach the others' sums
        return torch.tensor([self.result.members[int(j)].status == "running" for j in idx])

    def diverged(self, row: IterationLog, j: int) -> str:
        """Why member j diverged at this row ('' if not); the open loop u_0 = 0 of i = 0 may explode.

        A non-finite loss or change stops it at once. An exploding V_i(x0) on the model (its rollout's
        state beyond the divergence limit, or V beyond :data:`EXPLOSION` × its first value) stops it
        once it has lasted :attr:`patience` iterations in a row: that is the controller of one iterate
        failing, and the critic it came from may still be sound (the next iterate's controller may
        settle again)."""
        if row.i == 0:
            return ""
        if row.V_model is not None:  # (an exploded rollout is judged below, with the patience)
            for name in ("critic_loss", "action_loss", "change"):
                if not math.isfinite(getattr(row, name)):
                    return f"non-finite {name.replace('_', ' ')} at iteration {row.i}"
        why = self.explosion(row, j)
        self.exploded[j] = self.exploded[j] + 1 if why else 0
        if not why or self.exploded[j] < self.patience:
            return ""
        return why if self.patience == 1 else f"{why}, for {self.exploded[j]} iterations in a row"

    def explosion(self, row: IterationLog, j: int) -> str:
        """How member j's V_i(x0) on the model exploded at this row ('' if it did not); the first
        finite V_i(x0) is the scale."""
        if row.V_model is None:
            return (
                f"the state of the policy's rollout on the model exploded "
                f"(> {DIVERGENCE_LIMIT:g} or non-finite) at iteration {row.i}"
            )
        first_V = self.first_V
        if first_V[j] is None:
            first_V[j] = row.V_model
        elif abs(row.V_model) > EXPLOSION * max(abs(first_V[j]), 1e-3):
            return (
                f"V_i(x0) on the model exploded: {row.V_model:.3g} at iteration {row.i} against "
                f"{first_V[j]:.3g} at the first (more than {EXPLOSION:g}×)"
            )
        return ""

    def finish(self, action: ActionNet, critic: CriticNet, rollouts: int) -> None:
        """Every member ends with its best verified iterate, or its last when none was verified
        (``rollouts``: how many the verification runs, for the reason)."""
        for j, member in enumerate(self.result.members):
            last = member.iterations[-1] if member.iterations else None
            if self.best_i[j] is None:
                member.kept = None if last is None else last.i
                member.verification = None
                if self.verify.enabled and member.status == "stopped_at_i_max" and last is not None:
                    none = (
                        "no iterate's controller passed the verification on the model (the last: "
                        f"{last.settled}/{rollouts} rollouts settle)"
                    )
                    member.reason = f"{member.reason}; {none}" if member.reason else none
                continue
            index = torch.tensor([j])
            action.assign(index, self.best_action.select(index))
            critic.assign(index, self.best_critic.select(index))
            member.kept, member.verification = self.best_i[j], self.best_check[j]
            if last is not None and member.kept != last.i:
                which = "the verified one of least model cost"
                which = which if self.verify.keep == "best" else "the last verified one"
                note = f"kept iterate {member.kept}, {which}"
                member.reason = f"{member.reason}; {note}" if member.reason else note

    def state_dict(self) -> dict:
        """Every member's record, the first V_i(x0) and the best verified iterates (for resume.pt)."""
        return {
            "members": [
                {**dataclasses.asdict(m), "status": "running" if m.status == "interrupted" else m.status}
                for m in self.result.members
            ],
            "first_V": list(self.first_V),
            "exploded": list(self.exploded),
            "seconds": self.result.seconds,
            "best": {
                "V": list(self.best_V),
                "i": list(self.best_i),
                "check": list(self.best_check),
                "action": self.best_action.state_dict(),
                "critic": self.best_critic.state_dict(),
            },
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore the part of a resume.pt that :meth:`state_dict` wrote."""
        self.result.members = [
            MemberResult(
                m["seed"],
                [IterationLog(**row) for row in m["iterations"]],
                m["status"],
                m["reason"],
                m.get("kept"),
                m.get("verification"),
            )
            for m in state["members"]
        ]
        self.first_V = list(state["first_V"])
        self.exploded = list(state.get("exploded", [0] * self.members))  # absent in older resume.pt
        if "best" in state:  # resume.pt files written before the verification stage lack it
            best = state["best"]
            self.best_V, self.best_i, self.best_check = list(best["V"]), list(best["i"]), list(best["check"])
            self.best_action.load_state_dict(best["action"])
            self.best_critic.load_state_dict(best["critic"])

    def member_summary(self, j: int) -> dict:
        """One member's record: how the iteration ended, the kept iterate, its verification, V_i(x0)."""
        m = self.result.members[j]
        last = m.iterations[-1] if m.iterations else None
        kept = next((it for it in m.iterations if it.i == m.kept), last)
        return {
            "seed": m.seed,
            "iterations": len(m.iterations),
            "status": m.status,
            "converged": m.converged,
            "diverged": m.diverged,
            "reason": m.reason,
            "verified": m.verified,
            "kept_iteration": m.kept,
            "verification": m.verification,
            "final_change": None if last is None else last.change,
            "final_relative_change": None if last is None else last.relative_change,
            "V_model": None if kept is None else kept.V_model,
            "V_true": None if kept is None else kept.V_true,
            "history": [vars(it) for it in m.iterations],
        }

    def summary(self, out: dict) -> dict:
        """training.json after the header ``out``: a plain run's record at the top; an ensemble's
        verdict at the top (:func:`~dhp_torch.core.verdict.ensemble_verdict`: ``status``, ``verdict``, the
        counts) and every member's record under ``members``."""
        if self.members == 1:
            return {**out, **self.member_summary(0)}
        members = [self.member_summary(j) for j in range(self.members)]
        verdict = ensemble_verdict(members)
        return {
            **out,
            "status": verdict["status"],
            "verdict": verdict["text"],
            "converged": verdict["converged"] == self.members,
            "diverged": all(m["diverged"] for m in members),
            "verified": verdict["verified"] == self.members,
            "counts": verdict["counts"],
            "runs": self.members,
            "iterations": max(m["iterations"] for m in members),
            "reason": "; ".join(f"seed {m['seed']}: {m['reason']}" for m in members if m["reason"]),
            "members": members,
        }
