"""Algorithm 1 with its neural implementation: the critic/action iteration on a frozen model.

One loop serves DHP and HDP (:class:`~dhp_torch.algorithms.adp.ADPAlgorithm`) in either view of the
state (:mod:`dhp_torch.dynamics.state`), for an ensemble of members at once (the networks' leading dimension;
a plain run is one member). Iteration i:

1. the training states: box samples, or the states visited by rollouts of the current policy on the
   model under the training delay (eqs. (10), (13); :mod:`dhp_torch.dynamics.sampling`); at i = 0 the policy
   is
   u_0 = 0 (V_0 = 0, eq. (8)), later the action network as the previous iteration left it;
2. action: the per-state solutions u_i of eqs. (11), (28), u = −½R⁻¹(∂x̂(k+1)/∂u)ᵀλ̂_i(x̂(k+1)), by a
   few Newton steps, then the action network fitted to them (:mod:`dhp_torch.models.fits`);
3. critic: fitted to the algorithm's target built from λ̂_i / V̂_i and û (DHP: eq. (26), HDP: eq. (12)),
   giving critic_{i+1};
4. ‖critic_{i+1} − critic_i‖ on a fixed state set, V_i(x0) rolled out on the model, the losses go to
   the callbacks (:mod:`dhp_torch.training.callbacks`); a member stops when its change is below ε (converged),
   when it diverges, or at i_max; the others go on.

The loop never touches the true plant unless a user asks for the diagnostic ``trainer.true_rollout``:
then V_i(x0) is also rolled out on the true plant each iteration (an oracle a designer does not have),
logged as ``V_true`` and never used by any decision of the loop.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.algorithms.classical import ZeroController
from dhp_torch.config import affordable
from dhp_torch.config.settings.trainer import TrainerSettings
from dhp_torch.core.artifacts import atomic_write, write_json
from dhp_torch.core.errors import TrainingDivergedError
from dhp_torch.core.observers import TRAINING_FILE, Callback
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.operating_box import iteration_budget, sizing_lqr
from dhp_torch.dynamics.simulate import simulate
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, at_delay
from dhp_torch.plants import Plant
from dhp_torch.plants.model import ModelPlant
from dhp_torch.runs.checkpoint import NETWORKS_FILE, NetworkController, save_networks
from dhp_torch.runs.resume import RESUME_FILE
from dhp_torch.training.change import CriticChange
from dhp_torch.training.fit_step import FitStep, state_source, training_region
from dhp_torch.training.members import (  # noqa: F401  (re-exported: the records had their home here)
    EXPLOSION,
    STATUSES,
    IterationLog,
    MemberBook,
    MemberResult,
    TrainingResult,
)
from dhp_torch.training.verify import Verifier, VerifySettings
from dhp_torch.training.warm_start import check_start, lqr_start

__all__ = ["ADPTrainer", "IterationLog", "TrainerSettings", "TrainingDivergedError", "TrainingResult"]


class ADPTrainer:
    """The iteration of Algorithm 1 for one algorithm, plant, frozen model and pair of networks.

    Parameters
    ----------
    algorithm
        DHP or HDP, with its view of the state (``algorithm.view``).
    plant
        The true plant: Q, R, γ², φ, the operating box (and the diagnostic V_true rollouts).
    model, critic, action
        The frozen model network and the networks to train (inputs sized by the view), all with the
        same number of members.
    delay
        The training delay schedule: it drives the trajectory states and the V_i(x0) rollouts.
    generators
        One seeded stream per member, for every random draw of its training.
    settings
        :class:`TrainerSettings` (default: its defaults).
    callbacks
        Observers called at fixed points (:mod:`dhp_torch.training.callbacks`).
    seeds
        The members' seeds, for the record.
    verify, start
        :class:`~dhp_torch.config.settings.verify.VerifySettings`; ``algo.start``, V_0
        (:mod:`dhp_torch.training.warm_start`).
    """

    def __init__(
        self,
        algorithm: ADPAlgorithm,
        plant: Plant,
        model: ModelNet,
        critic: CriticNet,
        action: ActionNet,
        delay: DelaySchedule,
        generators: torch.Generator | Sequence[torch.Generator],
        settings: TrainerSettings | None = None,
        callbacks: Sequence[Callback] = (),
        seeds: Sequence[int] | None = None,
        verify: VerifySettings | None = None,
        start: str = "zero",
    ) -> None:
        self.algo, self.plant, self.model = algorithm, plant, model
        self.start, self.start_record = check_start(start, algorithm, critic.linear, action.linear), None
        self.budget: dict | None = None  # the sized i_max and its t_s (trainer.i_max=null), set by run()
        self.critic, self.action, self.delay = critic, action, delay
        self.gens = [generators] if isinstance(generators, torch.Generator) else list(generators)
        self.members = E = critic.members
        if not (len(self.gens) == E == action.members == model.members):
            raise ValueError("critic, action, model and generators must have one entry per member")
        self.callbacks = list(callbacks)
        self.settings = s = settings or TrainerSettings()
        self.view = view = algorithm.view
        phased = bool(view.clock)  # entries with columns beside the state (a phase-aware run's clock)
        L = algorithm.window_len
        per_state = L * view.width * 3 + critic.out_dim * 2  # window, its gradient, targets
        affordable(s.states * E * per_state, "trainer.states", "the training states")
        affordable(s.eval_states * E * L * view.width, "trainer.eval_states", "the fixed state set")
        self.change = CriticChange(plant.box_x, L, delay, s.eval_states, self.gens, phased)
        if not phased:
            self.change.bind(view)
        self.source = state_source(s, model, plant.box_x, L, delay, self.gens, phased)
        self.model_plant = ModelPlant(model, plant)
        seeds = list(seeds) if seeds is not None else [None] * E
        self.verify = verify or VerifySettings()
        ref = None if phased else functools.partial(sizing_lqr, plant, delay.bound)  # for its reasons
        region = training_region(s, plant.box_x)  # a history the LQR settles only beyond it: not required
        self.verifier = Verifier(self.model_plant, delay, view.history_len, seeds, self.verify, ref, region)
        self.book = MemberBook(action, critic, seeds, self.verify, s.patience or 1)
        self.fit_step = FitStep(algorithm, plant.box_x, s, self.book)

    def bind_clock(self) -> None:
        """Once the model is identified, a view with columns beside the state: it, the state sources and
        the fixed state set take what the model learnt for them (a phase-aware run's members' ω)."""
        if self.view.clock:
            self.algo.bind_clock(getattr(self.model, "omega", None))
            self.view = self.algo.view
            self.source.bind_clock(self.view.omega)
            self.change.bind(self.view)

    def policy(self, window: torch.Tensor, x_del: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The current action network as u(k) of a window under τ(k) (the trajectory states' rollouts)."""
        with torch.no_grad():
            return at_delay(self.action, self.view.action_input(window, x_del), tau)

    @property
    def active(self) -> torch.Tensor:
        """``(members,)``: the members still iterating."""
        return self.book.active

    @property
    def result(self) -> TrainingResult:
        """Every member's record so far."""
        return self.book.result

    def run(self, resume: dict | None = None) -> TrainingResult:
        """Iterate until every member has converged, diverged or reached i_max.

        ``resume``: a :meth:`state_dict` of an interrupted run of this same training; the iteration goes
        on from the iteration after the last complete one, as if it had never stopped.
        """
        self.settings, self.budget = budgeted(self.settings, self.plant, self.delay.bound)
        s = self.settings
        start = time.perf_counter()
        self.critic_i: CriticNet | None = None  # V_0 = 0
        self.book.first_V = [None] * self.members
        first_i, spent = 0, 0.0
        self.bind_clock()
        if resume is not None:
            first_i, spent = self.load_state_dict(resume), resume["seconds"]
        elif self.start == "lqr":  # V_0 = the identified model's LQR (dhp_torch.training.warm_start): λ̂_0 ≠ 0
            self.start_record = lqr_start(self.model, self.plant, self.view.b, self.critic, self.action)
            self.critic_i = copy.deepcopy(self.critic).requires_grad_(False)
        for cb in self.callbacks:
            cb.on_train_start(self)
        try:
            for i in range(first_i, s.i_max):
                t0 = time.perf_counter()
                active = self.active
                fresh = self.critic_i is None  # V_0 = 0: the policy is u_0 = 0 (eq. (8))
                batch = self.source.sample(None if fresh else self.policy)
                idx = torch.nonzero(active).flatten()
                nets = (self.model, self.critic, self.action)
                action_loss, critic_loss, states_used = self.fit_step(
                    i, idx, batch.members(idx), nets, self.critic_i
                )
                change, relative = self.change(self.critic, self.critic_i)
                self.critic_i = copy.deepcopy(self.critic).requires_grad_(False)
                V_model, V_true = self.rollout_costs(zero=fresh)
                V_critic = critic_values(self)
                checks = None if fresh else self._verify(i)  # u_0 = 0 is not a fitted controller
                rows = []
                for j, member in enumerate(self.result.members):
                    if member.status != "running":
                        continue
                    row = IterationLog(
                        i,
                        float(change[j]),
                        float(relative[j]),
                        float(critic_loss[j]),
                        float(action_loss[j]),
                        V_model[j],
                        V_true[j],
                        None if V_critic is None else V_critic[j],
                        float(states_used[j]),
                        time.perf_counter() - t0,
                    )
                    check = None if checks is None else checks[j]
                    if check is not None:
                        row.verified, row.settled = check.verified, check.settled
                        row.u_max_ratio, row.V_verify = (
                            check.as_dict()["u_max_ratio"],
                            check.as_dict()["V_mean"],
                        )
                    member.iterations.append(row)
                    rows.append((j, row))
                    small = (row.relative_change if s.criterion == "relative" else row.change) < s.eps
                    self.book.judge(j, row, check, small, self.action, self.critic)
                self.completed = i
                self.result.seconds = spent + time.perf_counter() - start
                for cb in self.callbacks:
                    cb.on_iteration_end(self, rows)
                if not self.active.any():
                    break
            for j, member in enumerate(self.result.members):
                if member.status == "running":
                    member.status, member.reason = "stopped_at_i_max", self.change.where(j)
            self.book.finish(self.action, self.critic, self.verifier.phi.shape[1])
        except KeyboardInterrupt:
            for member in self.result.members:
                if member.status == "running":
                    member.status, member.reason = "interrupted", "interrupted by the user"
            raise
        finally:
            self.result.seconds = spent + time.perf_counter() - start
            for cb in self.callbacks:
                cb.on_train_end(self, self.result)
        return self.result

    def _verify(self, i: int) -> list | None:
        """The running members' verification at iteration i (``None`` when off, and for a stopped one)."""
        if not self.verify.enabled:
            return None
        running, check = torch.nonzero(self.active).flatten().tolist(), self.verifier.check
        controller = NetworkController(self.action, self.view)
        return check(controller) if len(running) == self.members else check(controller, members=running)

    def state_dict(self) -> dict:
        """Everything the iteration needs to go on after iteration ``self.completed``: the networks
        (critic_i is the critic as that iteration left it), every member's generator state and that of
        the Monte Carlo draws of F, the fixed training states, every member's record and best iterate."""
        return {
            "completed": self.completed,
            "critic": self.critic.state_dict(),
            "action": self.action.state_dict(),
            "generators": [g.get_state() for g in self.gens],
            "draws": self.algo.planning.generator.get_state(),  # algo.distribution=diagonal|ball
            "source": self.source.state_dict(),
            **({"start": self.start_record} if self.start_record is not None else {}),
            **self.book.state_dict(),
        }

    def load_state_dict(self, state: dict) -> int:
        """Restore :meth:`state_dict`; returns the first iteration still to run."""
        self.critic.load_state_dict(state["critic"])
        self.action.load_state_dict(state["action"])
        self.critic_i = copy.deepcopy(self.critic).requires_grad_(False)
        for g, g_state in zip(self.gens, state["generators"], strict=True):
            g.set_state(g_state)
        if "draws" in state:  # resume.pt files written before the draws' generator was kept lack it
            self.algo.planning.generator.set_state(state["draws"])
        self.source.load_state_dict(state["source"])
        self.book.load_state_dict(state)
        self.start_record = state.get("start", self.start_record)
        self.completed = state["completed"]
        return state["completed"] + 1

    def rollout_costs(self, zero: bool = False) -> tuple[list[float | None], list[float | None]]:
        """V_i(x0) of every member from φ over the horizon on its model, and on the true plant for the
        diagnostic ``true_rollout`` only (else ``None``s); ``zero``: u_0 = 0 of the first iteration."""
        controller = ZeroController(self.plant) if zero else NetworkController(self.action, self.view)
        L = max(self.delay.bound, controller.history_len) + 1
        phi = self.plant.initial_history(L - 1).expand(self.members, L, self.plant.n)
        plants = (self.model_plant, self.plant) if self.settings.true_rollout else (self.model_plant,)
        costs = [simulate(p, controller, self.delay, phi=phi).costs(p) for p in plants]
        return costs[0], costs[1] if len(costs) > 1 else [None] * self.members

    def save(self, out_dir: str | Path) -> None:
        """networks.pt, resume.pt and training.json as they stand (atomic: a crash leaves the last good
        ones; resume.pt lets ``resume=true`` go on from here)."""
        out_dir, meta = Path(out_dir), networks_meta(self)
        save_networks(
            out_dir / NETWORKS_FILE, model=self.model, critic=self.critic, action=self.action, meta=meta
        )
        atomic_write(out_dir / RESUME_FILE, lambda p: torch.save(self.state_dict(), p))
        write_json(out_dir / TRAINING_FILE, self.summary())

    def summary(self) -> dict:
        """training.json (:meth:`~dhp_torch.training.members.MemberBook.summary`)."""
        out = {
            "algo": self.algo.name,
            "state": self.view.info(),
            "sampling": self.settings.sampling,
            "i_max": self.settings.i_max,
            "seconds": self.result.seconds,
        }
        out.update({"i_max_sized": self.budget} if self.budget is not None else {})
        out.update({"start": self.start_record} if self.start_record is not None else {})  # V_0 ≠ 0 only
        out.update({"patience": self.book.patience} if self.book.patience != 1 else {})  # sized, or given
        return self.book.summary(out)


def budgeted(settings: TrainerSettings, plant: Plant, b: int) -> tuple[TrainerSettings, dict | None]:
    """``settings`` with i_max sized from the plant when it has none
    (:func:`~dhp_torch.dynamics.operating_box.iteration_budget`), and that budget (``None``: given)."""
    if settings.i_max is not None:
        return settings, None
    budget = iteration_budget(plant, b, settings.i_max_floor)
    return dataclasses.replace(settings, i_max=budget["i_max"]), budget


def networks_meta(trainer: ADPTrainer) -> dict:
    """What networks.pt records beside the weights: the algorithm, plant, view, seeds and iterations."""
    return {
        "algo": trainer.algo.name,
        "plant": trainer.plant.name,
        "iterations": [len(m.iterations) for m in trainer.result.members],
        "state": trainer.view.info(),
        "seeds": [m.seed for m in trainer.result.members],
    }


def critic_values(trainer: ADPTrainer) -> list[float] | None:
    """V̂(x0) of every member's critic where the critic gives V (HDP), else ``None``."""
    phi = trainer.plant.initial_history(trainer.algo.window_len - 1).expand(trainer.members, 1, -1, -1)
    V = trainer.algo.value(trainer.critic, trainer.view.critic_input(trainer.view.clocked(phi, 0)))
    return None if V is None else V.reshape(trainer.members).tolist()
