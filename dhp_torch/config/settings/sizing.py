"""``sizing``: what a run does with a plant's operating box and iteration budget when the user gives
neither (issue 35).

- ``plant`` (the default): a plant with no ``plant.box`` of its own gets a box sized from its closed
  loop, and ``trainer.i_max: null`` is sized from that loop's settling time
  (:mod:`dhp_torch.dynamics.operating_box`). Both are departures from the paper, chosen on the plant
  suite's development half (:mod:`dhp_torch.benchmarks`).
- ``paper``: Algorithm 1 as the paper's tables run it: ``trainer.i_max: null`` is the paper's budget of
  :data:`PAPER_I_MAX` iterations, ``trainer.patience: null`` stops a member at its first exploding
  iterate, and a plant with no box of its own keeps the fixed box ±1.5 / ±2 (a
  recording: its data's range), the tool's box before it was sized. The paper's plants carry their own
  box in their configs, so on them the budget and the patience differ (and what is sized from the
samples: the planning mode, the critic's input). Tables 1-3's presets use it.

A ``plant.box`` or a ``trainer.i_max`` the user gives is used as given under both.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dhp_torch.config.values import one_of

SIZINGS = ("plant", "paper")
"""The values of ``sizing``."""
DEFAULT = "plant"
"""``sizing``'s default, also for a config or a run record from before the key existed."""
PAPER_I_MAX = 40
"""The paper's iteration budget: its examples ran 40 iterations of Algorithm 1."""
SIZED_PATIENCE = 3
"""``trainer.patience: null`` when the run sizes its settings: a member is ``diverged`` when V_i(x0) on
the model has exploded at 3 iterations in a row (under ``sizing=paper``: at the first, as before). Found
on a plant drawn at random (:mod:`dhp_torch.benchmarks.fresh`): one seed's iterate 2 exploded on the
model and stopped the member, while the iteration, let go on, settled again at iterate 3 and converged
at 5 as its other seeds did. On the suite's halves no default run has such an iterate, so none moves."""


def sizes(sizing: Any = DEFAULT) -> bool:
    """Whether a run under ``sizing`` sizes the box and the budget a user has not given from the plant
    (checked: one of :data:`SIZINGS`, one line naming the key otherwise)."""
    return one_of(sizing, "sizing", SIZINGS) == "plant"


def sizes_config(cfg: Mapping) -> bool:
    """:func:`sizes` of a composed config's ``sizing`` (:data:`DEFAULT` where it has none)."""
    return sizes(cfg.get("sizing", DEFAULT))
