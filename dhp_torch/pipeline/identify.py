"""The identify stage: the networks of a run, and its model network identified, loaded or restored.

Input: the plant (or, as the data sources come, its recorded transitions), the members' generators
(one per seed), the :class:`~dhp_torch.config.settings.model.IdentificationSettings` and an optional
``model.checkpoint``. Output: an :class:`IdentifiedModel`, the frozen model network x̂(k+1) of
Section 4.1 and its identification record (one per member of an ensemble) as training.json keeps it.
The critic and the action networks are built here too (:func:`build_networks`), member j initialised
as a run of seed ``seeds[j]`` would be, since the model and they come from the same seeded stream.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.config import ConfigError, instantiate_checked
from dhp_torch.core.observers import StepProgress
from dhp_torch.dynamics.state import WindowState
from dhp_torch.models.ensemble import ModelEnsemble
from dhp_torch.models.identification import IdentificationSettings, identify_model
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet, TanhNet
from dhp_torch.models.parts import LINEAR_PARTS, parts_name
from dhp_torch.pipeline.save import save_model
from dhp_torch.plants import DataPlant, Plant
from dhp_torch.runs.checkpoint import MODEL_FILE, NETWORKS_FILE, load_model, load_networks
from dhp_torch.runs.resume import read_record

log = logging.getLogger(__name__)


@dataclass
class Networks:
    """The three networks of a run (``(members, …)`` weights for an ensemble)."""

    critic: CriticNet
    action: ActionNet
    model: ModelNet | ModelEnsemble


@dataclass
class IdentifiedModel:
    """What the identify stage hands on: the model network and its record (training.json's
    ``identification``, metrics.json's ``model``; a list with one entry per member of an ensemble)."""

    model: ModelNet | ModelEnsemble
    record: dict | list


def build_networks(
    specs: Any, plant: Plant, algorithm: ADPAlgorithm, seeds: Sequence[int], checkpoint: str | None = None
) -> Networks:
    """The networks, member j initialised as a run with seed ``seeds[j]`` would be.

    ``specs``: the :class:`~dhp_torch.pipeline.settings.NetworkSpecs` (``critic``, ``action``, ``model``
    mappings with their ``_target_``). With a ``checkpoint`` the model network is read from it (one
    identified model for every member), and checked against ``algo.uncertainty=ensemble``'s K.
    """
    view, nets = algorithm.view, []
    clock = view.columns.network_args(view)  # the networks of a view with columns (algo.phase)
    critic_parts = LINEAR_PARTS.get(parts_name(specs.critic.get("per_delay")))  # how many linear parts
    critic_extra = critic_parts.network_args(algorithm, "critic")
    if specs.critic.get("hidden_input", "window") == "delayed":  # the tanh layer on [x(k), x(k−τ(k))]
        if algorithm.name != "dhp":
            raise ConfigError("algo.critic.hidden_input", f"is for DHP's critic (λ̂), not {algorithm.name}'s")
        if not isinstance(view, WindowState) or specs.critic.get("linear") is not True:
            problem = "delayed is for a window critic with a linear part (algo.state=window, .linear=true)"
            raise ConfigError("algo.critic.hidden_input", problem)
        if view.phase:  # (the network's own check, after its input count's, could name the count first)
            problem = (
                f"delayed is not built for a phase-aware critic (algo.phase={view.phase}, which a run "
                "without algo.phase takes where the samples show a period of F(k)); set algo.phase=0"
            )
            raise ConfigError("algo.critic.hidden_input", problem)
        critic_extra["n"] = plant.n
    action_parts = LINEAR_PARTS.get(parts_name(specs.action.get("per_delay")))  # a gain per τ(k)?
    action_delays = action_parts.network_args(algorithm, "action")
    for s in seeds:
        torch.manual_seed(s)
        critic = instantiate_checked(
            specs.critic,
            "algo.critic",
            in_dim=view.critic_in,
            out_dim=algorithm.critic_dim,
            **critic_extra,
            **clock,
        )
        action = instantiate_checked(
            specs.action, "algo.action", in_dim=view.action_in, m=plant.m, **action_delays, **clock
        )
        model = (
            None
            if checkpoint
            else instantiate_checked(specs.model, "model.net", n=plant.n, m=plant.m, **clock)
        )
        nets.append((critic, action, model))
    critic, action, model = (
        TanhNet.stack(list(group)) if len(seeds) > 1 else group[0] for group in zip(*nets, strict=True)
    )
    K = algorithm.planning.K if algorithm.planning.mode == "ensemble" else None
    if checkpoint:
        model = load_model(checkpoint, plant)
        if model.members != len(seeds):  # one identified model for every member
            model = type(model).stack([model.member(0)] * len(seeds)) if len(seeds) > 1 else model.member(0)
        have = model.K if isinstance(model, ModelEnsemble) else None
        if K is not None and have != K:
            raise ConfigError(
                "model.checkpoint",
                f"algo.uncertainty=ensemble with algo.models={K} needs a model ensemble of {K} members; "
                f"{checkpoint} holds {'a plain model network' if have is None else f'{have} members'}",
            )
        if K is None and have is not None:
            model = model.nominal  # the ensemble's nominal model is the paper's model network
        view.columns.check_model(view, model, checkpoint)
    elif K is not None:
        model = ModelEnsemble.around(model, K)
    return Networks(critic, action, model)


IDENTIFICATION_USUALLY = "0.2-0.5 s on one core for Example 1 at the defaults (10 000 samples)"
"""How long the identification usually takes (measured: the Quickstart's train.log, quiet and loaded)."""


def identify(
    plant: Plant,
    model: ModelNet | ModelEnsemble,
    generators: Sequence[torch.Generator],
    settings: IdentificationSettings,
    *,
    checkpoint: str | None = None,
    writer=None,
    progress: bool | None = None,
    run_dir: Path | None = None,
    recorded: Mapping | None = None,
    omega: float | None = None,
) -> IdentifiedModel:
    """Identify ``model`` in place on samples of ``plant`` (Section 4.1), member j from ``generators[j]``;
    with a ``checkpoint`` it was loaded already (:func:`build_networks`) and only its origin is recorded.

    ``writer``: TensorBoard losses; ``progress``: the bar (``None`` on a terminal only); ``run_dir``:
    model.pt written there (:func:`~dhp_torch.pipeline.save.save_model`). A plant of recorded data
    (:class:`~dhp_torch.plants.DataPlant`) gives its transitions instead of being sampled, and
    ``recorded`` (the delay estimate's scores, :class:`RunSettings` ``data_model``) joins each record.
    ``omega``: a phase-aware model's given ω (``algo.omega``; ``None``: each member learns its own).
    """
    if checkpoint:
        return IdentifiedModel(model, {"checkpoint": str(checkpoint)})
    from tqdm.auto import tqdm

    disable = None if progress is None else not progress
    fits = 3 if isinstance(model, ModelEnsemble) else 1  # the nominal model, then mean and covariance heads
    total = fits * settings.iterations
    if progress is not False:  # what will run, on a terminal or not (the training's first line likewise)
        source = "the recorded transitions" if isinstance(plant, DataPlant) else f"{settings.samples} samples"
        plan = f"the model network on {source}, up to {total} Levenberg–Marquardt iterations"
        StepProgress().start("model identification", plan, IDENTIFICATION_USUALLY)
    with tqdm(total=total, desc="model identification", disable=disable, leave=False) as bar:
        data = plant.identification_data() if isinstance(plant, DataPlant) else None
        results = identify_model(
            plant, model, generators, settings, writer=writer, progress=bar, transitions=data, omega=omega
        )
    for j, r in enumerate(results):
        log.info(
            "model%s identified on %d samples in %.1f s: train MSE %.3e, validation MSE %.3e "
            "(relative RMSE %.3e)",
            "" if len(results) == 1 else f" {j}",
            r.samples,
            r.seconds,
            r.train_mse,
            r.val_mse,
            r.val_rel_rmse,
        )
        if r.ensemble is not None:
            log.info(
                "model ensemble%s: %d members, validation MSE of the means %s; variance per state: "
                "aleatoric (tr Σ/n) %s, epistemic (across the means) %.3e",
                "" if len(results) == 1 else f" {j}",
                r.ensemble["models"],
                " ".join(f"{v:.3e}" for v in r.ensemble["mean_val_mse"]),
                " ".join(f"{v:.3e}" for v in r.ensemble["aleatoric_variance"]),
                r.ensemble["epistemic_variance"],
            )
    found = [{**r.as_dict(), **(recorded or {})} for r in results]
    identified = IdentifiedModel(model, found[0] if len(found) == 1 else found)
    if run_dir is not None:
        save_model(run_dir, model, identified.record, plant.name)
    return identified


def restore_model(run_dir: Path, model: ModelNet | ModelEnsemble, record: dict | list) -> IdentifiedModel:
    """The model identified earlier in ``run_dir`` (its model.pt, ``resume=true``), with its ``record``:
    training.json's once the training finished, else the one model.pt keeps (a killed training's
    training.json is the loop's checkpoint, which has none)."""
    nets, meta = load_networks(run_dir / MODEL_FILE, key="resume")
    copy_model(model, nets["model"])
    if not record and isinstance(meta.get("identification"), (dict, list)):
        record = meta["identification"]
    return IdentifiedModel(model, record)


def copy_model(model: ModelNet | ModelEnsemble, stored: ModelNet | ModelEnsemble) -> None:
    """``stored``'s weights into ``model``, and a phase-aware model's ω (not a weight)."""
    model.load_state_dict(stored.state_dict())
    if getattr(stored, "omega", None) is not None:
        model.omega = stored.omega


def load_trained(path: Path, networks: Networks, key: str, model: bool = False) -> None:
    """The trained critic and action of ``path``'s networks.pt into ``networks`` (and the model if asked
    and present: a cached run's networks.pt holds the model it was trained on)."""
    nets, _ = load_networks(path / NETWORKS_FILE, key=key)
    networks.critic.load_state_dict(nets["critic"].state_dict())
    networks.action.load_state_dict(nets["action"].state_dict())
    if model and "model" in nets:
        copy_model(networks.model, nets["model"])


def load_cached(run_dir: Path, networks: Networks) -> dict:
    """A cached training (``train_cache``), copied into ``run_dir``, loaded into ``networks`` (with the
    model it was trained on); returns its training.json record."""
    record = read_record(run_dir / "training.json", "train_cache")
    if (run_dir / NETWORKS_FILE).is_file():
        load_trained(run_dir, networks, key="train_cache", model=True)
    return record
