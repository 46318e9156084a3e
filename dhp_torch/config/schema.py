"""Every key of the ``train`` config: its default and its one-line meaning, one dataclass per group.

:class:`TrainConfig` is the tree ``python -m dhp_torch.train --cfg job`` prints with the default
options (``plant=example1 delay=constant algo=dhp``). The groups a run takes as settings are the
settings classes themselves (:mod:`dhp_torch.config.settings`: ``model``, ``trainer``, ``verify``), each
field's default, meaning and check in one place; the other groups are described here and checked by
what they build (the plant, the delay schedule, the algorithm, the networks). The YAML files of
``configs/`` ship the same values (``tests/test_config_schema.py`` composes them and compares every
leaf); the ``--help`` key lines and docs/config.md are generated from the meanings
(:mod:`dhp_torch.config.reference`). A field marked ``research`` is a research or solver setting
(docs/research/): the shipped YAML leaves it out, so that ``--cfg job`` lists what a user tunes, and
the code's own default applies (the settings classes' are the values here; the constructors of the
algorithm and the networks default to them, which the tests compare). A user still sets one as any key,
``algo.phase=3``: :func:`research_overrides` turns it into Hydra's ``++algo.phase=3``, which adds the key
to the config or sets it where an option file has it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from dhp_torch.config.settings.keys import HELP, RESEARCH, group, key
from dhp_torch.config.settings.model import IdentificationSettings
from dhp_torch.config.settings.trainer import TrainerSettings
from dhp_torch.config.settings.verify import VerifySettings


@dataclass
class UncertaintyConfig:
    """``plant.uncertainty``: the time-varying F(k) of eq. (1)."""

    kind: str = key("cos", "F(k): cos | sin | zero | constant | random")
    value: float = key(1.0, "F's amplitude (constant: its value)")
    seed: int = key(0, "seed of F(k) when kind=random")


@dataclass
class BoxConfig:
    """``plant.box``: the operating box."""

    x: float = key(
        1.5, "half-width of the state box of identification and training (a plant without one: sized)"
    )
    u: float = key(2.0, "half-width of the input box the identification inputs are drawn in")


@dataclass
class PlantConfig:
    """``plant``: Example 1 of the paper (Section 5.1), x(k+1) = (A + ΔA) x + (Ad + ΔAd) x(k−τ) + … u."""

    _target_: str = key("dhp_torch.plants.DelayedLinearPlant", "the plant's class")
    name: str = key("example1", "the plant's name (in run folder names and reports)")
    A: list = key([[0.0, 1.0], [-1.0, 1.0]], "A of eq. (1), n×n")
    Ad: list = key([[0.3, 0.2], [0.2, 0.3]], "Ad of eq. (1), the delayed state's matrix, n×n")
    B: list = key([[0.0], [1.0]], "B of eq. (1), n×m")
    H: list = key([[0.1, 0.0, 0.1], [0.0, 1.0, 0.0]], "H of the uncertainty ΔA = H F E1 …, n×p")
    E1: list = key([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]], "E1 of ΔA = H F E1, p×n")
    E2: list = key([[0.0], [1.0], [0.0]], "E2 of ΔB = H F E2, p×m")
    Ed: list = key([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]], "Ed of ΔAd = H F Ed, p×n")
    uncertainty: UncertaintyConfig = group(UncertaintyConfig, "the time-varying F(k)")
    f: str = key("zero", "the nonlinearity f(x): a name or 'package.module:function'")
    x0: list = key([1.0, -1.0], "the initial state x(0) of the evaluation")
    history: Any = key(None, "φ(s) for −b ≤ s ≤ 0: null = x0 throughout, else a list of states, oldest first")
    horizon: int = key(100, "steps N of the evaluation's closed loop")
    Q: list = key([[1.0, 0.0], [0.0, 1.0]], "state cost weight Q of U(k), eq. (2), n×n")
    R: list = key([[1.0]], "input cost weight R of U(k), eq. (2), m×m")
    gamma2: float = key(0.1, "γ² of the disturbance term of U(k), eq. (2)")
    box: BoxConfig = group(BoxConfig, "the operating box")


@dataclass
class DelayConfig:
    """``delay``: the training delay τ(k) (``delay=constant``)."""

    _target_: str = key("dhp_torch.dynamics.delays.ConstantDelay", "the delay schedule's class")
    tau: int = key(2, "the constant delay τ (the paper trains at τ = 2)")
    unit: str = key("steps", "tau in steps (samples) or time (divided by the plant's dt)")


@dataclass
class CriticConfig:
    """``algo.critic``: F̂(X) = wᵀ tanh(vᵀX), eq. (23); Example 1: 2-8-2."""

    _target_: str = key("dhp_torch.models.networks.CriticNet", "the critic network's class")
    hidden: int = key(8, "hidden tanh units of the critic")
    bias: bool = key(True, "hidden bias and an output anchored at 0: λ̂(0) = 0 exactly")
    init: float = key(0.5, "initial weights uniform in [−init, init]", research=True)
    linear: bool = key(
        False, "a linear part L z beside the tanh layer (the window view needs it)", research=True
    )
    per_delay: bool = key(False, "one linear part per delay of the training schedule", research=True)
    hidden_input: str = key(
        "window",
        "window: the tanh layer reads the whole input; delayed: [x(k), x(k−τ(k))] only",
        research=True,
    )


@dataclass
class ActionConfig:
    """``algo.action``: the action network û; Example 1: 4-8-1."""

    _target_: str = key("dhp_torch.models.networks.ActionNet", "the action network's class")
    hidden: int = key(8, "hidden tanh units of the action")
    bias: bool = key(True, "hidden bias and an output anchored at 0: û(0, 0) = 0 exactly")
    init: float = key(0.5, "initial weights uniform in [−init, init]", research=True)
    linear: bool = key(False, "a linear gain K z beside the tanh layer", research=True)
    per_delay: bool = key(
        False, "one gain K_τ per delay of the training schedule, τ(k) read at run time", research=True
    )


@dataclass
class AlgoConfig:
    """``algo``: iterative DHP (Sections 3-4), ``algo=dhp``."""

    _target_: str = key("dhp_torch.algorithms.dhp.DHP", "the algorithm's class: DHP or HDP")
    state: Any = key(
        None,
        "null (sized: window where the run reads the clock of k, both with one kept under a delay "
        "that changes or a constant τ ≥ 3, else current and the window where it does not converge) | "
        "current: the paper's view x(k), x(k−τ) | window: [x(k), …, x(k−b)]",
    )
    window: Any = key(None, "b of the window view; null = the training delay's bound", research=True)
    action_delayed: bool = key(False, "window view: the action also reads x(k−τ(k))", research=True)
    start: str = key(
        "zero", "V_0 of the iteration: zero (Algorithm 1) | lqr (the model's LQR)", research=True
    )
    derivative: str = key(
        "partial", "partial: eq. (26) as printed; total: adds the ∂u/∂x(k) path", research=True
    )
    costate: Any = key(
        None, "what the critic learns: null (the view's own) | window | current | lookahead", research=True
    )
    uncertainty: Any = key(
        None,
        "the targets: null (sized: ensemble where the data's spread of x(k+1) is large, else none) | "
        "none (certainty equivalence) | expected | worst_case | ensemble",
    )
    draws: int = key(8, "expected: values of F per training state", research=True)
    distribution: str = key(
        "scalar", "the law of F assumed: scalar | arcsine | diagonal | ball", research=True
    )
    adversary_steps: int = key(
        3, "worst_case: conditional-gradient steps of the adversary on F", research=True
    )
    draw_seed: int = key(0, "seed of the Monte Carlo draws of F (diagonal, ball)", research=True)
    models: int = key(5, "ensemble: members of the probabilistic model ensemble", research=True)
    phase: Any = key(
        None,
        "≥ 1: phase-aware, networks read the clock [cos ωk, sin ωk] up to this harmonic; 0: no clock; "
        "null (sized): 2 where the run plans with the spread and the samples show a period of F(k)",
        research=True,
    )
    omega: Any = key(None, "the clock's ω; null = learnt from the identification samples", research=True)
    critic: CriticConfig = group(CriticConfig, "the critic network")
    action: ActionConfig = group(ActionConfig, "the action network")


@dataclass
class LoggerConfig:
    """``logger``: TensorBoard event files in the run folder."""

    enabled: bool = key(True, "write TensorBoard events (tensorboard --logdir outputs)")


@dataclass
class EvalConfig:
    """``eval``: how the trained controller is evaluated."""

    dual_mode: Any = key(None, "{weight, radius, newton_steps}: evaluate the dual-mode law", research=True)
    figures: bool = key(
        True, "draw states.png (delay.png); false: trajectory.csv and metrics.json only", research=True
    )


@dataclass
class TrainConfig:
    """The ``train`` app's config (``configs/train.yaml``), its groups at their default options."""

    plant: PlantConfig = group(PlantConfig, "the plant of eq. (1), its cost weights and box")
    delay: DelayConfig = group(
        DelayConfig, "the training delay τ(k); delay@eval.delay=<option> evaluates under another"
    )
    algo: AlgoConfig = group(AlgoConfig, "what to train (dhp, hdp) or design (a classical comparator)")
    model: IdentificationSettings = group(IdentificationSettings, "identification of the model network")
    trainer: TrainerSettings = group(TrainerSettings, "the iteration of Algorithm 1")
    verify: VerifySettings = group(VerifySettings, "each iterate's controller checked on the model")
    logger: LoggerConfig = group(LoggerConfig, "TensorBoard")
    seed: int = key(0, "the run's seed (member j of an ensemble: seed + j)")
    sizing: str = key(
        "plant",
        "a plant.box and trainer.i_max not given: sized from the plant | paper: ±1.5/±2 (a recording: "
        "its range) and 40 iterations, Algorithm 1 as Tables 1-3 run it",
    )
    ensemble: int = key(1, "members seed … seed+ensemble−1 trained in one process, as batched networks")
    threads: Any = key(None, "torch threads: null = one per job")
    device: str = key("cpu", "cpu | cuda")
    train_cache: Any = key(None, "a folder: reuse a training across evaluation settings")
    eval: EvalConfig = group(EvalConfig, "the evaluation")
    resume: bool = key(False, "go on with the killed or interrupted training in hydra.run.dir")


@dataclass(frozen=True)
class Key:
    """One leaf of the config: its full dotted ``path``, ``default``, ``meaning`` and whether ``research``."""

    path: str
    default: Any
    meaning: str
    research: bool


def leaves(cls: type = TrainConfig, prefix: str = "") -> Iterator[Key]:
    """Every leaf key of ``cls`` by full dotted path, in the order of the fields."""
    instance = cls()
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(value):
            yield from leaves(type(value), path + ".")
        else:
            yield Key(path, value, f.metadata[HELP], f.metadata[RESEARCH])


def groups(cls: type = TrainConfig) -> dict[str, str]:
    """The groups of ``cls`` (``plant``, ``algo.critic``, …) with their one-line meanings."""
    out: dict[str, str] = {}

    def visit(c: type, prefix: str) -> None:
        for f in dataclasses.fields(c):
            if dataclasses.is_dataclass(
                f.default_factory if f.default_factory is not dataclasses.MISSING else None
            ):
                out[prefix + f.name] = f.metadata[HELP]
                visit(f.default_factory, prefix + f.name + ".")

    visit(cls, "")
    return out


def research_keys() -> frozenset[str]:
    """The full dotted paths of the research settings (not in the shipped YAML)."""
    return frozenset(k.path for k in leaves() if k.research)


def research_overrides(overrides: Sequence[str]) -> list[str]:
    """``overrides`` with each plain ``key=value`` of a research key written ``++key=value``.

    Hydra refuses ``algo.phase=3`` for a key the composed config does not have; ``++`` adds it, or sets
    it where an option file (``algo=dhp_window``'s ``critic.linear``) or an experiment has it.
    Anything else (``+key``, ``~key``, ``group=option``, flags) is kept as it is.
    """
    research = research_keys()
    out = []
    for text in overrides:
        key, eq, _ = text.partition("=")
        out.append(f"++{text}" if eq and key in research else text)
    return out


PAPER_I_MAX = 40
"""The paper's examples' iteration budget: the tables' presets and the research scripts set it."""


def paper_budget(overrides: Sequence[str]) -> list[str]:
    """``["trainer.i_max=40"]`` unless ``overrides`` set ``trainer.i_max`` (or ``i_max``) themselves: the
    research scripts measured their published numbers at the paper's budget, not the sized one."""
    if any(text.lstrip("+").partition("=")[0] in ("trainer.i_max", "i_max") for text in overrides):
        return []
    return [f"trainer.i_max={PAPER_I_MAX}"]


def defaults(cls: type = TrainConfig) -> dict[str, Any]:
    """The defaults of ``cls`` as a plain nested mapping, as ``--cfg job`` prints them."""
    return dataclasses.asdict(cls())
