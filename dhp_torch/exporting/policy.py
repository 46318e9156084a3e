"""Export a trained controller: ``python -m dhp_torch.export run=<run_dir> out=<file>`` (issue 21).

The action network û of eq. (27) leaves the tool as one file a deployment reads without dhp_torch:

- **ONNX** (``format=onnx``, default): input ``obs`` of shape ``(batch, 2n)`` for the paper's view
  [x(k), x(k−τ(k))], or ``(batch, (b+1)n)`` for the window view [x(k), x(k−1), …, x(k−b)] (newest
  first, flattened: the observations of :class:`dhp_torch.envs.DelayedPlantEnv` in its ``current``
  and ``window`` modes); output ``u`` of shape ``(batch, m)``; the batch axis is dynamic. The
  file's metadata (``metadata_props``) records the view, n, m, b, the plant, the algorithm, the
  training delay, and the exported member's training status (``status``) beside the run's
  (``run_status``). Written by torch's ONNX exporter (``torch.onnx.export(dynamo=True)``, which needs
  ``onnxscript``) and checked with ``onnxruntime`` against :meth:`~dhp_torch.api.ADPAgent.predict`.
- **TorchScript** (``format=torchscript``): the same module by ``torch.jit.trace``, for libtorch.
  torch deprecates TorchScript in favour of ``torch.export``; it is kept because it is cheap.

An ensemble exports one member (``member=j``, default 0), or every member with an extra leading axis:
``member=all`` gives ``u`` of shape ``(members, batch, m)``. A member whose training stopped after
iteration 0 exports u = 0, as :meth:`predict` gives (eq. (8)).

A phase-aware controller (``algo.phase``) reads the clock of the step k too: ``obs`` ends with
[cos ωk, sin ωk], which the deployment computes from k with the ω the metadata records (``omega``).
Its members each learnt their own ω, so it exports one member at a time.

The run folder is read as data (:func:`dhp_torch.api.load`, :func:`dhp_torch.config.check_run_data`);
``out`` is written atomically with the user's umask, and only after the check passed. A missing or
damaged run, or a bad ``out``, ``format``, ``member`` or ``dtype``, is one line and exit status 2.
"""

from __future__ import annotations

import contextlib
import copy
import io
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dhp_torch.config import (
    ConfigError,
    integer,
    one_of,
)
from dhp_torch.core.artifacts import atomic_write
from dhp_torch.core.verdict import require_verified
from dhp_torch.models.networks import at_delay
from dhp_torch.models.parts import ONE
from dhp_torch.pipeline.evaluate import require_trained

log = logging.getLogger(__name__)

FORMATS = ("onnx", "torchscript")
DTYPES = {"float64": torch.float64, "float32": torch.float32}
INPUT, OUTPUT = "obs", "u"
CHECK_STATES = 256
"""States drawn in the operating box on which the exported file is compared with ``predict``."""
DEFAULT_DTYPE = {"onnx": "float32", "torchscript": "float64"}
"""``dtype=None``: ONNX files take float32 as onnxruntime users and the envs' observations are; TorchScript
keeps the package's float64. The dtype is also in an ONNX file's metadata (``dtype``)."""
TOLERANCE = {"float64": 1e-10, "float32": 1e-5}
"""The largest |Δu| the check accepts: float64 agrees to rounding, float32 to its precision."""


class ActionPolicy(torch.nn.Module):
    """u = û(obs) of eq. (27) on the flat observation ``(batch, D)``: what the exported file computes.

    The observation is split as the view reads it (paper's view: x(k) = obs[:, :n], x(k−τ(k)) =
    obs[:, n:]; window view: z(k) = obs as ``(b+1, n)`` newest first) and handed to the view's
    ``action_input``, so that the file computes exactly what :class:`NetworkController` does.

    Parameters
    ----------
    action
        The action network, one member or an ensemble (then ``u`` is ``(members, batch, m)``).
    view
        Its :class:`~dhp_torch.dynamics.state.StateView`.
    fitted
        Per member: was its action network fitted? An unfitted member's u is 0 (eq. (8)).
    """

    def __init__(self, action: torch.nn.Module, view, fitted: list[bool]) -> None:
        super().__init__()
        self.action, self.view, self.n = action, view, view.n
        self.members = action.members
        self.scheduled = getattr(action, "parts", ONE).reads_delay  # obs ends with τ(k)
        mask = torch.tensor(fitted, dtype=torch.float64).reshape(-1, 1, 1) if self.members > 1 else None
        self.register_buffer("mask", mask if mask is not None else torch.tensor(float(fitted[0])))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        n, columns = self.n, self.view.columns
        tau = None
        if self.scheduled:  # a gain per delay: τ(k) is obs's last entry, the nearest listed delay read
            obs, tau = obs[:, :-1], torch.round(obs[:, -1]).to(torch.long)
        obs, extra = columns.split_obs(self.view, obs)  # the columns beside the state end it (a clock)
        if self.view.history_len == 0:
            window, x_del = obs[:, None, :n], obs[:, n:]
        else:
            L = self.view.history_len + 1
            window = obs[:, : L * n].reshape(obs.shape[0], L, n)
            # x(k−τ(k)) after the window when the action reads it; else unread by the window view
            x_del = self.view.reads.flat_delayed(obs, window, L, n)
        window = columns.spread(window, extra)  # the view reads x(k)'s only: every entry carries them
        return at_delay(self.action, self.view.action_input(window, x_del), tau) * self.mask


def policy_of(agent, member: int | str = 0) -> tuple[ActionPolicy, int | None]:
    """(the module to export, the member index or ``None`` for all) of a trained agent."""
    fitted = agent.action_fitted()
    if member == "all":
        agent.view.columns.export_all(agent.view, agent.members)
        return ActionPolicy(agent.action, agent.view, fitted), None
    j = integer(member, "member", minimum=0, maximum=agent.members - 1)
    net = agent.action.member(j) if agent.members > 1 else agent.action
    return ActionPolicy(net, agent.view, [fitted[j]]), j


def layout(view, scheduled: bool = False) -> str:
    """The order of ``obs``'s entries, in words (``scheduled``: a gain per delay, τ(k) last)."""
    tail = view.columns.obs_words(view) + (", then tau(k)" if scheduled else "")
    if view.history_len == 0:
        return "[x(k), x(k-tau(k))]" + tail
    b = view.history_len
    entries = [f"x(k-{j})" for j in range(1, b + 1)] if b <= 3 else ["x(k-1)", "...", f"x(k-{b})"]
    return view.reads.words(", ".join(["x(k)", *entries])) + tail


def check_states(agent, count: int = CHECK_STATES, seed: int = 0) -> np.ndarray:
    """``(count, D)`` observations uniform in the operating box ±``plant.box_x`` (seeded); a
    phase-aware controller's end with no clock (:func:`_check` appends the clock of each step)."""
    n, width = agent.plant.n, agent.view.action_in - agent.view.clock
    box = np.tile(agent.plant.box_x.numpy(), width // n)
    return np.random.default_rng(seed).uniform(-box, box, size=(count, width))


def export_agent(
    agent,
    path: str | Path,
    format: str = "onnx",
    member: int | str = 0,
    dtype: str | None = None,
    check: bool = True,
    unverified: bool = False,
) -> dict:
    """Write the agent's action network to ``path`` (atomically) and return what was written.

    Parameters
    ----------
    agent
        A trained :class:`~dhp_torch.api.ADPAgent` (``learn()`` or ``load()``).
    path
        The file to write (any folder; made if missing).
    format
        ``"onnx"`` or ``"torchscript"``.
    member
        The ensemble member to export, or ``"all"`` (an extra leading axis of ``u``).
    dtype
        ``"float64"`` (the package's) or ``"float32"``: the dtype of ``obs``, the weights and ``u``;
        ``None``: :data:`DEFAULT_DTYPE` (float32 for ONNX, float64 for TorchScript).
    check
        Run the written file (onnxruntime, or ``torch.jit.load``) on :data:`CHECK_STATES` states of the
        operating box and compare with ``agent.predict``; a difference above :data:`TOLERANCE` raises
        and nothing is written.
    unverified
        Export a member whose training never passed the verification on the model (a diverged one,
        one stopped at i_max): refused without it, before anything is written.

    Returns
    -------
    dict
        ``path``, ``format``, ``input`` (name, shape with ``"batch"``, layout), ``output``, ``member``,
        ``dtype``, ``view``, and ``max_abs_error`` of the check (``None`` without it).
    """
    require_trained(agent.training, "export")
    format = one_of(format, "format", FORMATS)
    dtype = one_of(DEFAULT_DTYPE[format] if dtype is None else dtype, "dtype", tuple(DTYPES))
    path = _output(path)
    policy, j = policy_of(agent, member)
    if note := require_verified(agent.training, "export", unverified, member=j):
        log.warning(note)
    policy = copy.deepcopy(policy).to(DTYPES[dtype]).eval()  # the agent's own network stays float64
    D = policy.view.action_in + policy.scheduled
    example = torch.zeros(2, D, dtype=DTYPES[dtype])
    record: dict[str, Any] = {
        "path": str(path),
        "format": format,
        "input": {"name": INPUT, "shape": ["batch", D], "layout": layout(agent.view, policy.scheduled)},
        "output": {
            "name": OUTPUT,
            "shape": ["batch", agent.plant.m] if j is not None else [agent.members, "batch", agent.plant.m],
        },
        "member": "all" if j is None else j,
        "member_status": member_status(agent.training, j),
        "dtype": dtype,
        "view": agent.view.info(),
        "max_abs_error": None,
    }
    meta = _metadata(agent, record)
    if record["member_status"].get("diverged"):
        log.warning("%s", diverged_note(record))

    def write(tmp: Path) -> None:
        if format == "onnx":
            _write_onnx(policy, example, tmp, meta, batch_axis=0 if j is not None else 1)
        else:
            _write_torchscript(policy, example, tmp)
        if check:
            record["max_abs_error"] = _check(agent, tmp, format, j, dtype)

    try:
        atomic_write(path, write)
    except OSError as exc:
        raise ConfigError("out", f"cannot write {path}: {exc.strerror or exc}") from None
    return record


def _output(path: str | Path) -> Path:
    if path is None or str(path) in ("", "???"):
        raise ConfigError(
            "out", "set it to the file to write: python -m dhp_torch.export run=<run> out=<file>"
        )
    path = Path(str(path))
    if path.is_dir():
        raise ConfigError("out", f"{path} is a folder; give the file to write, e.g. {path / 'policy.onnx'}")
    for parent in path.parents:  # the nearest existing folder above it must be a folder
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise ConfigError("out", f"{path}: {parent} is a file, not a folder to write into")
            break
    return path


def member_status(training: dict | None, member: int | None) -> dict:
    """The exported member's ``status``, ``diverged`` and ``reason`` (``member=all``: the run's, with
    every member's status); a single run's are the run's."""
    training = training or {}
    members = training.get("members") or []
    own = members[member] if member is not None and member < len(members) else training
    out = {k: own.get(k) for k in ("status", "diverged", "reason")}
    if member is None and members:
        out["members"] = [m.get("status") for m in members]
    if member is not None and members:
        out["seed"] = own.get("seed")
    return out


def diverged_note(record: dict) -> str:
    """One line: the exported member diverged, and its last good networks are what was exported."""
    status = record["member_status"]
    who = "the run" if record["member"] == "all" else f"member {record['member']}"
    reason = status.get("reason") or "no reason recorded"
    return f"{who} diverged ({reason}); its last good networks are exported"


def _metadata(agent, record: dict) -> dict[str, str]:
    training = agent.training or {}
    return {
        "producer": "dhp_torch",
        "view": agent.view.kind,
        "n": str(agent.plant.n),
        "m": str(agent.plant.m),
        "b": str(agent.view.history_len),
        "obs_layout": record["input"]["layout"],
        "plant": agent.plant.name,
        "algo": agent.algorithm.name,
        "train_delay": agent.delay.label(),
        "member": str(record["member"]),
        "dtype": record["dtype"],  # of obs and u: what an onnxruntime caller must feed
        "status": str(record["member_status"]["status"]),  # the exported member's, not the run's
        "run_status": str(training.get("status")),
        **agent.view.columns.metadata(agent.view, record["member"] if record["member"] != "all" else 0),
        **getattr(agent.action, "parts", ONE).metadata(),  # a gain per delay: the delays
    }


@contextlib.contextmanager
def _quiet():
    """torch's exporters warn about their own internals (deprecations, torchvision's absence)."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter(
                "ignore", (DeprecationWarning, FutureWarning, UserWarning, torch.jit.TracerWarning)
            )
            yield
    finally:
        logger.setLevel(level)


def _needs(module: str) -> None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ConfigError("format", f"ONNX export needs {module}: pip install 'dhp_torch[export]'")


def _write_onnx(
    policy: ActionPolicy, example: torch.Tensor, path: Path, meta: dict[str, str], batch_axis: int = 0
) -> None:
    """One self-contained ONNX file, the batch axis dynamic (``batch_axis`` of u), the metadata set."""
    for module in ("onnx", "onnxscript"):
        _needs(module)
    import onnx

    proto = _onnx_proto(policy, example, batch_axis)
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))


def _onnx_proto(policy: ActionPolicy, example: torch.Tensor, batch_axis: int):
    """The ONNX graph of ``policy``: torch's tracing exporter, which after the first export of a
    process takes 0.01 s where the dynamo exporter re-runs torch.export every time (3-4 s; measured by
    ``experiments/bench.py``); the dynamo exporter where tracing fails or this torch lacks it."""
    import onnx

    with _quiet():
        try:
            buffer = io.BytesIO()
            torch.onnx.export(
                policy,
                (example,),
                buffer,
                dynamo=False,
                input_names=[INPUT],
                output_names=[OUTPUT],
                dynamic_axes={INPUT: {0: "batch"}, OUTPUT: {batch_axis: "batch"}},
            )
            return onnx.load_from_string(buffer.getvalue())
        except (RuntimeError, TypeError, ValueError, torch.onnx.errors.OnnxExporterError):
            pass
        program = torch.onnx.export(
            policy,
            (example,),
            dynamo=True,
            input_names=[INPUT],
            output_names=[OUTPUT],
            dynamic_shapes={"obs": {0: torch.export.Dim("batch")}},
            verbose=False,
        )
    return program.model_proto


def _write_torchscript(policy: ActionPolicy, example: torch.Tensor, path: Path) -> None:
    with _quiet():
        traced = torch.jit.trace(policy, (example,))
        torch.jit.save(traced, str(path))


def _check(agent, path: Path, format: str, member: int | None, dtype: str) -> float:
    """max |u_file − u_predict| over the check states; above :data:`TOLERANCE` it raises. A file whose
    view has columns beside the state has its states at the steps k the view's member of
    :data:`~dhp_torch.dynamics.state.COLUMNS` chooses (a phase-aware one: split among a few steps, the
    clock appended), a file scheduled on the delay's among the listed delays (τ(k) appended last)."""
    obs, columns = check_states(agent), agent.view.columns
    steps = columns.check_steps(len(obs))
    parts = getattr(agent.action, "parts", ONE)  # how many linear parts: the delays to check at
    taus = parts.check_taus(len(obs))
    want = np.asarray(agent.predict(obs[:1], k=0, tau=int(taus[0]), unverified=True))  # shape: (…, 1, m)
    want = np.zeros((*want.shape[:-2], len(obs), want.shape[-1]))
    for k, tau in sorted(set(zip(steps.tolist(), taus.tolist(), strict=True))):
        rows = (steps == k) & (taus == tau)
        want[..., rows, :] = agent.predict(obs[rows], k=int(k), tau=int(tau), unverified=True)
    obs = columns.check_obs(agent.view, obs, steps, member)
    obs = parts.check_obs(obs, taus)
    if agent.members > 1 and member is not None:
        want = want[member]
    x = obs.astype(np.float32 if dtype == "float32" else np.float64)
    if format == "onnx":
        _needs("onnxruntime")
        import onnxruntime

        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        got = session.run([OUTPUT], {INPUT: x})[0]
    else:
        with _quiet():
            module = torch.jit.load(str(path))
        with torch.no_grad():
            got = module(torch.as_tensor(x)).numpy()
    error = float(np.abs(np.asarray(got, dtype=np.float64) - want).max())
    if not error <= TOLERANCE[dtype]:
        raise RuntimeError(
            f"the exported {format} file gives u differing from predict() by {error:.3e} "
            f"(> {TOLERANCE[dtype]:g}); nothing was written"
        )
    return error
