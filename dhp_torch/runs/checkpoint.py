"""Saving and loading trained networks; the action network as a :class:`Controller`.

A run directory holds ``networks.pt`` (model, critic and action, written atomically after every
iteration) and ``model.pt`` (the identified model alone, reusable as ``model.checkpoint=…``).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.config import ConfigError, affordable, short_reason
from dhp_torch.core.artifacts import atomic_write, read_json
from dhp_torch.core.observers import TRAINING_FILE
from dhp_torch.core.paths import existing_file
from dhp_torch.core.verdict import require_verified
from dhp_torch.dynamics.delays import DelaySchedule
from dhp_torch.dynamics.state import CurrentState, StateView, check_window, from_info
from dhp_torch.models.ensemble import ModelEnsemble
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, TanhNet, at_delay
from dhp_torch.models.parts import LINEAR_PARTS, parts_name
from dhp_torch.plants import Plant

NETWORKS_FILE = "networks.pt"
MODEL_FILE = "model.pt"

log = logging.getLogger(__name__)


def save_networks(path: str | Path, **nets: TanhNet | ModelEnsemble | dict) -> Path:
    """``torch.save`` of {name: {"spec", "state"}} (and plain dict extras), atomically."""
    payload = {
        k: ({"spec": v.spec(), "state": v.state_dict()} if isinstance(v, TanhNet | ModelEnsemble) else v)
        for k, v in nets.items()
    }
    return atomic_write(path, lambda p: torch.save(payload, p))


def load_payload(path: str | Path, key: str) -> dict:
    """The dict a checkpoint holds, read with ``weights_only=True`` (no code runs); else a ConfigError."""
    path = existing_file(path, key)
    try:
        payload = torch.load(path, weights_only=True)
    except Exception as exc:  # a truncated or foreign file
        raise ConfigError(
            key, f"cannot read {path} as a dhp_torch checkpoint (damaged or not one): {short_reason(exc)}"
        ) from None
    if not isinstance(payload, dict):
        raise ConfigError(key, f"{path} is not a dhp_torch checkpoint (it holds a {type(payload).__name__})")
    return payload


SIZE_KEYS = ("in_dim", "hidden", "out_dim", "members")


def _sizes(spec: object, where: str, key: str) -> dict:
    """A network's spec from a checkpoint, its sizes checked: positive ints that fit in memory."""
    if isinstance(spec, dict):
        spec = {"members": 1, **spec}
    if not isinstance(spec, dict) or any(k not in spec for k in SIZE_KEYS):
        raise ConfigError(key, f"{where}: the network's spec is damaged (expected {', '.join(SIZE_KEYS)})")
    for k in SIZE_KEYS:
        value = spec[k]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            problem = f"{where}: the network's {k} is {value!r}, not a positive integer (damaged)"
            raise ConfigError(key, problem)
    if not isinstance(spec.get("bias", True), bool):
        problem = f"{where}: the network's bias is {spec['bias']!r}, not true or false (damaged)"
        raise ConfigError(key, problem)
    E, i, h, o = spec["members"], spec["in_dim"], spec["hidden"], spec["out_dim"]
    affordable(E * h * (i + o + 1), key, f"{where}: a network of {E}×({i}-{h}-{o}) weights")
    return spec


def _net(cls: type[TanhNet], entry: dict, where: str = "", key: str = "controller.run_dir"):
    """The network a checkpoint entry {"spec", "state"} describes; a damaged entry is a ConfigError.

    The sizes are checked before anything is allocated, the weights must have exactly the shapes of
    that structure, be float64 and finite.
    """
    if not isinstance(entry, dict) or not isinstance(entry.get("spec"), dict) or "state" not in entry:
        raise ConfigError(key, f"{where}: the entry is damaged (expected a spec and a state)")
    spec = {"members": 1, **entry["spec"]}  # a checkpoint from before ensembles holds one member
    try:
        if cls is ModelNet and spec.get("kind") == "ensemble":
            for part in ("nominal", "means", "covariance"):
                _sizes(spec.get(part), f"{where} ({part})", key)
            net = ModelEnsemble.from_spec(spec)
        else:
            _sizes(spec, where, key)
            if cls is ModelNet:
                if spec["in_dim"] <= 2 * spec["out_dim"]:
                    raise ConfigError(key, f"{where}: a model network's in_dim must exceed 2n (damaged)")
                net = ModelNet.from_spec(spec)
            else:
                sizes = spec["in_dim"], spec["out_dim"], spec["hidden"], spec.get("bias", True)
                linear = {"linear": True} if spec.get("linear") is True else {}  # a linear part
                parts = LINEAR_PARTS.get(parts_name(spec.get("per_delay")))  # … how many (one per delay)
                linear |= parts.spec_args(spec)
                if "phase" in spec:  # a phase-aware network: its scheduled linear part is implied
                    linear |= {"phase": spec["phase"]}
                if "delayed_n" in spec:  # a critic whose tanh layer reads [x(k), x(k−τ(k))]
                    linear |= {"hidden_input": "delayed", "n": spec["delayed_n"]}
                net = cls(*sizes, members=spec["members"], **linear)
        state = entry["state"]
        if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise ConfigError(key, f"{where}: the weights are damaged (not a dict of tensors)")
        for name, value in state.items():
            if value.dtype != torch.float64 or not bool(torch.isfinite(value).all()):
                raise ConfigError(key, f"{where}: the weight {name} is not finite float64 (damaged)")
        net.load_state_dict(state)
    except ConfigError as exc:
        if exc.key.startswith("."):  # a setting of the stored spec, not of the user's config
            raise ConfigError(key, f"{where}: {str(exc).split(': ', 1)[-1]} (damaged)") from None
        raise
    except (RuntimeError, ValueError, TypeError, KeyError) as exc:
        problem = f"{where}: the network does not match its spec (damaged): {short_reason(exc)}"
        raise ConfigError(key, problem) from None
    net.requires_grad_(False)
    return net


def load_model(path: str | Path, plant: Plant, key: str = "model.checkpoint") -> ModelNet | ModelEnsemble:
    """The model network (or ensemble) of ``model.pt`` or ``networks.pt``; its sizes must fit ``plant``."""
    payload = load_payload(path, key)
    if "model" not in payload:
        raise ConfigError(key, f"{path} holds no model network")
    net = _net(ModelNet, payload["model"], f"{path} (model)", key)
    if (net.n, net.m) != (plant.n, plant.m):
        raise ConfigError(
            key,
            f"the model in {path} has n={net.n}, m={net.m}; plant {plant.name} has n={plant.n}, m={plant.m}",
        )
    return net


def load_networks(path: str | Path, key: str = "controller.run_dir") -> tuple[dict[str, TanhNet], dict]:
    """({name: network} for those present, the ``meta`` dict) of a ``networks.pt``."""
    payload = load_payload(path, key)
    nets = {}
    for name, cls in (("model", ModelNet), ("critic", CriticNet), ("action", ActionNet)):
        if name in payload:
            nets[name] = _net(cls, payload[name], f"{path} ({name})", key)
    meta = payload.get("meta", {})
    if not isinstance(meta, dict):
        raise ConfigError(key, f"{path}: its meta is a {type(meta).__name__}, not a dict (damaged)")
    return nets, meta


class NetworkController(Controller):
    """u(k) = û of a trained action network, eq. (27), on the input its view reads.

    The paper's view feeds [x(k), x(k−τ(k))]; the window view z(k) = [x(k), …, x(k−b)], so the
    simulator keeps b past states (``history_len``); a phase-aware view adds the clock of the step k
    the simulator passes. An ensemble's batch is member-major: rows j·B … (j+1)·B − 1 are member j's
    histories.

    ``fitted`` (one flag per member, default all) says whose action network was fitted: a training
    that stopped after iteration 0 never fits it (iteration 0 has u_0 = 0, eq. (8), and fits only
    the critic), so that member's policy is u_0 = 0, not the network's random initial weights.
    """

    def __init__(
        self,
        action: ActionNet,
        view: StateView | None = None,
        name: str = "action_net",
        fitted: list[bool] | None = None,
    ) -> None:
        self.action = action
        self.view = view if view is not None else CurrentState(action.in_dim // 2)
        self.history_len = self.view.history_len
        self.members = action.members
        self.name = name
        self.fitted = [True] * self.members if fitted is None else [bool(f) for f in fitted]
        assert len(self.fitted) == self.members
        self.reads_delay = action.parts.reads_delay  # a gain scheduled on τ(k): the simulator passes it

    def __call__(
        self, k: int, x_del: torch.Tensor, window: torch.Tensor, tau: int | None = None
    ) -> torch.Tensor:
        E = self.members
        window = self.view.clocked(window, k)  # a phase-aware action reads the clock of step k
        if self.reads_delay and tau is None:
            raise ValueError(f"{self.name} is scheduled on the delay (algo.action.per_delay): give it τ(k)")
        with torch.no_grad():
            if E == 1:
                inputs = self.view.action_input(window, x_del)
                u = at_delay(self.action, inputs, _taus(tau, inputs))
                return u if self.fitted[0] else torch.zeros_like(u)  # u_0 = 0, eq. (8)
            inputs = self.view.action_input(window.unflatten(0, (E, -1)), x_del.unflatten(0, (E, -1)))
            u = at_delay(self.action, inputs, _taus(tau, inputs))
            if not all(self.fitted):
                u = u * torch.tensor(self.fitted, dtype=u.dtype).reshape(E, 1, 1)
            return u.flatten(0, 1)

    def select(self, index: list[int]) -> NetworkController:
        """The controller of the action network's members ``index`` (a copy), their flags and their
        clocks' ω (a phase-aware view) with them."""
        view, omega = self.view, getattr(self.view, "omega", None)
        if omega is not None:
            view = dataclasses.replace(view, omega=tuple(omega[int(i)] for i in index))
        fitted = [self.fitted[int(i)] for i in index]
        return NetworkController(self.action.select(index), view, self.name, fitted)

    def info(self) -> dict:
        return {} if all(self.fitted) else {"action_fitted": self.fitted, "policy": POLICY_0}


def _taus(tau: int | None, inputs: torch.Tensor) -> torch.Tensor | None:
    """τ(k) for every row of ``inputs`` (``None`` stays ``None``: a law that does not read it)."""
    return None if tau is None else torch.full(inputs.shape[:-1], int(tau), dtype=torch.long)


POLICY_0 = "u = 0 (eq. (8)): the training stopped after iteration 0, before the action network was fitted"


def read_training(run: Path, key: str) -> dict:
    """A run folder's training.json (its verdict), or a ConfigError on ``key`` if missing or damaged."""
    try:
        training = read_json(existing_file(run / TRAINING_FILE, key))
    except (OSError, ValueError) as exc:
        raise ConfigError(key, f"cannot read {run / TRAINING_FILE} (damaged?): {short_reason(exc)}") from None
    if not isinstance(training, dict):
        raise ConfigError(key, f"{run / TRAINING_FILE} is not a JSON object: damaged or not a run's")
    return training


def trained_controller(
    plant: Plant, delay: DelaySchedule | None = None, run_dir: str | None = None, unverified: bool = False
) -> Controller:
    """``controller=trained controller.run_dir=…``: the action network of a training run directory.

    A training no iterate of which passed the verification on the model is refused unless
    ``controller.unverified=true`` (:func:`~dhp_torch.core.verdict.require_verified`).
    """
    return trained_run(plant, delay, run_dir, unverified)[0]


def trained_run(
    plant: Plant, delay: DelaySchedule | None, run_dir: str | None, unverified: bool = False
) -> tuple[NetworkController, dict[str, TanhNet]]:
    """The action of a training run directory as a controller, checked, and every network it holds."""
    if not run_dir:
        raise ConfigError("controller.run_dir", "set it to a training run directory (holding networks.pt)")
    run = Path(run_dir)
    nets, meta = load_networks(run / NETWORKS_FILE)
    if "action" not in nets:
        raise ConfigError("controller.run_dir", f"{run / NETWORKS_FILE} holds no action network")
    trained_on = meta.get("plant")
    if trained_on is not None and trained_on != plant.name:
        raise ConfigError("plant", f"{run} was trained on plant {trained_on!r}; add plant={trained_on}")
    action = nets["action"]
    info = meta.get("state")
    try:
        view = from_info(info, plant.n)
    except (TypeError, ValueError, KeyError, AttributeError, ConfigError):
        problem = f"{run / NETWORKS_FILE}: its state view {info!r} is damaged"
        raise ConfigError("controller.run_dir", problem) from None
    if (action.in_dim, action.out_dim) != (view.action_in, plant.m):
        raise ConfigError(
            "controller.run_dir",
            f"its action network maps {action.in_dim} inputs to {action.out_dim}; plant {plant.name} "
            f"with the {view.kind} view needs {view.action_in} inputs and m={plant.m}",
        )
    if delay is not None:
        check_window(view, delay, "delay")
    if not (run / TRAINING_FILE).exists():  # networks.pt alone (written by hand, or an old run)
        log.warning(
            f"{run} holds no {TRAINING_FILE}: whether its training passed the verification is unknown"
        )
    elif note := require_verified(
        read_training(run, "controller.run_dir"),
        "controller=trained",
        bool(unverified),
        "controller.unverified",
    ):
        log.warning(note)
    return NetworkController(action, view, name=str(meta.get("algo", "trained"))), nets
