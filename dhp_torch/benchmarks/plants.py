"""The suite's plants: eq. (1) varied on purpose, two recordings and one Gymnasium env (issue 35).

Every plant of equations is a module-level function without arguments that returns the true plant,
so that ``plant.simulator="dhp_torch.benchmarks.plants:<name>"`` evaluates a controller trained from
recorded data on it, and its first docstring line says what the plant varies. :data:`SUITE` lists
every benchmark with the claims the tests check from the plant's own matrices (n, m, τ, open-loop
stability, the kind of F(k) and of f).

The split into :data:`DEVELOPMENT` and :data:`HELD_OUT` was fixed on 2026-12-23, before any setting
was tuned on the suite, by a seeded shuffle (``random.Random(35)``) within each kind of benchmark
(equations, data, env), with the issue's named cases dealt alternately so that both halves hold some.
Defaults may be chosen on DEVELOPMENT only; HELD_OUT is only ever reported. Two plants of strong
uncertainty (``uncertain_gain_random``, ``uncertain_chain_cos``) were added on 2026-12-24, before any
setting was measured on them, one to each half by ``random.Random(36)``; three whose input gain reaches
zero (``gain_zero_…``, :mod:`dhp_torch.benchmarks.uncertain`) later that day, two to the development
half and one to the held-out half by ``random.Random(37)``; four under a varying delay
(``random_delay_…``, :mod:`dhp_torch.benchmarks.varying`) on the same day, two to each half by
``random.Random(38)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from dhp_torch.benchmarks import dynamics
from dhp_torch.benchmarks.uncertain import (
    gain_zero_coupled_cos,
    gain_zero_scalar_unstable,
    gain_zero_three_cos,
    uncertain_chain_cos,
    uncertain_gain_random,
)
from dhp_torch.benchmarks.varying import (
    RAND_1_3,
    RAND_1_5,
    RAND_2_5,
    random_delay_chain,
    random_delay_oscillator,
    random_delay_scalar,
    random_delay_two_input,
)
from dhp_torch.dynamics.builders import linear_plant
from dhp_torch.plants import Plant

KINDS = ("equations", "data", "env")
"""Where a benchmark's training data comes from: the equations, a recording of a plant, an env."""


@dataclass(frozen=True)
class Benchmark:
    """One plant of the suite and what it claims to be.

    Attributes
    ----------
    name
        Its name in the table and in ``plants=…``.
    build
        The true plant (a function of this module): what J*, the LQR and every evaluation use.
    delay
        τ(k) of training and evaluation: an int, or ``{"a", "b", "seed"}`` for Rand[a, b].
    kind
        ``equations`` (trained on the plant), ``data`` (on a recording of it), ``env`` (``DHP.from_env``).
    stable
        Whether the nominal delay-augmented open loop is stable (spectral radius < 1).
    F, f
        The kind of F(k) (``plant.uncertainty.kind``) and of the nonlinear term f.
    named
        One of the issue's own cases.
    """

    name: str
    build: Callable[[], Plant]
    delay: int | dict
    kind: str
    stable: bool
    F: str
    f: str
    named: bool = False

    @property
    def description(self) -> str:
        """The first line of the plant function's docstring (data/env: what is recorded, and how)."""
        line = (self.build.__doc__ or "").strip().splitlines()[0]
        if self.kind == "data":
            return f"{line} Trained from 500 recorded random-input episodes of 20 steps."
        if self.kind == "env":
            return f"{line} Trained by DHP.from_env on its DelayedPlantEnv (x(k) observed)."
        return line

    @property
    def simulator(self) -> str:
        """The true plant as ``plant.simulator`` names it."""
        return f"{__name__}:{self.build.__name__}"


# --- the plants of equations -------------------------------------------------------------------


def slow_unstable4() -> Plant:
    """4 states, one slow unstable mode (1.02), τ = 3, i.i.d. random F(k): the issue's first case."""
    return linear_plant(
        A=[[1.02, 0.1, 0.0, 0.0], [0.0, 0.9, 0.1, 0.0], [0.0, 0.0, 0.8, 0.1], [0.0, 0.0, 0.0, 0.7]],
        Ad=[[0.02, 0.0, 0.0, 0.0], [0.0, 0.05, 0.0, 0.0], [0.0, 0.0, 0.05, 0.0], [0.0, 0.0, 0.0, 0.05]],
        B=[[0.0], [0.0], [0.2], [1.0]],
        H=[[0.1], [0.0], [0.0], [0.1]],
        E1=[[1.0, 0.0, 0.0, 0.0]],
        E2=[[0.5]],
        Ed=[[0.0, 0.0, 0.0, 0.0]],
        uncertainty={"kind": "random", "seed": 3},
        x0=[1.0, -0.5, 0.5, -1.0],
        gamma2=0.1,
        horizon=170,
        name="slow_unstable4",
    )


def weak_pendulum() -> Plant:
    """Pendulum-like, weak actuation B = [0, 0.1]ᵀ, sin nonlinearity, τ = 2: the issue's second case."""
    return linear_plant(
        A=[[1.0, 0.1], [0.1, 0.98]],
        Ad=[[0.0, 0.0], [0.02, 0.0]],
        B=[[0.0], [0.1]],
        H=[[0.0], [0.05]],
        E1=[[1.0, 0.0]],
        E2=[[0.0]],
        Ed=[[0.0, 0.0]],
        uncertainty={"kind": "cos"},
        f=dynamics.pendulum_sin,
        x0=[1.1, 0.0],
        gamma2=0.1,
        horizon=100,
        name="weak_pendulum",
    )


def scalar_unstable_tau4() -> Plant:
    """A scalar unstable plant (a = 1.05) at τ = 4 with F(k) = cos k: the issue's third case."""
    return linear_plant(
        A=[[1.05]],
        Ad=[[0.05]],
        B=[[1.0]],
        H=[[0.1]],
        E1=[[1.0]],
        E2=[[0.2]],
        Ed=[[0.0]],
        uncertainty={"kind": "cos"},
        x0=[1.0],
        gamma2=0.1,
        horizon=60,
        name="scalar_unstable_tau4",
    )


def three_state_two_input() -> Plant:
    """3 states, 2 inputs, unstable, F(k) = sin k, τ = 2: the issue's fourth case."""
    return linear_plant(
        A=[[1.0, 0.2, 0.0], [0.0, 0.9, 0.3], [0.1, 0.0, 1.05]],
        Ad=[[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.05, 0.1]],
        B=[[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]],
        H=[[0.1], [0.1], [0.1]],
        E1=[[1.0, 0.0, 1.0]],
        E2=[[0.5, 0.5]],
        Ed=[[0.0, 0.0, 0.0]],
        uncertainty={"kind": "sin"},
        x0=[1.0, -1.0, 1.0],
        gamma2=0.1,
        horizon=60,
        name="three_state_two_input",
    )


def strong_bilinear_cubic() -> Plant:
    """2 states with a strong bilinear and cubic f, F = constant, τ = 2: the issue's fifth case."""
    return linear_plant(
        A=[[0.9, 0.3], [-0.2, 1.0]],
        Ad=[[0.1, 0.0], [0.0, 0.1]],
        B=[[0.0], [1.0]],
        H=[[0.1], [0.1]],
        E1=[[1.0, 0.0]],
        E2=[[0.0]],
        Ed=[[0.0, 1.0]],
        uncertainty={"kind": "constant", "value": 0.5},
        f=dynamics.bilinear_cubic,
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=60,
        name="strong_bilinear_cubic",
    )


def fast_stable_tau1() -> Plant:
    """A fast, stable 2-state plant with strong actuation, τ = 1, F = constant, linear f."""
    return linear_plant(
        A=[[0.5, 0.2], [0.0, 0.4]],
        Ad=[[0.1, 0.0], [0.1, 0.1]],
        B=[[1.0], [2.0]],
        H=[[0.1], [0.1]],
        E1=[[1.0, 1.0]],
        E2=[[0.2]],
        Ed=[[0.0, 0.0]],
        uncertainty={"kind": "constant", "value": -0.8},
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=30,
        name="fast_stable_tau1",
    )


def tanh_oscillator_tau3() -> Plant:
    """A lightly damped oscillator with a saturating (tanh) restoring force, τ = 3, F = 0."""
    return linear_plant(
        A=[[1.0, 0.2], [-0.2, 0.95]],
        Ad=[[0.0, 0.0], [0.05, 0.0]],
        B=[[0.0], [0.5]],
        f=dynamics.tanh_saturation,
        x0=[1.0, 0.5],
        gamma2=0.1,
        horizon=80,
        name="tanh_oscillator_tau3",
    )


def six_state_three_input() -> Plant:
    """6 states, 3 inputs, three coupled stable pairs, τ = 1, F = 0, linear f: the largest plant."""
    return linear_plant(
        A=[
            [0.85, 0.2, 0.0, 0.0, 0.0, 0.0],
            [-0.1, 0.85, 0.1, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.85, 0.2, 0.0, 0.0],
            [0.0, 0.0, -0.1, 0.85, 0.1, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.85, 0.2],
            [0.1, 0.0, 0.0, 0.0, -0.1, 0.85],
        ],
        Ad=[[0.05 if i == j else 0.0 for j in range(6)] for i in range(6)],
        B=[
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
        ],
        x0=[1.0, 0.0, -1.0, 0.0, 0.5, 0.0],
        gamma2=0.1,
        horizon=60,
        name="six_state_three_input",
    )


def random_delay_cos() -> Plant:
    """An unstable 2-state plant under a random delay Rand[1, 4], F(k) = cos k, linear f."""
    return linear_plant(
        A=[[1.0, 0.1], [0.0, 1.02]],
        Ad=[[0.05, 0.0], [0.0, 0.05]],
        B=[[0.0], [1.0]],
        H=[[0.1], [0.1]],
        E1=[[1.0, 0.0]],
        E2=[[0.2]],
        Ed=[[0.0, 1.0]],
        uncertainty={"kind": "cos"},
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=120,
        name="random_delay_cos",
    )


def slow_stable_tau6() -> Plant:
    """A slow, stable, weakly actuated 2-state plant at τ = 6, F(k) = sin k, linear f."""
    return linear_plant(
        A=[[0.97, 0.05], [0.0, 0.96]],
        Ad=[[0.0, 0.0], [0.01, 0.01]],
        B=[[0.0], [0.1]],
        H=[[0.0], [0.05]],
        E1=[[0.0, 1.0]],
        E2=[[0.5]],
        Ed=[[0.0, 0.0]],
        uncertainty={"kind": "sin"},
        x0=[1.0, -1.0],
        gamma2=0.1,
        horizon=160,
        name="slow_stable_tau6",
    )


def cubic_strong_actuation() -> Plant:
    """3 states, unstable, strong actuation (B up to 2), a hardening cubic f, τ = 2, F(k) = cos k."""
    return linear_plant(
        A=[[1.05, 0.3, 0.0], [0.0, 0.9, 0.3], [0.0, 0.0, 0.8]],
        Ad=[[0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05]],
        B=[[0.5], [0.5], [2.0]],
        H=[[0.1], [0.0], [0.1]],
        E1=[[1.0, 0.0, 0.0]],
        E2=[[0.2]],
        Ed=[[0.0, 0.0, 0.0]],
        uncertainty={"kind": "cos"},
        f=dynamics.cubic_hardening,
        x0=[1.0, -1.0, 0.5],
        gamma2=0.1,
        horizon=60,
        name="cubic_strong_actuation",
    )


def five_state_two_input() -> Plant:
    """5 states, 2 inputs, a saturating chain coupling, τ = 2, i.i.d. random F(k)."""
    return linear_plant(
        A=[
            [0.95, 0.2, 0.0, 0.0, 0.0],
            [0.0, 0.9, 0.2, 0.0, 0.0],
            [0.0, 0.0, 1.01, 0.2, 0.0],
            [0.0, 0.0, 0.0, 0.9, 0.2],
            [0.0, 0.0, 0.0, 0.0, 0.85],
        ],
        Ad=[[0.05 if i == j else 0.0 for j in range(5)] for i in range(5)],
        B=[[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 1.0]],
        H=[[0.1], [0.0], [0.1], [0.0], [0.0]],
        E1=[[0.0, 0.0, 1.0, 0.0, 0.0]],
        E2=[[0.5, 0.0]],
        Ed=[[0.0, 0.0, 0.0, 0.0, 0.0]],
        uncertainty={"kind": "random", "seed": 5},
        f=dynamics.tanh_chain,
        x0=[1.0, 0.0, -1.0, 0.0, 1.0],
        gamma2=0.1,
        horizon=80,
        name="five_state_two_input",
    )


def scalar_stable_tau5() -> Plant:
    """A scalar stable plant (a = 0.9) with a strong delayed term at τ = 5, F = constant."""
    return linear_plant(
        A=[[0.9]],
        Ad=[[0.08]],
        B=[[0.5]],
        H=[[0.1]],
        E1=[[1.0]],
        E2=[[0.0]],
        Ed=[[0.5]],
        uncertainty={"kind": "constant", "value": 0.5},
        x0=[1.0],
        gamma2=0.1,
        horizon=60,
        name="scalar_stable_tau5",
    )


def bilinear_delayed_tau3() -> Plant:
    """3 states, marginally unstable, a bilinear term in x(k) and x(k−τ), τ = 3, F(k) = cos k."""
    return linear_plant(
        A=[[1.0, 0.2, 0.0], [0.0, 0.95, 0.2], [-0.05, 0.0, 0.9]],
        Ad=[[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 0.05]],
        B=[[0.0], [0.5], [1.0]],
        H=[[0.0], [0.1], [0.1]],
        E1=[[0.0, 1.0, 0.0]],
        E2=[[0.3]],
        Ed=[[0.0, 0.0, 0.0]],
        uncertainty={"kind": "cos"},
        f=dynamics.bilinear_delayed,
        x0=[1.0, 0.0, -1.0],
        gamma2=0.1,
        horizon=100,
        name="bilinear_delayed_tau3",
    )


# --- the suite ---------------------------------------------------------------------------------

RANDOM_DELAY = {"a": 1, "b": 4, "seed": 0}
"""Rand[1, 4] of ``random_delay_cos``, seeded: every controller and J* see the same τ(k)."""

_EQUATIONS = (
    Benchmark("slow_unstable4", slow_unstable4, 3, "equations", False, "random", "linear", named=True),
    Benchmark("weak_pendulum", weak_pendulum, 2, "equations", False, "cos", "sin", named=True),
    Benchmark(
        "scalar_unstable_tau4", scalar_unstable_tau4, 4, "equations", False, "cos", "linear", named=True
    ),
    Benchmark(
        "three_state_two_input", three_state_two_input, 2, "equations", False, "sin", "linear", named=True
    ),
    Benchmark(
        "strong_bilinear_cubic",
        strong_bilinear_cubic,
        2,
        "equations",
        False,
        "constant",
        "bilinear+cubic",
        named=True,
    ),
    Benchmark("fast_stable_tau1", fast_stable_tau1, 1, "equations", True, "constant", "linear"),
    Benchmark("tanh_oscillator_tau3", tanh_oscillator_tau3, 3, "equations", True, "zero", "tanh"),
    Benchmark("six_state_three_input", six_state_three_input, 1, "equations", True, "zero", "linear"),
    Benchmark("random_delay_cos", random_delay_cos, RANDOM_DELAY, "equations", False, "cos", "linear"),
    Benchmark("slow_stable_tau6", slow_stable_tau6, 6, "equations", True, "sin", "linear"),
    Benchmark("cubic_strong_actuation", cubic_strong_actuation, 2, "equations", False, "cos", "cubic"),
    Benchmark("five_state_two_input", five_state_two_input, 2, "equations", False, "random", "tanh"),
    Benchmark("scalar_stable_tau5", scalar_stable_tau5, 5, "equations", True, "constant", "linear"),
    Benchmark("bilinear_delayed_tau3", bilinear_delayed_tau3, 3, "equations", False, "cos", "bilinear"),
    Benchmark("uncertain_gain_random", uncertain_gain_random, 2, "equations", False, "random", "linear"),
    Benchmark("uncertain_chain_cos", uncertain_chain_cos, 1, "equations", False, "cos", "linear"),
    Benchmark("gain_zero_three_cos", gain_zero_three_cos, 2, "equations", False, "cos", "linear"),
    Benchmark("gain_zero_scalar_unstable", gain_zero_scalar_unstable, 2, "equations", False, "sin", "linear"),
    Benchmark("gain_zero_coupled_cos", gain_zero_coupled_cos, 4, "equations", False, "cos", "linear"),
    Benchmark(
        "random_delay_oscillator", random_delay_oscillator, RAND_1_5, "equations", False, "cos", "linear"
    ),
    Benchmark("random_delay_chain", random_delay_chain, RAND_2_5, "equations", False, "zero", "tanh"),
    Benchmark("random_delay_scalar", random_delay_scalar, RAND_1_3, "equations", False, "sin", "linear"),
    Benchmark(
        "random_delay_two_input", random_delay_two_input, RAND_1_3, "equations", False, "random", "linear"
    ),
)
_BY_NAME = {b.name: b for b in _EQUATIONS}


def _from(kind: str, source: str) -> Benchmark:
    """The benchmark ``<kind>_<source>``: the plant of equations ``source`` reached through data or an env."""
    b = _BY_NAME[source]
    return Benchmark(f"{kind}_{source}", b.build, b.delay, kind, b.stable, b.F, b.f)


SUITE: dict[str, Benchmark] = {
    b.name: b
    for b in (
        *_EQUATIONS,
        _from("data", "three_state_two_input"),
        _from("data", "tanh_oscillator_tau3"),
        _from("env", "strong_bilinear_cubic"),
        _from("env", "fast_stable_tau1"),
    )
}
"""Every benchmark by name, in the table's order within each half."""

# Fixed on 2026-12-23, before any setting was tuned on the suite: within each group (the named
# cases, the other plants of equations, the recordings, the envs) a shuffle by random.Random(35), then
# dealt alternately into the two halves. Defaults may be chosen on DEVELOPMENT only; HELD_OUT is only
# ever reported. Do not move a plant between the halves. The two plants of strong uncertainty were added
# on 2026-12-24, one to each half by random.Random(36), before any setting was measured on them; the
# three gain_zero_… plants later that day, by random.Random(37) (see dhp_torch/benchmarks/uncertain.py);
# the four random_delay_… plants that day too, by random.Random(38) (dhp_torch/benchmarks/varying.py).
DEVELOPMENT: tuple[str, ...] = (
    "three_state_two_input",
    "slow_unstable4",
    "strong_bilinear_cubic",
    "tanh_oscillator_tau3",
    "fast_stable_tau1",
    "bilinear_delayed_tau3",
    "slow_stable_tau6",
    "uncertain_gain_random",
    "gain_zero_three_cos",
    "gain_zero_scalar_unstable",
    "random_delay_oscillator",
    "random_delay_chain",
    "data_three_state_two_input",
    "env_fast_stable_tau1",
)
HELD_OUT: tuple[str, ...] = (
    "weak_pendulum",
    "scalar_unstable_tau4",
    "five_state_two_input",
    "cubic_strong_actuation",
    "scalar_stable_tau5",
    "random_delay_cos",
    "six_state_three_input",
    "uncertain_chain_cos",
    "gain_zero_coupled_cos",
    "random_delay_scalar",
    "random_delay_two_input",
    "data_tanh_oscillator_tau3",
    "env_strong_bilinear_cubic",
)
HALVES: dict[str, tuple[str, ...]] = {"development": DEVELOPMENT, "held_out": HELD_OUT}
"""``half=…`` of the command; ``all`` is both, development first."""
