"""Package-wide constants: a leaf module that imports nothing of the package.

Lower modules import their constants from here, never from :mod:`dhp_torch` itself, whose
``__init__`` is the package's face (it re-exports :data:`DTYPE` and ``__version__`` for users).
"""

from __future__ import annotations

from pathlib import Path

import torch

VERSION = "0.1.0"
"""The package's version (``dhp_torch.__version__``; pyproject.toml states the same)."""

DTYPE = torch.float64
"""Default dtype of plants, networks and simulations (control maths wants float64)."""

DIVERGENCE_LIMIT = 1e6
"""A state beyond this magnitude (or non-finite) marks a run as diverged (see README, Metrics)."""

TAU_STEPS = 10_000
"""Training draws τ(k) of a schedule at a step k uniform in {0, …, TAU_STEPS − 1}; its delays are the
distinct values over those steps."""

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The installed package's folder (its source is hashed into the cache key and the provenance)."""

HARMONICS_MAX = 8
"""The most harmonics ``algo.phase`` takes (three bring Example 1's phase-scheduled gain within 6 % of
its time-varying optimum, ``experiments/phase_gain.py``)."""

OMEGA_GRID = 8
"""The frequency fit's coarse periodogram is zero-padded to OMEGA_GRID × the span of the samples' steps:
its grid step 2π / (OMEGA_GRID · span) is a quarter of its peak's half-width 2π / span."""

PHASE_GROWTH_STEPS = 500
"""Steps k = 0 … 499 along which ``analyze`` measures a phase-aware loop's growth rate (ω = 1: about
80 periods of the clock)."""
