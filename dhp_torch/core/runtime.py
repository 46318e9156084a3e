"""Where a run computes: torch threads and device, checked against the machine and the launcher.

``threads: null`` (default) gives each run one torch thread, alone or as one of the jobs a joblib sweep
runs at once. These plants and networks are small: on a quiet machine a second thread gains almost
nothing (the training loop 4.49 s against 4.70 s, docs/results.md), and where another job holds a core
every fit waits for the busy one (measured on 2 cores with one core kept busy: the default Example 1
training 5-9× slower with 2 threads than with 1; the same J = 8.7830). An ensemble of 16 or more
members gains from a second thread on a quiet machine: ask for it (``threads=2``). A ``threads``
that would oversubscribe the machine is an error. ``device: cuda`` runs every tensor on the GPU (the
networks, the ensemble's batched fits, the plants and rollouts); asked on a machine without one it is an
error, before any work.
"""

from __future__ import annotations

import contextlib
import os

import torch

from dhp_torch.config import ConfigError, integer, one_of

DEVICES = ("cpu", "cuda")


@contextlib.contextmanager
def one_thread():
    """torch on one thread inside the block, the run's count restored after it.

    For a run whose numbers would depend on ``threads``: a phase-aware one, whose products are wide
    enough (the clock's harmonics beside the state) that the BLAS splits them across threads and
    rounds them differently, which the iteration amplifies into J (Example 1's default: 3.5443 with
    ``threads=2``, 3.5561 with one; the window view with three harmonics: 3.3651 and 3.3659). In this
    block both give the same files either way. The other runs were measured thread-invariant
    (Example 2 alone and as 16 members, Example 1 by the spread: the same files) and keep the second
    thread's speed (16 members' identification: 2.4 s against 3.6-4.2 s on one)."""
    count = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(count)


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def parallel_jobs() -> int:
    """How many jobs of this sweep run at once on this machine (joblib's n_jobs), 1 otherwise."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return 1
    launcher = HydraConfig.get().get("launcher") or {}
    if "joblib" not in str(launcher.get("_target_", "")):
        return 1
    n_jobs = launcher.get("n_jobs", -1)
    n_jobs = cores() if n_jobs is None or n_jobs < 0 else int(n_jobs)
    return max(1, n_jobs)


def configure(threads: object = None, device: object = "cpu") -> torch.device:
    """Set torch's thread count and default device for this run; return the device."""
    n, jobs = cores(), parallel_jobs()
    if threads is None:
        count = 1  # see the module docstring: one thread per job is never slower on these plants
    else:
        count = integer(threads, "threads", minimum=1)
        if count * jobs > n:
            raise ConfigError(
                "threads",
                f"{count} threads × {jobs} jobs at once = {count * jobs} > the {n} cores of this machine; "
                f"set threads={max(1, n // jobs)} (or null: 1) or hydra.launcher.n_jobs={max(1, n // count)}",
            )
    kind = one_of(str(device), "device", DEVICES)
    if kind == "cuda" and not torch.cuda.is_available():
        raise ConfigError(
            "device",
            f"cuda was asked, but torch {torch.__version__} sees no GPU on this machine "
            f"(torch.cuda.is_available() is False); use device=cpu",
        )
    torch.set_num_threads(count)
    if kind == "cuda":  # on the CPU, torch's own default: no device mode on every tensor call
        torch.set_default_device(kind)
    return torch.device(kind)
