"""Recorded trajectories: read and check them, make model transitions at a delay, record them.

A recording is one row per step: ``episode, k, x1 … xn, u1 … um``, x(k) the state at step k of its
episode and u(k) the input applied at k (an episode's last row may have no input). The modules, by
concept:

- :mod:`~dhp_torch.data.files`: reading and writing CSV, Parquet (``pip install dhp_torch[data]``)
  or NPZ (``np.load(allow_pickle=False)``: nothing in a file is executed or unpickled);
- :mod:`~dhp_torch.data.columns`: checking a table's columns and rows into a recording;
- :mod:`~dhp_torch.data.recording`: the :class:`Recording` and the model transitions
  (x(k), x(k−τ(k)), u(k), x(k+1)) of Section 4.1 made from it at a delay;
- :mod:`~dhp_torch.data.collect`: recordings of a plant of equations or of a Gymnasium env.

Every problem with a file (missing, unreadable, missing or ambiguous columns, NaN/inf, ragged
episodes, too short episodes, too few transitions, …) is one :class:`~dhp_torch.config.ConfigError`
under ``plant.data`` (or the ``plant.columns`` key at fault) naming the file.
"""

from __future__ import annotations

from dhp_torch.data.collect import collect_env, record_plant
from dhp_torch.data.columns import DEFAULT_COLUMNS, MAX_INPUTS, MAX_STATES, load_recording, recording
from dhp_torch.data.files import EXCERPT, FORMATS, KEY, excerpt, read_table, write_table
from dhp_torch.data.recording import MIN_TRANSITIONS, Recording, Transitions, to_table, transitions

__all__ = [
    "DEFAULT_COLUMNS",
    "EXCERPT",
    "FORMATS",
    "KEY",
    "MAX_INPUTS",
    "MAX_STATES",
    "MIN_TRANSITIONS",
    "Recording",
    "Transitions",
    "collect_env",
    "excerpt",
    "load_recording",
    "read_table",
    "record_plant",
    "recording",
    "to_table",
    "transitions",
    "write_table",
]
