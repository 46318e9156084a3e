"""Several independent optimisations in lockstep: their objective evaluations gathered into one batch.

The clairvoyant bound (:mod:`dhp_torch.analysis.bound`) runs one ``torch.optim.LBFGS`` per initial history,
and
each evaluation of its objective is a rollout of a few rows over the horizon: the time goes into the
per-step overhead, not the arithmetic. :func:`run_in_lockstep` runs every optimisation in its own
thread, unchanged (its own L-BFGS memory, line search, stopping); each thread's closure hands its
point to a :class:`Lockstep` and waits; once every optimisation still running has handed one in,
the batch is evaluated at once (one rollout of all rows, one backward pass) and every thread goes on
with its own rows' value and gradient. Each run sees the objective it would see alone, the same
function of its own point; only the order of the floating-point operations inside the batched
rollout differs (a batched matrix product of more rows).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable, Sequence
from typing import Any

import torch

Evaluate = Callable[[dict[Hashable, Any]], dict[Hashable, tuple[torch.Tensor, torch.Tensor]]]
"""``{key: request}`` → ``{key: (value, gradient)}``: every pending request evaluated in one batch."""


class Lockstep:
    """The rendezvous of ``runs`` optimisations: :meth:`evaluate` from each one's closure, :meth:`leave`
    when one has finished; ``batch`` evaluates all pending requests at once (:data:`Evaluate`)."""

    def __init__(self, runs: int, batch: Evaluate) -> None:
        self.running, self.batch = runs, batch
        self.pending: dict[Hashable, Any] = {}
        self.answers: dict[Hashable, tuple[torch.Tensor, torch.Tensor]] = {}
        self.failure: BaseException | None = None
        self.cond = threading.Condition()

    def evaluate(self, key: Hashable, request: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """(value, gradient) of run ``key``'s ``request``, once every running optimisation has asked."""
        with self.cond:
            self.pending[key] = request
            self._flush()
            while key not in self.answers and self.failure is None:
                self.cond.wait()
            if self.failure is not None:
                raise RuntimeError("another optimisation of the batch failed") from self.failure
            return self.answers.pop(key)

    def leave(self, failure: BaseException | None = None) -> None:
        """Run ``key`` asks for nothing more (it has finished, or failed with ``failure``)."""
        with self.cond:
            self.running -= 1
            if failure is not None and self.failure is None:
                self.failure = failure
                self.cond.notify_all()
                return
            self._flush()

    def _flush(self) -> None:
        if not self.pending or len(self.pending) < self.running or self.failure is not None:
            return
        pending, self.pending = dict(sorted(self.pending.items())), {}  # a fixed order: deterministic
        try:
            with torch.enable_grad():
                self.answers.update(self.batch(pending))
        except BaseException as exc:  # every waiting run must hear of it, not wait forever
            self.failure = exc
        self.cond.notify_all()


def run_in_lockstep(jobs: Sequence[Callable[[Lockstep], Any]], batch: Evaluate) -> list[Any]:
    """Each ``job(lockstep)`` in its own thread, their evaluations batched by ``batch``; their results
    in order (the first exception of a job is raised here)."""
    lockstep = Lockstep(len(jobs), batch)
    results: list[Any] = [None] * len(jobs)
    errors: list[BaseException] = []

    def work(j: int) -> None:
        try:
            results[j] = jobs[j](lockstep)
        except BaseException as exc:
            errors.append(exc)
            lockstep.leave(exc)
            return
        lockstep.leave()

    threads = [threading.Thread(target=work, args=(j,), daemon=True) for j in range(len(jobs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:  # the failure itself, not another run's "a run of the batch failed"
        raise lockstep.failure if lockstep.failure is not None else errors[0]
    return results
