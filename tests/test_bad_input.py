"""A user's mistake fails before any simulation with one clear line naming the key."""

from __future__ import annotations

import os
import runpy
import sys
import warnings

import numpy as np
import pytest
import torch
from hydra.errors import MissingConfigException

from dhp_torch import config, evaluate, train
from dhp_torch.config import SEED_MAX, ConfigError, affordable
from dhp_torch.plants import build_plant
from tests import apps

REPO = config.CONFIG_DIR.parent
TINY = ["model.samples=300", "model.iterations=2", "trainer.i_max=1", "trainer.progress=false"]

CASES = [
    # (overrides, key named in the error, a word of what is allowed)
    (["delay.tau=-1"], "delay.tau", "≥ 0"),
    (["delay=random", "delay.b=-1", "delay.a=0"], "delay.b", "≥ 0"),
    (["delay=random", "delay.a=6", "delay.b=5"], "delay.a", "≤ delay.b"),
    (["delay=time_varying", "delay.a=5", "delay.b=2"], "delay.a", "≤ delay.b"),
    (["delay.unit=hours"], "delay.unit", "allowed: steps, time"),
    (["plant.B=[[1.0, 0.0]]"], "plant.B", "expected 2×any"),
    (["plant.Ad=[[1.0]]"], "plant.Ad", "expected 2×2"),
    (["plant.E1=[[1.0, 1.0]]"], "plant.E1", "expected 3×2"),
    (["plant.x0=[1.0]"], "plant.x0", "expected 2 entries"),
    (["plant.Q=[[1.0, 0.0], [0.0, -1.0]]"], "plant.Q", "positive definite"),
    (["plant.R=[[0.0]]"], "plant.R", "positive definite"),
    (["plant.horizon=0"], "plant.horizon", "≥ 1"),
    (["plant.gamma2=-0.1"], "plant.gamma2", "≥ 0"),
    (["plant=reactor", "plant.rho=-0.1"], "plant.rho", "≥ 0"),
    (["plant.history=[[1.0, -1.0], [1.0, -1.0]]"], "plant.history", "b+1=3"),
    (["plant.uncertainty.kind=tan"], "plant.uncertainty.kind", "allowed: cos, sin"),
    (["plant.f=cubic"], "plant.f", "allowed: zero, example2"),
    (["+plant.Aq=1"], "plant.Aq", "is not a setting"),
    (["controller=output_feedback", "controller.outputs=[5]"], "controller.outputs", "0…1"),
    (["controller=lqr", "controller.tau=-1"], "controller.tau", "≥ 0"),
    (["plant.gamma2=2.0"], "plant.gamma2", "Q − γ²I"),
    # seeds: an integer in 0 … 2⁶⁴−1, checked when built (today a traceback at simulation)
    (["delay=random", "delay.seed=-1"], "delay.seed", "≥ 0"),
    (["delay=random", "delay.seed=1e30"], "delay.seed", "≤ 18446744073709551615"),
    (["plant.uncertainty.kind=random", "plant.uncertainty.seed=-1"], "plant.uncertainty.seed", "≥ 0"),
    # a user f of the wrong signature, or a named f for another n
    (["plant.f=os:getcwd"], "plant.f", "must map x, x_del of shape (batch, n=2)"),
    (["plant.f=example2"], "plant.f", "not enough values to unpack"),
    (["plant.f=tests.test_bad_input:wrong_shape_f"], "plant.f", "returned shape (2, 1)"),
    (["plant.f=tests.test_bad_input:non_finite_f"], "plant.f", "non-finite"),
    (["plant.f=tests.test_bad_input:not_a_tensor_f"], "plant.f", "returned a float"),
    # sizes beyond the machine's memory fail at once, not in the allocator
    (["plant.horizon=1e12"], "plant.horizon", "would take 48 TB of memory; this machine has"),
    (["delay.tau=1e9"], "delay.tau", "a history of b+1=1000000001 states of n=2 would take 16 GB"),
    (["delay=random", "delay.a=0", "delay.b=1e9"], "delay.b", "would take 16 GB of memory"),
    (["delay.tau=100000"], "delay.tau", "the LQR of the delay-augmented state"),
    (["controller.tau=100000"], "controller.tau", "the LQR of the delay-augmented state"),
    # γ² ≥ λ_min(Q): J of eq. (2) is unbounded below, whatever the controller
    (["plant.gamma2=1.0", "controller=zero"], "plant.gamma2", "must be < λ_min(Q) = 1"),
    # states beyond the divergence limit, a history that does not end in x0, x0 = 0
    (["plant.x0=[1e7, 0.0]"], "plant.x0", "within ±1e+06"),
    (["plant.history=[[1e7, 0.0], [1.0, -1.0], [1.0, -1.0]]"], "plant.history", "within ±1e+06"),
    (["plant.history=[[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]"], "plant.history", "must equal plant.x0"),
    (["plant.x0=[0.0, 0.0]"], "plant.x0", "must not be 0"),
    # the operating box and the uncertainty's own settings
    (["plant.box.x=[1.0, 2.0, 3.0]"], "plant.box.x", "one half-width or 2, got 3"),
    (["plant.box.x=1e7"], "plant.box.x", "≤ 1e+06"),
    (["plant.box=3"], "plant.box", "expected a mapping"),
    (["plant.uncertainty=cos"], "plant.uncertainty", "expected a mapping"),
    (["+plant.uncertainty.foo=1"], "plant.uncertainty.foo", "allowed: kind, value, seed"),
    # _target_: missing without the fields of eq. (1), not a plant, not importable, a missing field
    (["plant=reactor", "~plant._target_"], "plant._target_", "is missing"),
    (["plant._target_=dhp_torch.dynamics.delays.ConstantDelay"], "plant._target_", "must name a subclass"),
    (["plant._target_=nowhere.Plant"], "plant._target_", "No module named 'nowhere'"),
    (["~plant.Ad"], "plant.Ad", "is not set"),
    (["delay=random", "~delay._target_", "~delay.seed"], "delay._target_", "do not tell which schedule"),
    # delays: time units that are not whole samples, a phase that is not a number
    (["plant=reactor", "delay.unit=time", "delay.tau=0.01"], "delay.tau", "whole multiple of dt"),
    (["delay=time_varying", "delay.phase=abc"], "delay.phase", "expected a number"),
    # output feedback: an index written as a scalar is read, and checked
    (["controller=output_feedback", "controller.outputs=5"], "controller.outputs", "0…1"),
    (["controller=output_feedback", "controller.outputs=abc"], "controller.outputs", "list of state indices"),
]


def wrong_shape_f(x, x_del):
    """A user f that returns one column for n = 2."""
    return x[:, :1]


def non_finite_f(x, x_del):
    return torch.full_like(x, torch.nan)


def not_a_tensor_f(x, x_del):
    return 0.0


def raising_f(x, x_del):
    """Fine on zeros (the build-time check), a fault of the app's user code at the first real state."""
    if bool(x.any()):
        raise RuntimeError("a fault in the user's f")
    return torch.zeros_like(x)


@pytest.mark.parametrize(("overrides", "key", "allowed"), CASES, ids=[c[1] + ":" + c[0][-1] for c in CASES])
def test_bad_value_names_its_key(compose_cfg, tmp_path, overrides, key, allowed):
    cfg = compose_cfg("evaluate", overrides)
    with pytest.raises(ConfigError) as info:
        evaluate.run(cfg, out_dir=tmp_path)
    assert info.value.key == key
    assert allowed in str(info.value)
    assert "\n" not in str(info.value)
    assert not list(tmp_path.iterdir())  # nothing simulated, nothing written


def test_unknown_group_option_lists_the_allowed_ones(compose_cfg):
    with pytest.raises(MissingConfigException, match="plant/exampel1") as info:
        compose_cfg("evaluate", ["plant=exampel1"])
    assert "example1" in str(info.value.options)


def test_cli_prints_one_line_and_exits_2(tmp_path):
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.evaluate", "delay.tau=-3", f"hydra.run.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: config key 'delay.tau': must be ≥ 0, got -3"


def test_cli_prints_one_line_for_a_seed_out_of_range(tmp_path):
    """seed=1e30 overflowed in torch.manual_seed with a traceback; now one line and status 2."""
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.train", "seed=1e30", f"hydra.run.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "error: config key 'seed': must be ≤ 18446744073709551615, got 1000000000000000019884624838656"
    )


def test_a_corrupt_checkpoint_is_one_line(tmp_path):
    """torch.load's own report of a damaged file is many lines; the user gets one, naming the key."""
    bad = tmp_path / "model.pt"
    bad.write_bytes(b"not a checkpoint\n")
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.train", f"model.checkpoint={bad}", f"hydra.run.dir={tmp_path}/run"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith(f"error: config key 'model.checkpoint': cannot read {bad}")


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["seed=1e30"], "seed"),
        (["seed=-1"], "seed"),
        (["delay@eval.delay=random", "eval.delay.seed=-1"], "eval.delay.seed"),
    ],
)
def test_train_checks_seeds_before_anything_else(compose_cfg, tmp_path, overrides, key):
    with pytest.raises(ConfigError) as info:
        train.run(compose_cfg("train", [*overrides, *TINY]), out_dir=tmp_path)
    assert info.value.key == key
    assert not list(tmp_path.iterdir())


def test_seed_bound_is_what_torch_and_numpy_accept():
    torch.Generator().manual_seed(SEED_MAX)
    np.random.default_rng(SEED_MAX)
    with pytest.raises((RuntimeError, ValueError)):
        torch.Generator().manual_seed(SEED_MAX + 1)
    assert config.random_seed(float(2**63), "seed") == 2**63  # a YAML float that is an integer
    with pytest.raises(ConfigError, match="expected an integer"):
        config.random_seed(2.5, "seed")


def test_affordable_compares_against_physical_memory(monkeypatch):
    monkeypatch.setattr(config.values, "physical_memory", lambda: 2 * 10**9)  # a 2 GB machine
    assert affordable(10**8, "k", "x") == 8 * 10**8  # 0.8 GB ≤ half of 2 GB
    with pytest.raises(ConfigError, match=r"x would take 1.6 GB of memory; this machine has 2 GB") as info:
        affordable(2 * 10**8, "k", "x")
    assert info.value.key == "k"
    monkeypatch.setattr(config.values, "physical_memory", lambda: None)  # a platform that does not say
    assert affordable(10**15, "k", "x") == 8 * 10**15


def test_horizon_and_history_memory_use_the_helper(compose_cfg, monkeypatch):
    """On an 80 MB machine (40 MB for one array) N = 1e6 steps of 2·2+1+1 numbers (48 MB) is refused."""
    from dhp_torch.dynamics.delays import build_delay

    monkeypatch.setattr(config.values, "physical_memory", lambda: 8 * 10**7)
    build_plant(compose_cfg("evaluate", ["plant.horizon=1e5"]).plant)
    with pytest.raises(ConfigError, match="48 MB") as info:
        build_plant(compose_cfg("evaluate", ["plant.horizon=1e6"]).plant)
    assert info.value.key == "plant.horizon"
    # b+1 states of n = 3: τ = 1e6 is 24 MB, τ = 2e6 48 MB; the eval delay names its own key
    build_delay({"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": 10**6}, n=3)
    with pytest.raises(ConfigError, match="48 MB") as info:
        build_delay(
            {"_target_": "dhp_torch.dynamics.delays.ConstantDelay", "tau": 2 * 10**6}, n=3, key="eval.delay"
        )
    assert info.value.key == "eval.delay.tau"


def test_gamma2_bound_is_the_smallest_eigenvalue_of_Q(compose_cfg):
    q = "plant.Q=[[2.0, 0.5], [0.5, 0.6]]"
    lam = float(np.linalg.eigvalsh([[2.0, 0.5], [0.5, 0.6]]).min())  # 0.434…
    build_plant(compose_cfg("evaluate", [q, f"plant.gamma2={lam * 0.999}"]).plant)
    with pytest.raises(ConfigError, match=f"λ_min\\(Q\\) = {lam:.6g}") as info:
        build_plant(compose_cfg("evaluate", [q, f"plant.gamma2={lam * 1.001}"]).plant)
    assert info.value.key == "plant.gamma2"


def nan_away_from_zero_f(x, x_del):
    """Finite only near the origin: a faulty f that the build-time check on zeros must let through."""
    return torch.where(x.abs() > 0.5, torch.nan, 0.0)


def test_plant_f_checked_only_on_zeros(compose_cfg):
    """The check calls f on zeros only; what f does elsewhere is the simulation's to find out."""
    plant = build_plant(compose_cfg("evaluate", ["plant.f=tests.test_bad_input:nan_away_from_zero_f"]).plant)
    assert plant.f_spec == "tests.test_bad_input:nan_away_from_zero_f"


def test_output_feedback_reads_a_scalar_index(compose_cfg, tmp_path):
    cfg = compose_cfg("evaluate", ["plant=reactor", "controller=output_feedback", "controller.outputs=0"])
    assert evaluate.run(cfg, out_dir=tmp_path)["controller_info"]["outputs"] == [0]


# --- Hydra's own errors (composition, override syntax, YAML) as one line and status 2 ---------------


def _main(module: str, args: list[str], monkeypatch, capsys) -> tuple[int, str, str]:
    """Run ``python -m <module> <args>`` in this process; (exit status, stderr, stdout)."""
    monkeypatch.setattr(sys, "argv", [module, *args])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # runpy: the module is already imported
        with pytest.raises(SystemExit) as info:
            runpy.run_module(module, run_name="__main__")
    out = capsys.readouterr()
    return info.value.code, out.err, out.out


HYDRA_CASES = [
    (
        ["plant=exampel1"],
        "error: config key 'plant': unknown option 'exampel1'; "
        "allowed: example1, example2, from_data, reactor",
    ),
    (
        ["+experiment=tabel1"],
        "error: config key 'experiment': unknown option 'tabel1'; allowed: "
        + ", ".join(sorted(p.stem for p in (config.CONFIG_DIR / "experiment").glob("*.yaml"))),
    ),
    (
        ["plant.Aq=1"],
        "error: config key 'plant.Aq': is not in the config; did you mean plant.A",  # not Hydra's +key
    ),
    (
        ["plant.x0=[1,"],
        "error: config key 'plant.x0': cannot parse the override 'plant.x0=[1,': no viable alternative",
    ),
    (["~plant.nokey"], "error: config key 'plant.nokey': Could not delete from config."),
    (["--cfg", "job", "plant=exampel1"], "error: config key 'plant': unknown option 'exampel1'"),
    (["-m", "plant=example1,exampel1"], "error: config key 'plant': unknown option 'exampel1'"),
]


@pytest.mark.parametrize(("args", "line"), HYDRA_CASES, ids=[" ".join(c[0]) for c in HYDRA_CASES])
@pytest.mark.parametrize("module", ["dhp_torch.evaluate", "dhp_torch.train"])
def test_hydra_error_is_one_line(monkeypatch, capsys, tmp_path, module, args, line):
    code, err, _ = _main(
        module, [*args, f"hydra.run.dir={tmp_path}", f"hydra.sweep.dir={tmp_path}"], monkeypatch, capsys
    )
    assert code == 2
    assert err.count("\n") == 1 and err.startswith(line)
    assert "HYDRA_FULL_ERROR" not in os.environ  # set only while Hydra runs
    assert {p.name for p in tmp_path.iterdir()} <= {"multirun.yaml"}  # no job ran


def test_yaml_syntax_error_is_one_line(monkeypatch, capsys, tmp_path):
    (tmp_path / "plant").mkdir()
    (tmp_path / "plant" / "broken.yaml").write_text("A: [[1.0, 0.0]\nB: 1\n")
    code, err, _ = _main(
        "dhp_torch.evaluate", [f"--config-dir={tmp_path}", "plant=broken"], monkeypatch, capsys
    )
    assert code == 2
    assert err == (
        f"error: config file '{tmp_path / 'plant' / 'broken.yaml'}', line 2, column 1: "
        "expected ',' or ']', but got '<scalar>' (while parsing a flow sequence)\n"
    )


def test_user_full_error_keeps_hydras_report(monkeypatch, capsys):
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    monkeypatch.setattr(sys, "argv", ["dhp_torch.evaluate", "plant=exampel1"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(MissingConfigException):
            runpy.run_module("dhp_torch.evaluate", run_name="__main__")


def test_help_still_works(monkeypatch, capsys):
    code, _, out = _main("dhp_torch.evaluate", ["--help"], monkeypatch, capsys)
    assert code == 0
    assert "== python -m dhp_torch.evaluate ==" in out  # the app's own help template, through the wrapper
    assert "example1" in out and "controller" in out


def test_a_fault_in_the_app_keeps_hydras_short_traceback(tmp_path):
    """Not a config error: status 1 and Hydra's traceback from the job down, as without the wrapper."""
    proc = apps.run(
        [
            sys.executable,
            "-m",
            "dhp_torch.evaluate",
            "plant.f=tests.test_bad_input:raising_f",
            "controller=zero",
            f"hydra.run.dir={tmp_path}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert proc.returncode == 1
    assert "RuntimeError: a fault in the user's f" in proc.stderr
    assert "Set the environment variable HYDRA_FULL_ERROR=1" in proc.stderr
    assert "_run_hydra" not in proc.stderr  # Hydra's own frames are dropped
    assert 'evaluate.py", line' in proc.stderr  # the app's are kept


TRAIN_CASES = [
    # (overrides, key named in the error, a word of what is allowed): train-only settings
    (["+trainer.foo=1"], "trainer.foo", "allowed: i_max"),
    (["+model.foo=1"], "model.foo", "allowed: net, checkpoint"),
    (["trainer.states=1e9"], "trainer.states", "memory"),
    (["model.samples=1e9"], "model.samples", "memory"),
    (["trainer.sampling=rollouts"], "trainer.sampling", "allowed: box, trajectory, mixed"),
    (["trainer.box_fraction=1.0"], "trainer.box_fraction", "(0, 1)"),
    (["algo.state=windows"], "algo.state", "allowed: current, window"),
    (["algo.state=window", "algo.window=1"], "algo.window", "≥ 2"),
    (["algo.state=window", "delay@eval.delay=tau4"], "eval.delay", "algo.window ≥ 4"),
    (["algo.state=window", "delay@eval.delay=tau3"], "eval.delay", "the paper's view (algo.state=current)"),
    (
        [
            *("algo=dhp_window", "delay=taus1_4", "algo.action.linear=true", "algo.action.per_delay=true"),
            *("delay@eval.delay=tau2", "eval.dual_mode={radius: 0}"),
        ],
        "eval.dual_mode",
        "scheduled on the delay",
    ),
    (["ensemble=0"], "ensemble", "≥ 1"),
    (["sizing=papers"], "sizing", "allowed: plant, paper"),
    (["eval.figures=maybe"], "eval.figures", "expected true or false"),
    (["threads=64"], "threads", "cores"),
    (["device=tpu"], "device", "allowed: cpu, cuda"),
]


@pytest.mark.parametrize(("overrides", "key", "allowed"), TRAIN_CASES, ids=[c[1] for c in TRAIN_CASES])
def test_bad_training_setting_names_its_key_and_writes_nothing(
    compose_cfg, tmp_path, overrides, key, allowed
):
    """Refused before the identification: no model, no networks, no TensorBoard event file."""
    from dhp_torch import train

    with pytest.raises(ConfigError) as info:
        train.run(compose_cfg("train", [*TINY, *overrides]), out_dir=tmp_path)
    assert info.value.key == key and allowed in str(info.value) and "\n" not in str(info.value)
    assert not list(tmp_path.iterdir())


def test_cuda_without_a_gpu_is_refused(compose_cfg, tmp_path):
    import torch

    from dhp_torch import train

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    with pytest.raises(ConfigError, match="sees no GPU") as info:
        train.run(compose_cfg("train", [*TINY, "device=cuda"]), out_dir=tmp_path)
    assert info.value.key == "device" and not list(tmp_path.iterdir())
