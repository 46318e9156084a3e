"""The suite's plants under a varying delay: τ(k) drawn from Rand[a, b] at every step.

Until these were added the suite had one such plant, ``random_delay_cos``, in the held-out half, so no
default could be chosen for a varying delay. Four were written on 2026-12-24 and kept if the nominal
delay-augmented LQR (designed at the bound b) settles the true plant from φ within half the horizon
(N ≥ 2 t_s, as every other plant); the criterion was fixed, and the plants split, before DHP ran on
them: random.Random(38) shuffled the four and dealt them alternately, the first to the development
half (:data:`~dhp_torch.benchmarks.plants.DEVELOPMENT`).
"""

from __future__ import annotations

from dhp_torch.benchmarks import dynamics
from dhp_torch.dynamics.builders import linear_plant
from dhp_torch.plants import Plant

RAND_1_3 = {"a": 1, "b": 3, "seed": 1}
"""Rand[1, 3], seeded: every controller and J* see the same τ(k)."""
RAND_2_5 = {"a": 2, "b": 5, "seed": 2}
"""Rand[2, 5], seeded."""
RAND_1_5 = {"a": 1, "b": 5, "seed": 3}
"""Rand[1, 5] (the paper's evaluation range), seeded."""


def random_delay_scalar() -> Plant:
    """1 state, unstable (a = 1.04) with a delayed term 0.1, Rand[1, 3], F(k) = sin k on the input gain."""
    return linear_plant(
        A=[[1.04]],
        Ad=[[0.1]],
        B=[[1.0]],
        H=[[0.1]],
        E1=[[0.0]],
        E2=[[1.0]],
        Ed=[[0.0]],
        uncertainty={"kind": "sin"},
        x0=[1.0],
        gamma2=0.1,
        horizon=60,
        name="random_delay_scalar",
    )


def random_delay_chain() -> Plant:
    """3 states, a chain with a saturating coupling, unstable by its delayed feedback, Rand[2, 5], F = 0."""
    return linear_plant(
        A=[[0.9, 0.3, 0.0], [0.0, 0.95, 0.3], [0.0, 0.0, 0.97]],
        Ad=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.05, 0.0, 0.05]],
        B=[[0.0], [0.0], [0.5]],
        f=dynamics.tanh_chain,
        x0=[1.0, 0.0, -1.0],
        gamma2=0.1,
        horizon=100,
        name="random_delay_chain",
    )


def random_delay_oscillator() -> Plant:
    """2 states, a lightly damped oscillator (unstable with its delayed term), Rand[1, 5], F(k) = cos k."""
    return linear_plant(
        A=[[0.98, 0.2], [-0.2, 0.98]],
        Ad=[[0.0, 0.0], [0.0, 0.06]],
        B=[[0.0], [0.3]],
        H=[[0.0], [0.05]],
        E1=[[1.0, 0.0]],
        E2=[[0.0]],
        Ed=[[0.0, 0.0]],
        uncertainty={"kind": "cos"},
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=120,
        name="random_delay_oscillator",
    )


def random_delay_two_input() -> Plant:
    """2 states, 2 inputs, unstable, Rand[1, 3], i.i.d. random F(k) on the coupling."""
    return linear_plant(
        A=[[1.05, 0.1], [0.05, 1.02]],
        Ad=[[0.05, 0.0], [0.0, 0.05]],
        B=[[1.0, 0.0], [0.2, 0.6]],
        H=[[0.05], [0.05]],
        E1=[[1.0, 1.0]],
        E2=[[0.0, 0.0]],
        Ed=[[0.0, 0.0]],
        uncertainty={"kind": "random", "seed": 7},
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=60,
        name="random_delay_two_input",
    )
