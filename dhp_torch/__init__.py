"""dhp_torch: iterative Dual Heuristic Programming for uncertain systems with state delay.

The package follows Wang, Zhao, Alippi and Liu, "Dual Heuristic Dynamic Programming for Nonlinear
Discrete-Time Uncertain Systems with State Delay"; equation numbers in docstrings are the paper's.
"""

from __future__ import annotations

import torch

__version__ = "0.1.0"

DTYPE = torch.float64
"""Default dtype of plants, networks and simulations (control maths wants float64)."""
