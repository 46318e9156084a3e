"""A sweep goes on past a job with a bad config, and then says so (a Hydra callback).

In a multirun, a job whose config is wrong writes ``error.json`` into its own folder and returns
(:func:`dhp_torch.config.exit_on_config_error`), so the other jobs run. At the end of the sweep,
:class:`ConfigErrorSummary` lists those jobs on stderr and exits with status 2, as a single run
with a bad config does. It is configured in ``configs/hydra/default.yaml`` under
``hydra.callbacks``; it runs on the machine that launched the sweep, whatever the launcher.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from dhp_torch.config import ERROR_FILE

CLOCK_SLACK = 5.0
"""Seconds of clock difference tolerated between the launcher and a job's file system."""


def config_errors(sweep_dir: str | Path, since: float = 0.0) -> list[tuple[Path, dict]]:
    """(job folder, its error.json) of every job below ``sweep_dir`` that failed on a config error
    and wrote its file at or after the time ``since`` (seconds since the epoch)."""
    found = []
    for path in sorted(Path(sweep_dir).rglob(ERROR_FILE)):
        try:
            if path.stat().st_mtime < since - CLOCK_SLACK:
                continue  # left by an earlier sweep into the same folder
            error = json.loads(path.read_text())
        except (OSError, ValueError):
            error = {"key": "?", "message": f"unreadable {ERROR_FILE}"}
        found.append((path.parent, error if isinstance(error, dict) else {}))
    return found


class ConfigErrorSummary(Callback):
    """At the end of a multirun: list the jobs with a config error and exit with status 2."""

    def __init__(self) -> None:
        self.started = 0.0

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self.started = time.time()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        if not (failed := config_errors(sweep_dir, since=self.started)):
            return
        print(f"error: {len(failed)} job(s) of the sweep in {sweep_dir} had a bad config:", file=sys.stderr)
        for job, error in failed:
            print(f"  {job.relative_to(sweep_dir)}: {error.get('message', '')}", file=sys.stderr)
        raise SystemExit(2)
