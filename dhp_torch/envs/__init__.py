"""Gymnasium environments of the plants, and adapters between RL policies and controllers.

``import dhp_torch.envs`` registers ``dhp_torch/Example1-v0``, ``dhp_torch/Example2-v0`` and
``dhp_torch/Reactor-v0``; each takes any plant and delay at ``gymnasium.make``::

    env = gymnasium.make("dhp_torch/Example2-v0", delay={"_target_": "dhp_torch.dynamics.delays.RandomDelay"})

Without importing dhp_torch first, Gymnasium's own ``"module:id"`` form imports this module and so
registers the ids: ``gymnasium.make("dhp_torch.envs:dhp_torch/Example1-v0")`` works in a fresh
interpreter. (Gymnasium 1.x reads no ``gymnasium.envs`` entry points: it dropped its plugin system, so
a bare ``"dhp_torch/Example1-v0"`` needs the import.)

One step of the env is one step k of the simulator (:func:`dhp_torch.dynamics.simulate.simulate`): the same
plant, delay schedule and history buffer, the reward is −U(k) of eq. (2). Two adapters connect the
two worlds: :class:`ControllerPolicy` runs any :class:`Controller` on the env with an SB3-like
``predict``, :class:`PolicyController` runs an SB3 model (or any object with ``predict``) as a
Controller, so that RL agents are evaluated by ``simulate`` + ``Trajectory.metrics`` like DHP. The other
way round, :class:`HistoryController` and :func:`evaluate_on_env` run a controller on any env whose
observation is x(k) (``agent.evaluate(env)``), keeping the history it reads itself.
"""

from __future__ import annotations

import gymnasium as gym

from dhp_torch.dynamics.builders import config_file as _config_file  # noqa: F401  (the names envs had)
from dhp_torch.envs.adapters import (
    ControllerPolicy,
    HistoryController,
    PolicyController,
    Rollout,
    env_state,
    evaluate_on_env,
    rollout,
)
from dhp_torch.envs.plant_env import INITIAL, OBSERVATIONS, DelayedPlantEnv, check_action, observation

__all__ = [
    "ENV_IDS",
    "INITIAL",
    "OBSERVATIONS",
    "ControllerPolicy",
    "DelayedPlantEnv",
    "HistoryController",
    "PolicyController",
    "Rollout",
    "check_action",
    "env_state",
    "evaluate_on_env",
    "observation",
    "register_envs",
    "rollout",
]

ENV_IDS = {
    "dhp_torch/Example1-v0": "example1",
    "dhp_torch/Example2-v0": "example2",
    "dhp_torch/Reactor-v0": "reactor",
}


def register_envs() -> None:
    """Register the three envs with Gymnasium; a second call (a re-import) changes nothing."""
    for env_id, plant in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="dhp_torch.envs:DelayedPlantEnv", kwargs={"plant": plant})


register_envs()
