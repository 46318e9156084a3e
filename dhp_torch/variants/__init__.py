"""Research variants beside the core, each a module that registers its members by name with the family
the core looks up (:mod:`dhp_torch.core.registry`): the look-ahead costate (:mod:`.costate`), the
phase-aware controllers (a clock, :mod:`.phase`, and around the training :mod:`.phase_deploy`), the window
action that reads x(k−τ(k)) (:mod:`.delayed`), the linear parts per delay (:mod:`.per_delay`) and the
dual-mode law with its terminal set (:mod:`.terminal`). Importing this package registers them; the apps,
the API and the report do so before they read a config."""

from __future__ import annotations

from dhp_torch.variants import costate as costate
from dhp_torch.variants import delayed as delayed
from dhp_torch.variants import per_delay as per_delay
from dhp_torch.variants import phase as phase
from dhp_torch.variants import terminal as terminal
