"""Algorithm 1 with its neural implementation: the critic/action iteration on a frozen model.

One loop serves DHP and HDP (:class:`~dhp_torch.algorithms.adp.ADPAlgorithm`). Iteration i:

1. sample training states (x(k), x(k−τ)) from the operating box;
2. action: regress û towards u_i = −½R⁻¹(∂x̂(k+1)/∂u)ᵀλ̂_i(x̂(k+1)), eqs. (11), (28), the target
   recomputed at every minibatch from the current output (V_0 = 0 gives u_0 = 0, eq. (8));
3. critic: regress towards the algorithm's target built from λ̂_i / V̂_i and u_i (DHP: eq. (26),
   HDP: eq. (12)), giving critic_{i+1};
4. log ‖critic_{i+1} − critic_i‖ on a fixed state set, V_i(x0) rolled out on the model and on the
   true plant, the losses; checkpoint; stop when the change is below ε or at i_max.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch.utils.tensorboard import SummaryWriter

from dhp_torch import DTYPE
from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.artifacts import write_json
from dhp_torch.checkpoint import NETWORKS_FILE, NetworkController, save_networks
from dhp_torch.config import integer, number, one_of
from dhp_torch.delays import DelaySchedule
from dhp_torch.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.plants import Plant
from dhp_torch.plants.model import ModelPlant
from dhp_torch.simulate import DIVERGENCE_LIMIT, simulate

TAG_CRITIC_LOSS = "critic/loss"
TAG_ACTION_LOSS = "action/loss"
TAG_CHANGE = "iter/{}"  # iter/lambda_change (DHP) or iter/value_change (HDP)
TAG_V_MODEL = "iter/V_model"
TAG_V_TRUE = "iter/V_true"
TAG_V_CRITIC = "iter/V_critic"


def log_iteration(writer: SummaryWriter, change_name: str, log: dict) -> None:
    """One iteration's scalars (a row of training.json) to TensorBoard, at step i."""
    i = log["i"]
    writer.add_scalar(TAG_CHANGE.format(change_name), log["change"], i)
    writer.add_scalar(TAG_CHANGE.format(f"relative_{change_name}"), log["relative_change"], i)
    writer.add_scalar(TAG_CRITIC_LOSS, log["critic_loss"], i)
    writer.add_scalar(TAG_ACTION_LOSS, log["action_loss"], i)
    for tag, key in ((TAG_V_MODEL, "V_model"), (TAG_V_TRUE, "V_true"), (TAG_V_CRITIC, "V_critic")):
        if log.get(key) is not None:
            writer.add_scalar(tag, log[key], i)
    writer.flush()


class TrainingDivergedError(RuntimeError):
    """A non-finite loss or an exploding state: training stops at once."""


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
    seconds: float = 0.0


@dataclass
class TrainingResult:
    iterations: list[IterationLog] = field(default_factory=list)
    converged: bool = False
    diverged: bool = False
    reason: str = ""
    seconds: float = 0.0


class ADPTrainer:
    """The iteration of Algorithm 1 for one algorithm, plant, frozen model and pair of networks.

    Parameters
    ----------
    i_max, eps, criterion
        Stop at i_max iterations or when ‖critic_{i+1} − critic_i‖ < ε: the RMS over
        ``eval_states`` fixed states of the per-state Euclidean norm, divided by the RMS norm of
        critic_{i+1} when ``criterion="relative"`` (default), as is when ``"absolute"``.
    states, batch_size
        Number of training states (x(k), x(k−τ)); minibatch size (= states: full-batch steps).
    critic_epochs, action_epochs, critic_lr, action_lr
        Adam epochs over the training states and learning rates, per iteration (critic: only
        with ``critic_optimizer="adam"``).
    critic_optimizer, critic_max_iter
        ``lbfgs`` (default): full-batch L-BFGS with at most ``critic_max_iter`` iterations per fit.
    eval_states
        Size of the fixed state set for the change criterion.
    state_scale
        Training states are uniform in state_scale × the plant's box.
    resample
        Draw new training states every iteration (default: one fixed set, so that the change
        criterion measures the iteration, not the sampling noise).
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
        out_dir: Path,
        writer: SummaryWriter | None = None,
        i_max: int = 40,
        eps: float = 5e-3,
        criterion: str = "relative",
        states: int = 2048,
        batch_size: int = 2048,
        critic_epochs: int = 20,
        action_epochs: int = 200,
        critic_lr: float = 5e-3,
        action_lr: float = 1e-2,
        eval_states: int = 256,
        state_scale: float = 1.0,
        resample: bool = False,
        critic_optimizer: str = "lbfgs",
        critic_max_iter: int = 200,
        progress: bool = True,
    ) -> None:
        self.algo, self.plant, self.model = algorithm, plant, model
        self.critic, self.action, self.delay = critic, action, delay
        self.gen, self.out_dir, self.writer = generator, Path(out_dir), writer
        self.i_max = integer(i_max, "trainer.i_max", minimum=1)
        self.eps = number(eps, "trainer.eps", minimum=0.0)
        self.criterion = one_of(criterion, "trainer.criterion", ("relative", "absolute"))
        self.states = integer(states, "trainer.states", minimum=1)
        self.batch_size = integer(batch_size, "trainer.batch_size", minimum=1)
        self.critic_epochs = integer(critic_epochs, "trainer.critic_epochs", minimum=1)
        self.action_epochs = integer(action_epochs, "trainer.action_epochs", minimum=1)
        self.state_scale = number(state_scale, "trainer.state_scale", 0.0, strict=True)
        self.critic_optimizer = one_of(critic_optimizer, "trainer.critic_optimizer", ("lbfgs", "adam"))
        critic_lr = number(critic_lr, "trainer.critic_lr", 0.0, True)
        self.critic_max_iter = integer(critic_max_iter, "trainer.critic_max_iter", minimum=1)
        self.critic_opt = (
            torch.optim.Adam(critic.parameters(), lr=critic_lr)
            if self.critic_optimizer == "adam"
            else torch.optim.LBFGS(
                critic.parameters(),
                lr=1.0,
                max_iter=self.critic_max_iter,
                tolerance_grad=1e-10,
                tolerance_change=1e-14,
                history_size=20,
                line_search_fn="strong_wolfe",
            )
        )
        self.action_opt = torch.optim.Adam(
            action.parameters(), lr=number(action_lr, "trainer.action_lr", 0.0, True)
        )
        self.x_eval, _ = self.sample_states(integer(eval_states, "trainer.eval_states", minimum=1))
        self.resample = bool(resample)
        self.model_plant = ModelPlant(model, plant)
        self.progress = progress
        self.result = TrainingResult()

    def sample_states(self, count: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(x(k), x(k−τ)) uniform in the scaled operating box, ``(count, n)`` each."""
        half = self.state_scale * self.plant.box_x
        draw = lambda: (2 * torch.rand(count, self.plant.n, generator=self.gen, dtype=DTYPE) - 1) * half  # noqa: E731
        return draw(), draw()

    def _batches(self, count: int):
        return torch.randperm(count, generator=self.gen).split(self.batch_size)

    def fit_action(self, critic_i: CriticNet | None, x: torch.Tensor, x_del: torch.Tensor) -> float:
        """Action towards u_i, eq. (28); returns the last epoch's mean loss."""
        for _ in range(self.action_epochs):
            total = 0.0
            for b in self._batches(x.shape[0]):
                u = self.action(x[b], x_del[b])
                target = self.algo.action_target(critic_i, self.model, x[b], x_del[b], u)
                loss = ((u - target) ** 2).sum(-1).mean()
                self.action_opt.zero_grad()
                loss.backward()
                self.action_opt.step()
                total += loss.item() * b.numel()
        return self._finite(total / x.shape[0], "action loss")

    def fit_critic(self, target: torch.Tensor, x: torch.Tensor) -> float:
        """Critic towards the fixed targets of this iteration; returns the final mean loss.

        L-BFGS (default) solves the least-squares fit on the whole set to convergence, so that the
        change criterion reflects the iteration rather than optimiser noise; Adam runs epochs of
        minibatches.
        """
        if self.critic_optimizer == "lbfgs":

            def closure() -> torch.Tensor:
                self.critic_opt.zero_grad()
                loss = ((self.critic(x) - target) ** 2).sum(-1).mean()
                loss.backward()
                return loss

            self.critic_opt.step(closure)
            with torch.no_grad():
                return self._finite(((self.critic(x) - target) ** 2).sum(-1).mean().item(), "critic loss")
        for _ in range(self.critic_epochs):
            total = 0.0
            for b in self._batches(x.shape[0]):
                loss = ((self.critic(x[b]) - target[b]) ** 2).sum(-1).mean()
                self.critic_opt.zero_grad()
                loss.backward()
                self.critic_opt.step()
                total += loss.item() * b.numel()
        return self._finite(total / x.shape[0], "critic loss")

    def rollout_costs(self) -> tuple[float | None, float | None]:
        """V_i(x0): the current policy's cost from φ over the horizon, on the model and the plant."""
        policy = NetworkController(self.action)
        V_model, V_true = (simulate(p, policy, self.delay).cost(p) for p in (self.model_plant, self.plant))
        return V_model, V_true

    def run(self) -> TrainingResult:
        """Iterate until convergence, i_max or divergence (:class:`TrainingDivergedError` is caught)."""
        from tqdm.auto import tqdm

        start = time.perf_counter()
        critic_i: CriticNet | None = None  # V_0 = 0
        bar = tqdm(
            range(self.i_max), desc=f"{self.algo.name} iterations", disable=not self.progress, leave=False
        )
        try:
            for i in bar:
                t0 = time.perf_counter()
                if self.resample or i == 0:
                    x, x_del = self.sample_states(self.states)
                action_loss = self.fit_action(critic_i, x, x_del)
                target = self.algo.critic_target(critic_i, self.model, self.action, x, x_del)
                self._bounded(target, "critic target")
                critic_loss = self.fit_critic(target, x)
                change, relative = self._change(critic_i)
                critic_i = copy.deepcopy(self.critic).requires_grad_(False)
                V_model, V_true = self.rollout_costs()
                if V_model is None:
                    raise TrainingDivergedError(
                        f"the state of the policy's rollout on the model exploded "
                        f"(> {DIVERGENCE_LIMIT:g} or non-finite) at iteration {i}"
                    )
                V_critic = self._critic_value()
                log = IterationLog(
                    i,
                    change,
                    relative,
                    critic_loss,
                    action_loss,
                    V_model,
                    V_true,
                    V_critic,
                    time.perf_counter() - t0,
                )
                self._record(log)
                bar.set_postfix(change=f"{relative:.2e}", V=f"{V_model:.3f}")
                if (relative if self.criterion == "relative" else change) < self.eps:
                    self.result.converged = True
                    break
        except TrainingDivergedError as exc:
            self.result.diverged, self.result.reason = True, str(exc)
        finally:
            bar.close()
            self.result.seconds = time.perf_counter() - start
            write_json(self.out_dir / "training.json", self.summary())
        return self.result

    def _change(self, critic_i: CriticNet | None) -> tuple[float, float]:
        """(‖critic_{i+1} − critic_i‖, the same relative to ‖critic_{i+1}‖), RMS over the fixed set."""
        with torch.no_grad():
            new = self.critic(self.x_eval)
            old = torch.zeros_like(new) if critic_i is None else critic_i(self.x_eval)
        change = self._finite(((new - old) ** 2).sum(-1).mean().sqrt().item(), "critic change")
        scale = (new**2).sum(-1).mean().sqrt().item()
        return change, change / scale if scale > 0 else math.inf

    def _critic_value(self) -> float | None:
        V = self.algo.value(self.critic, self.plant.x0.unsqueeze(0))
        return None if V is None else float(V[0])

    def _record(self, log: IterationLog) -> None:
        self.result.iterations.append(log)
        if self.writer is not None:
            log_iteration(self.writer, self.algo.change_name, vars(log))
        self.save()

    def save(self) -> None:
        """networks.pt and training.json as they stand (atomic: a crash leaves the last good ones)."""
        meta = {"algo": self.algo.name, "plant": self.plant.name, "iterations": len(self.result.iterations)}
        save_networks(
            self.out_dir / NETWORKS_FILE, model=self.model, critic=self.critic, action=self.action, meta=meta
        )
        write_json(self.out_dir / "training.json", self.summary())

    def summary(self) -> dict:
        r = self.result
        last = r.iterations[-1] if r.iterations else None
        return {
            "algo": self.algo.name,
            "iterations": len(r.iterations),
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
