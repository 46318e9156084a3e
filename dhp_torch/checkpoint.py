"""Saving and loading trained networks; the action network as a :class:`Controller`.

A run directory holds ``networks.pt`` (model, critic and action, written atomically after every
iteration) and ``model.pt`` (the identified model alone, reusable as ``model.checkpoint=…``).
"""

from __future__ import annotations

from pathlib import Path

import torch

from dhp_torch.algorithms.base import Controller
from dhp_torch.artifacts import atomic_write
from dhp_torch.config import ConfigError, short_reason
from dhp_torch.delays import DelaySchedule
from dhp_torch.ensemble import ModelEnsemble
from dhp_torch.networks import ActionNet, CriticNet, ModelNet, TanhNet
from dhp_torch.plants import Plant
from dhp_torch.state import CurrentState, StateView, check_window, from_info

NETWORKS_FILE = "networks.pt"
MODEL_FILE = "model.pt"


def save_networks(path: str | Path, **nets: TanhNet | ModelEnsemble | dict) -> Path:
    """``torch.save`` of {name: {"spec", "state"}} (and plain dict extras), atomically."""
    payload = {
        k: ({"spec": v.spec(), "state": v.state_dict()} if isinstance(v, TanhNet | ModelEnsemble) else v)
        for k, v in nets.items()
    }
    return atomic_write(path, lambda p: torch.save(payload, p))


def load_payload(path: str | Path, key: str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(key, f"no such file: {path}")
    try:
        return torch.load(path, weights_only=True)
    except Exception as exc:  # a truncated or foreign file
        raise ConfigError(
            key, f"cannot read {path} as a dhp_torch checkpoint (damaged or not one): {short_reason(exc)}"
        ) from None


def _net(cls: type[TanhNet], entry: dict) -> TanhNet | ModelEnsemble:
    spec = dict(entry["spec"])
    if cls is ModelNet:
        net = ModelEnsemble.from_spec(spec) if spec.get("kind") == "ensemble" else ModelNet.from_spec(spec)
    else:
        sizes = spec["in_dim"], spec["out_dim"], spec["hidden"], spec["bias"]
        net = cls(*sizes, members=spec.get("members", 1))
    net.load_state_dict(entry["state"])
    net.requires_grad_(False)
    return net


def load_model(path: str | Path, plant: Plant, key: str = "model.checkpoint") -> ModelNet | ModelEnsemble:
    """The model network (or ensemble) of ``model.pt`` or ``networks.pt``; its sizes must fit ``plant``."""
    payload = load_payload(path, key)
    if "model" not in payload:
        raise ConfigError(key, f"{path} holds no model network")
    net = _net(ModelNet, payload["model"])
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
            nets[name] = _net(cls, payload[name])
    return nets, payload.get("meta", {})


class NetworkController(Controller):
    """u(k) = û of a trained action network, eq. (27), on the input its view reads.

    The paper's view feeds [x(k), x(k−τ(k))]; the window view z(k) = [x(k), …, x(k−b)], so the
    simulator keeps b past states (``history_len``). An ensemble's batch is member-major: rows
    j·B … (j+1)·B − 1 are member j's histories.
    """

    def __init__(self, action: ActionNet, view: StateView | None = None, name: str = "action_net") -> None:
        self.action = action
        self.view = view if view is not None else CurrentState(action.in_dim // 2)
        self.history_len = self.view.history_len
        self.members = action.members
        self.name = name

    def __call__(self, k: int, x_del: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
        E = self.members
        with torch.no_grad():
            if E == 1:
                return self.action(self.view.action_input(window, x_del))
            inputs = self.view.action_input(window.unflatten(0, (E, -1)), x_del.unflatten(0, (E, -1)))
            return self.action(inputs).flatten(0, 1)


def trained_controller(
    plant: Plant, delay: DelaySchedule | None = None, run_dir: str | None = None
) -> Controller:
    """``controller=trained controller.run_dir=…``: the action network of a training run directory."""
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
    view = from_info(meta.get("state"), plant.n)
    if (action.in_dim, action.out_dim) != (view.action_in, plant.m):
        raise ConfigError(
            "controller.run_dir",
            f"its action network maps {action.in_dim} inputs to {action.out_dim}; plant {plant.name} "
            f"with the {view.kind} view needs {view.action_in} inputs and m={plant.m}",
        )
    if delay is not None:
        check_window(view, delay, "delay")
    return NetworkController(action, view, name=str(meta.get("algo", "trained")))
