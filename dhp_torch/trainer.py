"""Algorithm 1 with its neural implementation: the critic/action iteration on a frozen model.

One loop serves DHP and HDP (:class:`~dhp_torch.algorithms.adp.ADPAlgorithm`) in either view of the
state (:mod:`dhp_torch.state`). Iteration i:

1. the training states: box samples, or the states visited by rollouts of the current policy on the
   model under the training delay (eqs. (10), (13); :mod:`dhp_torch.sampling`); at i = 0 the policy is
   u_0 = 0 (V_0 = 0, eq. (8)), later the action network as the previous iteration left it;
2. action: regress û towards u_i = −½R⁻¹(∂x̂(k+1)/∂u)ᵀλ̂_i(x̂(k+1)), eqs. (11), (28), the target
   recomputed at every minibatch from the current output;
3. critic: regress towards the algorithm's target built from λ̂_i / V̂_i and u_i (DHP: eq. (26),
   HDP: eq. (12)), giving critic_{i+1} (:mod:`dhp_torch.fits`);
4. ‖critic_{i+1} − critic_i‖ on a fixed state set, V_i(x0) rolled out on the model and on the true
   plant, the losses go to the callbacks (:mod:`dhp_torch.callbacks`: TensorBoard, progress, log,
   checkpoint); stop when the change is below ε or at i_max.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.artifacts import write_json
from dhp_torch.callbacks import TRAINING_FILE, Callback
from dhp_torch.checkpoint import NETWORKS_FILE, NetworkController, save_networks
from dhp_torch.config import ConfigError, affordable, integer, number, one_of
from dhp_torch.delays import DelaySchedule
from dhp_torch.errors import TrainingDivergedError
from dhp_torch.fits import fit_action, fit_critic
from dhp_torch.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import Plant
from dhp_torch.plants.model import ModelPlant
from dhp_torch.sampling import BoxStates, MixedStates, StateSource, TrajectoryStates
from dhp_torch.simulate import DIVERGENCE_LIMIT, simulate

SAMPLING = ("box", "trajectory", "mixed")
STATUSES = ("running", "converged", "stopped_at_i_max", "diverged", "interrupted")

__all__ = ["ADPTrainer", "IterationLog", "TrainerSettings", "TrainingDivergedError", "TrainingResult"]


@dataclass
class TrainerSettings:
    """The settings of the iteration (``trainer.*``), checked when built.

    Attributes
    ----------
    i_max, eps, criterion
        Stop at i_max iterations or when ‖critic_{i+1} − critic_i‖ < ε: the RMS over ``eval_states``
        fixed states of the per-state Euclidean norm, divided by the RMS norm of critic_{i+1} when
        ``criterion="relative"`` (default), as is when ``"absolute"``.
    sampling, states, box_fraction, rollout_steps, state_scale, resample
        Where the ``states`` training states of an iteration come from (:mod:`dhp_torch.sampling`):
        ``box``, ``trajectory`` (rollouts of ``rollout_steps`` steps) or ``mixed`` (a share
        ``box_fraction`` from the box); initial states and box samples within ``state_scale`` × the
        plant's box; ``resample`` draws new box states every iteration.
    batch_size, action_epochs, action_lr
        Adam minibatch size, epochs and learning rate of the action fit per iteration.
    critic_optimizer, critic_max_iter, critic_epochs, critic_lr
        ``lbfgs`` (default): full-batch L-BFGS with at most ``critic_max_iter`` iterations per fit;
        ``adam``: ``critic_epochs`` epochs of minibatches at ``critic_lr``.
    eval_states
        Size of the fixed state set for the change criterion.
    progress
        A progress bar: ``None`` on a terminal only, ``True`` always, ``False`` never.
    """

    i_max: int = 40
    eps: float = 5e-3
    criterion: str = "relative"
    sampling: str = "box"
    states: int = 2048
    box_fraction: float = 0.25
    rollout_steps: int = 32
    state_scale: float = 1.0
    resample: bool = False
    batch_size: int = 2048
    action_epochs: int = 200
    action_lr: float = 1e-2
    critic_optimizer: str = "lbfgs"
    critic_max_iter: int = 200
    critic_epochs: int = 20
    critic_lr: float = 5e-3
    eval_states: int = 256
    progress: bool | None = None

    def __post_init__(self) -> None:
        k = "trainer."
        self.i_max = integer(self.i_max, k + "i_max", minimum=1)
        self.eps = number(self.eps, k + "eps", minimum=0.0)
        self.criterion = one_of(self.criterion, k + "criterion", ("relative", "absolute"))
        self.sampling = one_of(self.sampling, k + "sampling", SAMPLING)
        self.states = integer(self.states, k + "states", minimum=2)
        self.box_fraction = number(self.box_fraction, k + "box_fraction", 0.0, strict=True)
        if self.box_fraction >= 1:
            raise ConfigError(k + "box_fraction", f"must be in (0, 1), got {self.box_fraction}")
        self.rollout_steps = integer(self.rollout_steps, k + "rollout_steps", minimum=1)
        self.state_scale = number(self.state_scale, k + "state_scale", 0.0, strict=True)
        self.resample = _boolean(self.resample, k + "resample")
        self.batch_size = integer(self.batch_size, k + "batch_size", minimum=1)
        self.action_epochs = integer(self.action_epochs, k + "action_epochs", minimum=1)
        self.action_lr = number(self.action_lr, k + "action_lr", 0.0, strict=True)
        self.critic_optimizer = one_of(self.critic_optimizer, k + "critic_optimizer", ("lbfgs", "adam"))
        self.critic_max_iter = integer(self.critic_max_iter, k + "critic_max_iter", minimum=1)
        self.critic_epochs = integer(self.critic_epochs, k + "critic_epochs", minimum=1)
        self.critic_lr = number(self.critic_lr, k + "critic_lr", 0.0, strict=True)
        self.eval_states = integer(self.eval_states, k + "eval_states", minimum=1)
        if self.progress is not None:
            self.progress = _boolean(self.progress, k + "progress")

    @classmethod
    def from_config(cls, cfg: Mapping) -> TrainerSettings:
        """From a ``trainer:`` config; an unknown key is a :class:`ConfigError` naming it."""
        names = [f.name for f in dataclasses.fields(cls)]
        for key in cfg:
            if key not in names:
                raise ConfigError(
                    f"trainer.{key}", f"is not a setting of the trainer; allowed: {', '.join(names)}"
                )
        return cls(**dict(cfg))


def _boolean(value: object, key: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(key, f"expected true or false, got {value!r}")
    return value


@dataclass
class IterationLog:
    """What one iteration reports (a row of training.json)."""

    i: int
    change: float
    relative_change: float
    critic_loss: float
    action_loss: float
    V_model: float | None
    V_true: float | None
    V_critic: float | None = None
    states_used: float | None = None
    seconds: float = 0.0


@dataclass
class TrainingResult:
    iterations: list[IterationLog] = field(default_factory=list)
    status: str = "running"
    reason: str = ""
    seconds: float = 0.0

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"


class ADPTrainer:
    """The iteration of Algorithm 1 for one algorithm, plant, frozen model and pair of networks.

    Parameters
    ----------
    algorithm
        DHP or HDP, with its view of the state (``algorithm.view``).
    plant
        The true plant: Q, R, γ², φ, the operating box, and V_true rollouts.
    model, critic, action
        The frozen model network and the networks to train (inputs sized by the view).
    delay
        The training delay schedule: it drives the trajectory states and the V_i(x0) rollouts.
    generator
        The seeded stream of every random draw of the training.
    settings
        :class:`TrainerSettings` (default: its defaults).
    callbacks
        Observers called at fixed points (:mod:`dhp_torch.callbacks`).
    """

    def __init__(
        self,
        algorithm: ADPAlgorithm,
        plant: Plant,
        model: ModelNet,
        critic: CriticNet,
        action: ActionNet,
        delay: DelaySchedule,
        generator: torch.Generator,
        settings: TrainerSettings | None = None,
        callbacks: Sequence[Callback] = (),
    ) -> None:
        self.algo, self.plant, self.model = algorithm, plant, model
        self.critic, self.action, self.delay = critic, action, delay
        self.gen, self.callbacks = generator, list(callbacks)
        self.settings = s = settings or TrainerSettings()
        self.view = algorithm.view
        L = algorithm.window_len
        box = plant.box_x
        per_state = L * plant.n * (2 + critic.members)  # windows, their gradient, the targets of each member
        affordable(s.states * critic.members * per_state, "trainer.states", "the training states")
        affordable(s.eval_states * L * plant.n, "trainer.eval_states", "the fixed state set")
        eval_window = BoxStates(box, L, delay, s.eval_states, [generator]).draw().window
        self.eval_inputs = self.view.critic_input(eval_window)
        self.source = self._state_source(L)
        self.action_opt = torch.optim.Adam(action.parameters(), lr=s.action_lr)
        self.model_plant = ModelPlant(model, plant)
        self.result = TrainingResult()

    def _state_source(self, L: int) -> StateSource:
        s, box, gens = self.settings, self.plant.box_x, [self.gen]

        def from_box(count: int) -> BoxStates:
            return BoxStates(box, L, self.delay, count, gens, s.state_scale, s.resample)

        def from_rollouts(count: int) -> TrajectoryStates:
            return TrajectoryStates(
                self.model, box, L, self.delay, count, s.rollout_steps, gens, s.state_scale
            )

        if s.sampling == "box":
            return from_box(s.states)
        if s.sampling == "trajectory":
            return from_rollouts(s.states)
        n_box = min(max(1, round(s.box_fraction * s.states)), s.states - 1)
        return MixedStates(from_box(n_box), from_rollouts(s.states - n_box))

    def policy(self, window: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
        """The current action network as u(k) of a window (the rollouts of the trajectory states)."""
        with torch.no_grad():
            return self.action(self.view.action_input(window, x_del))

    def run(self) -> TrainingResult:
        """Iterate until convergence, i_max or divergence (:class:`TrainingDivergedError` is caught)."""
        s, algo, view = self.settings, self.algo, self.view
        start = time.perf_counter()
        critic_i: CriticNet | None = None  # V_0 = 0
        for cb in self.callbacks:
            cb.on_train_start(self)
        try:
            for i in range(s.i_max):
                t0 = time.perf_counter()
                batch = self.source.sample(None if i == 0 else self.policy)
                action_loss = self._finite(
                    fit_action(
                        self.action,
                        view.action_input(batch.window, batch.x_del),
                        batch.weight,
                        lambda u, idx, critic_i=critic_i, batch=batch: algo.action_target(
                            critic_i, self.model, batch[idx], u
                        ),
                        self.action_opt,
                        s.action_epochs,
                        s.batch_size,
                        self.gen,
                    ),
                    "action loss",
                )
                target = algo.critic_target(critic_i, self.model, self.action, batch)
                self._bounded(target, "critic target")
                critic_loss = self._finite(
                    fit_critic(
                        self.critic,
                        view.critic_input(batch.window),
                        target,
                        batch.weight,
                        optimizer=s.critic_optimizer,
                        max_iter=s.critic_max_iter,
                        epochs=s.critic_epochs,
                        lr=s.critic_lr,
                        batch_size=s.batch_size,
                        generator=self.gen,
                        offset=algo.fit_offset,
                    ),
                    "critic loss",
                )
                change, relative = self._change(critic_i)
                critic_i = copy.deepcopy(self.critic).requires_grad_(False)
                V_model, V_true = self.rollout_costs()
                if V_model is None:
                    raise TrainingDivergedError(
                        f"the state of the policy's rollout on the model exploded "
                        f"(> {DIVERGENCE_LIMIT:g} or non-finite) at iteration {i}"
                    )
                row = IterationLog(
                    i,
                    change,
                    relative,
                    critic_loss,
                    action_loss,
                    V_model,
                    V_true,
                    self._critic_value(),
                    float(batch.weight.sum(-1).mean()),
                    time.perf_counter() - t0,
                )
                self.result.iterations.append(row)
                for cb in self.callbacks:
                    cb.on_iteration_end(self, row)
                if (relative if s.criterion == "relative" else change) < s.eps:
                    self.result.status = "converged"
                    break
            else:
                self.result.status = "stopped_at_i_max"
        except TrainingDivergedError as exc:
            self.result.status, self.result.reason = "diverged", str(exc)
        except KeyboardInterrupt:
            self.result.status, self.result.reason = "interrupted", "interrupted by the user"
            raise
        finally:
            self.result.seconds = time.perf_counter() - start
            for cb in self.callbacks:
                cb.on_train_end(self, self.result)
        return self.result

    def rollout_costs(self) -> tuple[float | None, float | None]:
        """V_i(x0): the current policy's cost from φ over the horizon, on the model and the plant."""
        policy = NetworkController(self.action, self.view)
        V_model, V_true = (simulate(p, policy, self.delay).cost(p) for p in (self.model_plant, self.plant))
        return V_model, V_true

    def _change(self, critic_i: CriticNet | None) -> tuple[float, float]:
        """(‖critic_{i+1} − critic_i‖, the same relative to ‖critic_{i+1}‖), RMS over the fixed set."""
        with torch.no_grad():
            new = self.critic(self.eval_inputs)
            old = torch.zeros_like(new) if critic_i is None else critic_i(self.eval_inputs)
        change = self._finite(((new - old) ** 2).sum(-1).mean().sqrt().item(), "critic change")
        scale = (new**2).sum(-1).mean().sqrt().item()
        return change, change / scale if scale > 0 else math.inf

    def _critic_value(self) -> float | None:
        phi = self.plant.initial_history(self.algo.window_len - 1).unsqueeze(0)
        V = self.algo.value(self.critic, self.view.critic_input(phi))
        return None if V is None else float(V.flatten()[0])

    def save(self, out_dir: str | Path) -> None:
        """networks.pt and training.json as they stand (atomic: a crash leaves the last good ones)."""
        out_dir = Path(out_dir)
        meta = {
            "algo": self.algo.name,
            "plant": self.plant.name,
            "iterations": len(self.result.iterations),
            "state": self.view.info(),
        }
        save_networks(
            out_dir / NETWORKS_FILE, model=self.model, critic=self.critic, action=self.action, meta=meta
        )
        write_json(out_dir / TRAINING_FILE, self.summary())

    def summary(self) -> dict:
        r = self.result
        last = r.iterations[-1] if r.iterations else None
        return {
            "algo": self.algo.name,
            "state": self.view.info(),
            "sampling": self.settings.sampling,
            "iterations": len(r.iterations),
            "status": r.status,
            "converged": r.converged,
            "diverged": r.diverged,
            "reason": r.reason,
            "seconds": r.seconds,
            "final_change": None if last is None else last.change,
            "final_relative_change": None if last is None else last.relative_change,
            "V_model": None if last is None else last.V_model,
            "V_true": None if last is None else last.V_true,
            "history": [vars(it) for it in r.iterations],
        }

    @staticmethod
    def _finite(v: float, what: str) -> float:
        if not math.isfinite(v):
            raise TrainingDivergedError(f"non-finite {what}")
        return v

    @staticmethod
    def _bounded(t: torch.Tensor, what: str) -> None:
        if not torch.isfinite(t).all() or t.abs().max() > DIVERGENCE_LIMIT:
            raise TrainingDivergedError(f"exploding {what} (> {DIVERGENCE_LIMIT:g} or non-finite)")
