"""Analyse a trained run: ``python -m dhp_torch.analyze run=<run_dir>``
(:mod:`dhp_torch.analysis.closed_loop`).

A thin Hydra layer: the run is loaded (:func:`dhp_torch.load`), the analysis stage runs, and
analysis.json, analysis.png and analysis.md are written into the run directory; one summary line is
printed.
"""

from __future__ import annotations

import logging
import sys

import hydra
from omegaconf import DictConfig

from dhp_torch.analysis.closed_loop import AnalysisSettings
from dhp_torch.analysis.stage import analyze, check_run_dir, diverged
from dhp_torch.api import load
from dhp_torch.config import CONFIG_DIR, exit_on_config_error, exit_on_hydra_error
from dhp_torch.core.artifacts import RunLock
from dhp_torch.core.runtime import configure
from dhp_torch.runs.resume import unfinished_note

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> dict:
    """Check the settings and the run, load it, analyse it into its directory; returns the record."""
    settings = AnalysisSettings.from_config(cfg)
    path = check_run_dir(cfg.run)
    configure(cfg.get("threads"), "cpu")
    with RunLock(path, key="run"):  # a training still writing there is refused, as a second one is
        if note := unfinished_note(path):
            print(note, file=sys.stderr)  # an interrupted or killed one is read, with one warning line
        agent = load(path)
        return analyze(agent, settings, out_dir=path, progress=log.info)


def summary(record: dict) -> str:
    """One line: plant | algo | spectral radius at the training delay | gap from φ | the analysis's time."""
    r = record["spectral_radius"]
    t = str(r["train_tau"]) if r["train_tau"] is not None else str(r["tau"][-1])
    rho = ", ".join(f"{v:.3f}" for v in r["model"][t])
    gaps = ", ".join("n/a" if g is None else f"{100 * g:.1f}%" for g in record["gap"]["phi"])
    measure = "growth rate" if r.get("kind") == "growth_rate" else "spectral radius"
    flags = "".join(f" | member {j} (seed {m['seed']}) diverged" for j, m in diverged(record))
    return (
        f"{record['plant']} | {record['algo']} | {measure} at tau={t} on the model {rho} | "
        f"J*={record['bound']['J_phi']:.4f}, gap {gaps}{flags} | analysis took {record['seconds']:.1f} s | "
        f"{record['run']}"
    )


@exit_on_hydra_error
@hydra.main(config_path=str(CONFIG_DIR), config_name="analyze", version_base="1.3")
@exit_on_config_error
def main(cfg: DictConfig) -> None:
    line = summary(run(cfg))
    log.info(line)
    print(line)


if __name__ == "__main__":
    main()
