"""The source stage: the plant whose equations a run samples and the delay schedules it uses.

A run trains under ``delay`` (τ(k) of Section 2, 0 ≤ τ(k) ≤ b) and is evaluated under ``eval_delay``
(default the training delay). The plant is given as equations (:class:`~dhp_torch.plants.Plant`);
recorded data and environments are further sources that enter here, so that the stages after it
(identify, train, …) see only a :class:`Source`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from dhp_torch.config.settings.sizing import DEFAULT, sizes, sizes_config
from dhp_torch.dynamics.builders import DelaySpec, PlantSpec, load_plant, make_delay
from dhp_torch.dynamics.delays import DelaySchedule, build_delay
from dhp_torch.dynamics.operating_box import sized_plant
from dhp_torch.dynamics.state import check_window
from dhp_torch.plants import DataPlant, Plant, build_plant


@dataclass
class Source:
    """What a run learns from and is evaluated on.

    Attributes
    ----------
    plant
        The true plant x(k+1) = (A + ΔA(k)) x(k) + (Ad + ΔAd(k)) x(k−τ(k)) + B u(k) + f of eq. (1).
    delay, eval_delay
        The training and the evaluation delay schedules.
    """

    plant: Plant
    delay: DelaySchedule
    eval_delay: DelaySchedule

    @classmethod
    def from_specs(
        cls,
        plant: PlantSpec,
        delay: DelaySpec = 2,
        eval_delay: DelaySpec | None = None,
        sizing: str = DEFAULT,
    ) -> Source:
        """From the API's specs: a Plant or a plant name/config; an int τ, a delay name/config or schedule;
        the ``sizing`` (:mod:`~dhp_torch.config.settings.sizing`: is a box not given sized?)."""
        size = sizes(sizing)
        plant = load_plant(plant)
        delay = make_delay(delay, plant)
        eval_delay = delay if eval_delay is None else make_delay(eval_delay, plant, key="eval.delay")
        return cls(sized_plant(plant, delay.bound, size), delay, eval_delay)

    @classmethod
    def from_config(
        cls,
        config: Mapping,
        plant: Plant | None = None,
        delay: DelaySchedule | None = None,
        eval_delay: DelaySchedule | None = None,
    ) -> Source:
        """From a composed ``train`` config's ``plant``, ``delay`` and ``eval.delay``, unless given, and
        its ``sizing``."""
        size = sizes_config(config)
        plant = build_plant(config["plant"]) if plant is None else plant
        delay = build_delay(config["delay"], dt=plant.dt, n=plant.n) if delay is None else delay
        if eval_delay is None:
            eval_cfg = (config.get("eval") or {}).get("delay")
            eval_delay = delay
            if eval_cfg:
                eval_delay = build_delay(eval_cfg, dt=plant.dt, key="eval.delay", n=plant.n)
        return cls(sized_plant(plant, delay.bound, size), delay, eval_delay)

    def evaluation_delay(self, delay: DelaySpec, view) -> DelaySchedule:
        """Another evaluation delay (as ``eval.delay``), checked against the state ``view`` and with φ
        long enough for its bound."""
        delay = make_delay(delay, self.plant, key="eval.delay")
        check_window(view, delay, "eval.delay")
        self.plant.initial_history(delay.bound)
        return delay

    def prepare(self) -> None:
        """The plant's initial history φ long enough for both delays' bounds (checked before any work)."""
        self.plant.initial_history(max(self.delay.bound, self.eval_delay.bound))

    def attach(self, model) -> None:
        """A plant of recorded data (:class:`~dhp_torch.plants.DataPlant`) steps by the identified
        ``model`` from now on, unless it has a simulator; a plant of equations is left as it is."""
        if isinstance(self.plant, DataPlant):
            self.plant.attach(model)
