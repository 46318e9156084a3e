"""The extension point (:mod:`dhp_torch.core.registry`): families of parts chosen by name, the core's
members, the research variants' and a user's own."""

from __future__ import annotations

import copy
import sys

import pandas as pd
import pytest
import torch

from dhp_torch import DHP as DHP_AGENT
from dhp_torch import train
from dhp_torch.algorithms.adp import WEIGHINGS
from dhp_torch.algorithms.dhp import COSTATES, DHP, CurrentCostate
from dhp_torch.api import load
from dhp_torch.config import ConfigError
from dhp_torch.core.labels import COLUMN_LABELS, method_label
from dhp_torch.core.registry import Family
from dhp_torch.dynamics.clock import OMEGA_FIT, OMEGA_FITS, rotate
from dhp_torch.dynamics.delays import ConstantDelay
from dhp_torch.dynamics.reads import ACTION_READS
from dhp_torch.dynamics.sampling import BoxStates
from dhp_torch.dynamics.state import COLUMNS, build_state
from dhp_torch.models import lm
from dhp_torch.models.features import FEATURES
from dhp_torch.models.identification import IdentificationSettings, identify_model
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.models.parts import LINEAR_PARTS
from dhp_torch.plants.model import ModelPlant
from dhp_torch.report.page import knows_table
from dhp_torch.report.records import knows
from dhp_torch.runs.checkpoint import MODEL_FILE
from dhp_torch.training.warm_start import check_start
from dhp_torch.variants.phase import HarmonicFeatures
from tests import apps
from tests.helpers import box_batch, exact_linear_model, known_answer_plant, linear_net
from tests.test_analysis import SMALL
from tests.test_api import TINY as TINY_AGENT
from tests.test_train import FAST

SMALL_ANALYSIS = {**SMALL, "iterations": 3}  # the linearisation is asked about here, not the bound J*


def test_an_unknown_name_is_one_line_naming_the_key_and_the_allowed_names():
    family = Family("algo.thing")
    family.register("first")(object)
    family.register("second")(object)
    with pytest.raises(ConfigError) as info:
        family.get("third")
    assert info.value.key == "algo.thing"
    assert str(info.value) == "config key 'algo.thing': unknown option 'third'; allowed: first, second"
    assert family.get("second") is object and family.names() == ("first", "second")


def test_a_name_registers_once():
    family = Family("algo.thing")
    family.register("first")(int)
    with pytest.raises(ValueError, match="'first' is registered already"):
        family.register("first")(float)
    family.unregister("first")
    assert "first" not in family and family.register("first")(float) is float


def test_the_core_and_the_variants_have_registered_their_members():
    """The core's forms where it defines them, the research variants' from dhp_torch.variants (which
    the API, imported by the tests' conftest, imports)."""
    assert COSTATES.names() == ("window", "current", "lookahead")
    assert "over_delays" in WEIGHINGS
    assert OMEGA_FIT in OMEGA_FITS


def test_the_app_refuses_an_unknown_costate_in_one_line_with_exit_2(tmp_path):
    run = tmp_path / "run"
    proc = apps.run(  # a fresh app: the members this module registers are not among the allowed
        [sys.executable, "-m", "dhp_torch.train", "algo.costate=mine", "threads=1", f"hydra.run.dir={run}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.strip() == (
        "error: config key 'algo.costate': unknown option 'mine'; allowed: window, current, lookahead"
    )
    assert not run.exists() or not any(run.iterdir())


@pytest.fixture
def halved():
    """A user's own costate: the paper's target, halved, counting its calls."""
    calls = []

    @COSTATES.register("halved")
    class Halved(CurrentCostate):
        def target(self, algorithm, critic, model, action, batch):
            calls.append(batch.window.shape)
            return 0.5 * super().target(algorithm, critic, model, action, batch)

    yield calls
    COSTATES.unregister("halved")


def test_a_users_costate_is_the_one_the_algorithm_calls(halved):
    plant, delay = known_answer_plant(), ConstantDelay(2)
    mine, paper = DHP(plant, delay, costate="halved"), DHP(plant, delay)
    g = torch.Generator().manual_seed(3)
    M = torch.rand(2, 2, generator=g, dtype=torch.float64) - 0.5
    K = torch.rand(1, 4, generator=g, dtype=torch.float64) - 0.5
    critic, action = linear_net(CriticNet, M), linear_net(ActionNet, K)
    batch = box_batch(plant, delay, paper.window_len, count=16, seed=2)
    model = exact_linear_model(*plant.nominal_linear())
    want = paper.critic_target(critic, model, action, batch)
    torch.testing.assert_close(mine.critic_target(critic, model, action, batch), 0.5 * want, rtol=0, atol=0)
    assert len(halved) == 1 and mine.critic_dim == paper.critic_dim == 2


def test_a_users_costate_is_chosen_by_its_config_key(halved, compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*FAST, "algo.costate=halved", "logger.enabled=false"])
    train.run(cfg, out_dir=tmp_path)
    assert halved  # the trainer's critic targets came from the user's member
    assert (tmp_path / "networks.pt").exists()


@pytest.fixture
def doubled():
    """A user's own phase-aware features in place of the variant's: the same anchor, Φ doubled, counting
    the calls (the variant's member is put back after the test, last as it was registered)."""
    calls = []
    variant = FEATURES.get("harmonic")

    class Doubled(variant):
        def features(self, X):
            calls.append("features")
            return 2 * super().features(X)

        def anchor_inputs(self, net, Xt):
            calls.append("anchor")
            return super().anchor_inputs(net, Xt)

    FEATURES.unregister("harmonic")
    FEATURES.register("harmonic")(Doubled)
    yield calls
    FEATURES.unregister("harmonic")
    FEATURES.register("harmonic")(variant)


def _phase_data(d: int = 3):
    """Clocked inputs [x, cos θ, sin θ] ``(1, 40, d + 2)`` and targets ``(1, 40, d)``."""
    g = torch.Generator().manual_seed(5)
    theta = torch.rand(1, 40, 1, generator=g, dtype=torch.float64) * 6.28
    x = torch.rand(1, 40, d, generator=g, dtype=torch.float64) * 2 - 1
    return torch.cat((x, theta.cos(), theta.sin()), -1), torch.randn(
        1, 40, d, generator=g, dtype=torch.float64
    )


def test_the_features_a_network_multiplies_are_its_familys_member(doubled):
    """FEATURES is asked by the network for Φ and by the Gauss–Newton fit for the anchor: a user's
    member with Φ doubled gives the variant's network with its linear part halved."""
    X, T = _phase_data()
    torch.manual_seed(0)
    mine = CriticNet(5, 3, hidden=4, phase=2)
    theirs = copy.deepcopy(mine)
    theirs.features = HarmonicFeatures(2)
    with torch.no_grad():
        mine.l.uniform_(-0.3, 0.3)
        theirs.l.copy_(2 * mine.l)
    assert doubled == []
    torch.testing.assert_close(mine(X[0]), theirs(X[0]), rtol=0, atol=1e-15)
    assert doubled == ["features"]
    lm.fit_least_squares(mine, X, T, max_iter=2)
    assert "anchor" in doubled and doubled.count("features") >= 2


def test_a_phase_aware_network_without_its_member_is_one_line_on_algo_phase():
    variant = FEATURES.get("harmonic")
    FEATURES.unregister("harmonic")
    try:
        with pytest.raises(ConfigError) as info:
            ActionNet(5, 1, phase=1)
    finally:
        FEATURES.register("harmonic")(variant)
    assert str(info.value) == "config key 'algo.phase': unknown option 'harmonic'; allowed: plain"
    assert FEATURES.names() == ("plain", "harmonic")


def test_without_the_variants_imported_the_line_says_where_the_research_members_come_from(monkeypatch):
    """A caller of a low module (a checkpoint loaded directly, a network built by hand) that has not
    imported the variants learns why 'harmonic' is unknown, not that the file is damaged."""
    monkeypatch.delitem(sys.modules, "dhp_torch.variants")
    with pytest.raises(ConfigError) as info:
        FEATURES.get("none-such")
    assert str(info.value).endswith(
        "allowed: plain, harmonic (the research members register when dhp_torch.variants is imported)"
    )


CLOCK_PARTS = (
    *("at_steps", "bind", "append", "info", "step", "model_spec", "stage_cost"),
    *("identify", "judge", "keep", "draw", "attach"),
)
"""What a member of COLUMNS has."""


AROUND_PARTS = (
    *("network_args", "check_model", "model_states", "check_linear", "check_costate", "lqr_start"),
    *("precheck", "growth", "split_obs", "spread", "export_all", "obs_words", "metadata"),
    *("check_steps", "check_obs"),
)
"""What a member of COLUMNS has for the core around the training: networks, checkpoint, model plant,
refusals, analysis, export."""


def _counted(parts: tuple[str, ...], family: Family = COLUMNS, name: str = "clock"):
    """A user's own member in place of the variant's (phase-aware columns: the clock): the same, counting
    which of its ``parts`` the core called (the variant's member is put back after the test)."""
    calls = []
    variant = family.get(name)

    def counting(name):
        def part(*args):
            calls.append(name)
            return getattr(variant, name)(*args)

        return staticmethod(part)

    Counted = type("Counted", (variant,), {part: counting(part) for part in parts})
    family.unregister(name)
    family.register(name)(Counted)
    yield calls
    family.unregister(name)
    family.register(name)(variant)


@pytest.fixture
def counted_clock():
    yield from _counted(CLOCK_PARTS)


@pytest.fixture
def counted_around():
    yield from _counted(AROUND_PARTS)


READS_PARTS = (
    *("width", "action_input", "info", "gains", "lqr_start", "split", "delayed_of", "flat_delayed"),
    "words",
)
"""What a member of ACTION_READS has."""


@pytest.fixture
def counted_reads():
    yield from _counted(READS_PARTS, ACTION_READS, "delayed")


def test_what_a_phase_aware_entry_carries_is_its_familys_member(counted_clock):
    """COLUMNS is asked by the view (its windows, inputs and record), by the model network (its step
    and spec) and by the sources of training states (their draws): a user's member is the one called."""
    n, L, omega = 2, 3, (1.0,)
    view = build_state("window", n, delay_bound=2, phase=1).with_clock(omega)
    assert view.width == n + 2 and view.info()["omega"] == [1.0]
    g = torch.Generator().manual_seed(0)
    window = view.clocked(torch.rand(1, 4, L, n, generator=g, dtype=torch.float64), 5)
    assert window.shape == (1, 4, L, n + 2)
    assert view.critic_input(window).shape == (1, 4, view.critic_in)
    model = ModelNet(n, 1, hidden=3, phase=1, omega=1.0)
    x_next = model(window[:, :, 0], window[:, :, 1], torch.zeros(1, 4, 1, dtype=torch.float64))
    torch.testing.assert_close(x_next[..., n:], rotate(window[:, :, 0, n:], 1.0), rtol=0, atol=1e-15)
    assert model.spec()["omega"] == [1.0]
    source = BoxStates(torch.ones(n, dtype=torch.float64), L, ConstantDelay(2), 4, [g], phased=True)
    source.bind_clock(omega)
    assert source.sample().window.shape == (1, 4, L, n + 2)
    plant = known_answer_plant()
    algorithm = DHP(plant, ConstantDelay(2), state="window", phase=1)
    x, u = window[0, :, 0], torch.ones(4, 1, dtype=torch.float64)
    torch.testing.assert_close(
        algorithm.stage_cost(x, u, x), plant.cost_terms(x[:, :n], u, x[:, :n]), rtol=0, atol=0
    )
    settings = IdentificationSettings(samples=300, iterations=2)
    identify_model(plant, model, torch.Generator().manual_seed(1), settings, omega=0.5)
    assert model.omega == (0.5,)
    assert set(counted_clock) == set(CLOCK_PARTS)


def test_what_the_core_asks_of_a_phase_aware_run_around_its_training_is_its_familys_member(
    counted_around, tmp_path
):
    """The networks, a checkpoint's model, the model plant, the refusals (a costate, the LQR start, a
    sample without a period), the analysis and the export ask COLUMNS: a user's member is the one called.
    A plain run refuses a phase-aware model checkpoint in one line on ``model.checkpoint``."""
    settings = dict(seed=0, state="window", phase=1, **TINY_AGENT)
    agent = DHP_AGENT("example1", 2, **settings)
    agent.learn(tmp_path / "run")
    analysis = agent.analyze(**SMALL_ANALYSIS)
    assert analysis["spectral_radius"]["kind"] == "growth_rate" and analysis["algo"] == "dhp/window"
    record = agent.export(tmp_path / "policy.pt", format="torchscript", unverified=True)
    assert record["input"]["layout"].endswith("then the clock [cos(omega k), sin(omega k)]")
    assert record["input"]["layout"].startswith("[x(k), x(k-1), x(k-2)] newest first")  # b = 2: each
    assert record["max_abs_error"] < 1e-10
    agent.export(tmp_path / "all.pt", format="torchscript", member="all", unverified=True)
    with pytest.raises(ValueError, match="no time-invariant linearisation"):
        ModelPlant(agent.model, agent.plant).nominal_linear()
    with pytest.raises(ConfigError, match=r"not algo\.phase"):
        check_start("lqr", agent.algorithm, True, True)
    checkpoint = str(tmp_path / "run" / MODEL_FILE)
    DHP_AGENT("example1", 2, checkpoint=checkpoint, **settings)
    assert set(counted_around) == set(AROUND_PARTS)
    with pytest.raises(ConfigError) as info:
        DHP_AGENT("example1", 2, checkpoint=checkpoint, **{**settings, "phase": 0})
    assert info.value.key == "model.checkpoint" and "carry 2 columns beside x" in str(info.value)


class MyClockLabels:
    """A user's labels of a phase-aware row: its own words, and a controller that reads no step k."""

    steps = False

    @staticmethod
    def text(phase) -> str:
        return f"my clock of {phase}"

    @staticmethod
    def note(value) -> str:
        return f", my clock={value}"


def test_what_the_labels_say_of_a_phase_aware_row_is_their_familys_member():
    """The run's label, what the controller knows and the report's row of it ask COLUMN_LABELS."""
    variant = COLUMN_LABELS.get("clock")
    COLUMN_LABELS.unregister("clock")
    COLUMN_LABELS.register("clock")(MyClockLabels)
    try:
        label = method_label("dhp_window", phase=3)
        known = knows("dhp", phase=3)
        cells = pd.DataFrame([{"controller": "dhp", "uncertainty": "", "algo.phase": "3", "knows": known}])
        table = knows_table(cells)
    finally:
        COLUMN_LABELS.unregister("clock")
        COLUMN_LABELS.register("clock")(variant)
    assert label == "dhp/window, my clock of 3"
    assert known == knows("dhp")  # no step k read: the samples alone
    assert "| dhp, my clock=3 |" in table
    assert method_label("dhp_window", phase=3) == "dhp/window, phase h=3 (F(k) periodic in k, one clock)"


def test_what_a_window_action_reads_beside_z_is_its_familys_member(counted_reads, tmp_path):
    """The view's action input and record, the analysis's gains, the LQR start's refusal, ``predict``'s
    input and the export ask ACTION_READS for ``algo.action_delayed``: a user's member is the one called."""
    agent = DHP_AGENT("example1", 2, seed=0, state="window", action_delayed=True, **TINY_AGENT)
    agent.learn(tmp_path / "run")
    assert agent.view.info()["delayed"] is True and agent.view.reads.knows_delay
    assert set(agent.analyze(**SMALL_ANALYSIS)["linearization"]["gains"]) == {"0", "1", "2"}
    record = agent.export(tmp_path / "policy.pt", format="torchscript", unverified=True)
    assert record["input"]["layout"].endswith("newest first, then the delayed state")
    assert record["max_abs_error"] < 1e-10
    assert agent.predict([0.0] * 8, unverified=True).shape == (1,)  # [z(k), x(k−τ(k))], b = 2
    with pytest.raises(ConfigError, match=r"not algo\.action_delayed"):
        check_start("lqr", agent.algorithm, True, True)
    assert set(counted_reads) == set(READS_PARTS)


@pytest.fixture
def counted_parts():
    """A user's own linear parts per delay in place of the variant's: the same parts, its own note in the
    report, counting which of its hooks the core called (the variant's member is put back after)."""
    calls = []
    variant = LINEAR_PARTS.get("per_delay")

    class Counted(variant):
        action_note = ", my gains per delay"

        def __init__(self, delays, linear):
            calls.append("init")
            super().__init__(delays, linear)

        @staticmethod
        def from_per_delay(delays):
            calls.append("from_per_delay")
            return variant.from_per_delay(delays)

        @staticmethod
        def spec_args(spec):
            calls.append("spec_args")
            return variant.spec_args(spec)

        @staticmethod
        def network_args(algorithm, role):
            calls.append(f"network_args {role}")
            return variant.network_args(algorithm, role)

        def features(self, Phi, tau):
            calls.append("features")
            return super().features(Phi, tau)

        def spec(self):
            calls.append("spec")
            return super().spec()

        def metadata(self):
            calls.append("metadata")
            return super().metadata()

        def check_taus(self, count):
            calls.append("check_taus")
            return super().check_taus(count)

        @staticmethod
        def check_obs(obs, taus):
            calls.append("check_obs")
            return variant.check_obs(obs, taus)

        def weighing(self, knows):
            calls.append(f"weighing {knows}")
            return super().weighing(knows)

    LINEAR_PARTS.unregister("per_delay")
    LINEAR_PARTS.register("per_delay")(Counted)
    yield calls
    LINEAR_PARTS.unregister("per_delay")
    LINEAR_PARTS.register("per_delay")(variant)


def test_the_linear_parts_per_delay_are_their_familys_member(counted_parts, compose_cfg, tmp_path):
    """The networks (their blocks of Φ, their spec), the pipeline (the schedule's delays for the critic
    and the action), the weighing of eq. (28), the checkpoint, the export and the report ask
    LINEAR_PARTS for ``per_delay``: a user's member is the one called."""
    per_delay = ("++algo.critic.per_delay=true", "++algo.action.linear=true", "++algo.action.per_delay=true")
    overrides = ["algo=dhp_window", "delay=taus1_4", *per_delay, "verify.histories=2"]
    train.run(compose_cfg("train", [*FAST, *overrides]), out_dir=tmp_path / "run")
    trained = {"from_per_delay", "init", "network_args critic", "network_args action", "features", "spec"}
    assert trained | {"weighing True"} <= set(counted_parts)  # the action knows τ(k): each state's own
    counted_parts.clear()
    agent = load(tmp_path / "run")
    assert type(agent.action.parts).__name__ == "Counted" and "spec_args" in counted_parts
    assert agent.action.delays == agent.critic.delays == (1, 2, 3, 4)
    record = agent.export(tmp_path / "policy.pt", format="torchscript", unverified=True)
    assert record["max_abs_error"] < 1e-10
    assert {"metadata", "check_taus", "check_obs"} <= set(counted_parts)
    cell = {"controller": "dhp", "uncertainty": "", "algo.action.per_delay": "true", "knows": "x"}
    cells = pd.DataFrame([cell])
    assert "| dhp, my gains per delay | x |" in knows_table(cells)
