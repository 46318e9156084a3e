"""The suite's plants of strong uncertainty: the spread of x(k+1) the data show is large.

Every other plant of :mod:`dhp_torch.benchmarks.plants` has an uncertainty |H F E| of at most 0.1
against a nominal of order 1. These were added after the first split, each before any setting was
measured on it, to tell whether planning with the spread pays where the data show a large one.
"""

from __future__ import annotations

from dhp_torch.dynamics.builders import linear_plant
from dhp_torch.plants import Plant


# Added on 2026-12-24, before any setting was measured on them: one of the two went to each half by
# random.Random(36) (the pair shuffled, the first to the development half).
def uncertain_gain_random() -> Plant:
    """2 states, unstable, an input gain uncertain by ±80 % (0.5 ± 0.4, i.i.d. random F(k)), τ = 2."""
    return linear_plant(
        A=[[1.0, 0.15], [-0.1, 1.0]],
        Ad=[[0.05, 0.0], [0.0, 0.05]],
        B=[[0.0], [0.5]],
        H=[[0.0], [0.4]],
        E1=[[0.1, 0.0]],
        E2=[[1.0]],
        Ed=[[0.0, 0.0]],
        uncertainty={"kind": "random", "seed": 5},
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=80,
        name="uncertain_gain_random",
    )


def uncertain_chain_cos() -> Plant:
    """3 states, unstable, input gain and coupling uncertain by ±60 % (F(k) = cos k), τ = 1."""
    return linear_plant(
        A=[[0.95, 0.2, 0.0], [0.0, 0.98, 0.2], [0.0, 0.0, 1.03]],
        Ad=[[0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05]],
        B=[[0.0], [0.0], [1.0]],
        H=[[0.0], [0.3], [0.6]],
        E1=[[0.0, 0.0, 0.5]],
        E2=[[1.0]],
        Ed=[[0.0, 0.0, 0.0]],
        uncertainty={"kind": "cos"},
        x0=[1.0, 0.0, -1.0],
        gamma2=0.1,
        horizon=80,
        name="uncertain_chain_cos",
    )


# Added later on 2026-12-24, before any setting was measured on them: the two above turned out to be plants
# where planning with the spread hardly pays (the stochastic LQR that knows the law is within 0.4 % of
# the certainty-equivalent LQR), unlike Example 1, whose input gain 1 + cos k reaches zero. Six plants
# of that kind were written and kept if their stochastic LQR is at least 5 % below the nominal augmented
# LQR (J from φ on the true plant, `references`); three were (−20 %, −15 %, −5.7 %), and
# random.Random(37) shuffled them and dealt them alternately, the first to the development half.


def gain_zero_three_cos() -> Plant:
    """3 states, unstable, an input gain 1 + cos k that reaches zero and a coupling 0.2 cos k, τ = 2."""
    return linear_plant(
        A=[[0.9, 0.3, 0.0], [0.0, 0.95, 0.3], [0.0, -0.2, 1.05]],
        Ad=[[0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.1]],
        B=[[0.0], [0.0], [1.0]],
        H=[[0.0, 0.2], [0.0, 0.0], [1.0, 0.0]],
        E1=[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        E2=[[1.0], [0.0]],
        Ed=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        uncertainty={"kind": "cos"},
        x0=[1.0, 0.0, -1.0],
        gamma2=0.1,
        horizon=100,
        name="gain_zero_three_cos",
    )


def gain_zero_scalar_unstable() -> Plant:
    """1 state, unstable, an input gain 1 + sin k that reaches zero, τ = 2."""
    return linear_plant(
        A=[[1.2]],
        Ad=[[0.1]],
        B=[[1.0]],
        H=[[1.0]],
        E1=[[0.0]],
        E2=[[1.0]],
        Ed=[[0.0]],
        uncertainty={"kind": "sin"},
        x0=[1.0],
        gamma2=0.1,
        horizon=60,
        name="gain_zero_scalar_unstable",
    )


def gain_zero_coupled_cos() -> Plant:
    """2 states, unstable, an input gain 1 + cos k that reaches zero and a coupling 0.1 cos k, τ = 4."""
    return linear_plant(
        A=[[0.9, 0.4], [-0.2, 1.05]],
        Ad=[[0.1, 0.0], [0.1, 0.1]],
        B=[[0.0], [1.0]],
        H=[[0.1, 0.0], [0.0, 1.0]],
        E1=[[1.0, 0.0], [0.0, 0.0]],
        E2=[[0.0], [1.0]],
        Ed=[[0.0, 0.0], [0.0, 0.0]],
        uncertainty={"kind": "cos"},
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=100,
        name="gain_zero_coupled_cos",
    )
