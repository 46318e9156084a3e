"""Where a run computes: torch threads and device, checked against the machine and the launcher.

``threads: null`` (default) takes every core for a run alone and ``cores // jobs`` for each of the
jobs a joblib sweep runs at once, so that workers × threads never exceeds the cores (measured on 2 cores:
one Example 2 training takes the same time with 1 and 2 threads, two at once with 1 thread each take half
the time of the two in a row with 2 threads; an ensemble of 16 gains from the second thread). A ``threads``
that would oversubscribe the machine is an error. ``device: cuda`` runs every tensor on the GPU (the
networks, the ensemble's batched fits, the plants and rollouts); asked on a machine without one it is an
error, before any work.
"""

from __future__ import annotations

import os

import torch

from dhp_torch.config import ConfigError, integer, one_of

DEVICES = ("cpu", "cuda")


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
        count = max(1, n // jobs)
    else:
        count = integer(threads, "threads", minimum=1)
        if count * jobs > n:
            raise ConfigError(
                "threads",
                f"{count} threads × {jobs} jobs at once = {count * jobs} > the {n} cores of this machine; "
                f"set threads={max(1, n // jobs)} (or null) or hydra.launcher.n_jobs={max(1, n // count)}",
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
