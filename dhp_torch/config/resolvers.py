"""The resolvers the configs use: ``${dirname:…}`` (a sweep job's folder) and ``${run_name:…}``."""

from __future__ import annotations

import hashlib
import re
from typing import Any

from omegaconf import OmegaConf


def job_dirname(overrides: str, limit: int = 200) -> str:
    """A sweep job's folder name from ``hydra.job.override_dirname``: readable, one-to-one, ≤ ``limit`` bytes.

    ``delay.tau=4`` stays as it is; ``%``, ``/`` and ``~`` are percent-encoded (``a/b`` → ``a%2Fb``,
    so that it differs from ``a_b``). A name longer than ``limit`` bytes (UTF-8) is cut and ends in
    ``~`` and a hash of the whole; since a literal ``~`` is encoded, a cut name never equals an uncut one.
    A research key the train app passed to Hydra as ``++key=value`` (:mod:`dhp_torch.config.schema`)
    reads ``key=value``, in the order Hydra sorts the overrides: the name the user's ``key=value`` gave.
    """
    if overrides.startswith("++") or ",++" in overrides:
        items = [item.removeprefix("++") for item in _split_items(overrides)]
        overrides = ",".join(sorted(items))
    name = overrides.replace("%", "%25").replace("/", "%2F").replace("~", "%7E") or "defaults"
    if len(name.encode()) > limit:
        digest = hashlib.sha256(overrides.encode()).hexdigest()[:16]
        head = name.encode()[: limit - len(digest) - 1].decode(errors="ignore")
        name = f"{head}~{digest}"
    return name


def _split_items(text: str) -> list[str]:
    """``a=1,b=[1,2],c='x,y'`` → its items, split at the commas outside brackets and quotes."""
    items, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    return [*items, text[start:]]


def run_name(plant: object, algo: object, delay: Any) -> str:
    """A single training's folder name after its time: ``example1_dhp_tau2`` (plant, algorithm, delay).

    ``${run_name:${plant.name},${hydra:runtime.choices.algo},${delay}}`` in ``hydra.run.dir``; the delay
    reads ``tau2``, ``tau-estimate``, ``rand1-5`` (Rand[a, b]), ``tv1-4`` (time-varying) or
    ``taus1-2-3-4``. Each part keeps letters, digits, ``.``, ``_`` and ``-`` only, so the name is one
    valid path component.
    """

    def part(text: object) -> str:
        return re.sub(r"\.{2,}", ".", re.sub(r"[^A-Za-z0-9._-]+", "-", str(text))).strip("._-")[:40] or "x"

    delay = delay if delay is not None else {}
    kind = str(delay.get("_target_", "")).rpartition(".")[2]
    if delay.get("tau") is not None:
        label = f"tau{delay.get('tau')}"
    elif kind == "EstimatedDelay":
        label = "tau-estimate"
    elif delay.get("taus") is not None:
        label = "taus" + "-".join(str(t) for t in delay.get("taus"))
    elif delay.get("a") is not None and delay.get("b") is not None:
        label = f"{'rand' if kind == 'RandomDelay' else 'tv'}{delay.get('a')}-{delay.get('b')}"
    else:
        label = kind or "delay"
    return "_".join(part(x) for x in (plant, algo, label))


def register_resolvers() -> None:
    """Register ``${dirname:…}`` and ``${run_name:…}`` (idempotent)."""
    OmegaConf.register_new_resolver("dirname", job_dirname, replace=True)
    OmegaConf.register_new_resolver("run_name", run_name, replace=True)
