"""Export a trained run's action network: ``python -m dhp_torch.export run=<run> out=policy.onnx``.

The app: checks the settings and the run, loads it and writes the file with
:func:`dhp_torch.exporting.policy.export_agent`.
"""

from __future__ import annotations

import logging
import sys

import hydra
from omegaconf import DictConfig

from dhp_torch.analysis.stage import check_run_dir
from dhp_torch.api import load
from dhp_torch.config import (
    CONFIG_DIR,
    ConfigError,
    app_keys,
    boolean,
    exit_on_config_error,
    exit_on_hydra_error,
    one_of,
)
from dhp_torch.core.observers import StepProgress
from dhp_torch.core.runtime import configure
from dhp_torch.core.verdict import require_verified
from dhp_torch.exporting.policy import CHECK_STATES, DTYPES, FORMATS, _output, diverged_note, export_agent
from dhp_torch.runs.resume import unfinished_note

log = logging.getLogger(__name__)


USUALLY = {
    "onnx": "a few seconds, most of it loading the ONNX exporter (then well under 1 s in one process)",
    "torchscript": "a few seconds",
}
"""How long an export usually takes (measured on this project's 2-core machine)."""


def run(cfg: DictConfig) -> dict:
    """Check the settings and the run, load it, export; returns :func:`export_agent`'s record."""
    keys = app_keys("export")
    unknown = sorted(set(cfg) - {*keys, "hydra"})
    if unknown:
        raise ConfigError(unknown[0], f"is not a setting of export; allowed: {', '.join(keys)}")
    format = one_of(cfg.get("format", "onnx"), "format", FORMATS)
    dtype = cfg.get("dtype")  # None: DEFAULT_DTYPE of the format
    dtype = None if dtype is None else one_of(dtype, "dtype", tuple(DTYPES))
    check = boolean(cfg.get("check", True), "check")
    out = _output(cfg.get("out"))
    path = check_run_dir(cfg.get("run"))
    configure(cfg.get("threads"), "cpu")
    agent = load(path)
    if note := unfinished_note(path):
        print(note, file=sys.stderr)
    member = cfg.get("member", 0)
    member = "all" if member == "all" else member
    unverified = boolean(cfg.get("unverified", False), "unverified")
    require_verified(agent.training, "export", unverified, member=None if member == "all" else member)
    plan = f"{path} as {format} to {out}" + (", then checked against predict()" if check else "")
    StepProgress(log=log.info).start("export", plan, USUALLY[format])
    record = export_agent(agent, out, format, member, dtype, check, unverified)
    record["run"] = str(path)
    return record


def summary(record: dict) -> str:
    """One line: file | format, dtype | input → output | the check."""
    shape = lambda s: "(" + ", ".join(map(str, s)) + ")"  # noqa: E731
    checked = (
        "not checked"
        if record["max_abs_error"] is None
        else f"max |u - predict()| = {record['max_abs_error']:.1e} on {CHECK_STATES} states"
    )
    flag = f" | {diverged_note(record)}" if record.get("member_status", {}).get("diverged") else ""
    return (
        f"{record['path']} | {record['format']}, {record['dtype']}, member {record['member']} | "
        f"{record['input']['name']} {shape(record['input']['shape'])} {record['input']['layout']} -> "
        f"{record['output']['name']} {shape(record['output']['shape'])} | {checked}{flag}"
    )


@exit_on_hydra_error
@hydra.main(config_path=str(CONFIG_DIR), config_name="export", version_base="1.3")
@exit_on_config_error
def main(cfg: DictConfig) -> None:
    line = summary(run(cfg))
    log.info(line)
    print(line)


if __name__ == "__main__":
    main()
