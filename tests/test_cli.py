"""--help of the three apps: what each does, the config groups it accepts with their options, examples."""

from __future__ import annotations

import sys

import pytest

from dhp_torch.config import CONFIG_DIR
from dhp_torch.config.cli_help import description
from tests import apps

GROUPS = {  # each group with the option selected by ``--help plant=reactor`` / ``controller=zero``
    "train": {
        "plant": "reactor",
        "delay": "constant",
        "algo": "dhp",
        "model": "default",
        "trainer": "default",
        "verify": "default",
        "logger": "tensorboard",
        "experiment": None,
    },
    "evaluate": {"plant": "example1", "delay": "constant", "controller": "zero"},
}


def _help(tmp_path, app: str, *args: str) -> str:
    proc = apps.run(
        [sys.executable, "-m", f"dhp_torch.{app}", "--help", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert not (tmp_path / "outputs").exists()  # --help runs nothing
    return proc.stdout


NAMES_ONLY = {"experiment"}
"""Groups listed in one line by family (``table1 (+9)``: table1 and 9 variants), not one option a line."""


def _families(options: list[str]) -> list[str]:
    """``table1 (+9)``, … as the help line names the options of a NAMES_ONLY group."""
    families: dict[str, list[str]] = {}
    for option in options:
        families.setdefault(option.partition("_")[0], []).append(option)
    return [head if len(v) == 1 else f"{head} (+{len(v) - 1})" for head, v in families.items()]


def _groups(text: str) -> dict[str, list[str]]:
    """{group: [option, …]} from the "Config groups" section ("name *" marks the selected one)."""
    section = text.split("== Config groups")[1].split("\n== ")[0].splitlines()[1:]
    groups: dict[str, list[str]] = {}
    for line in section:
        if line and not line.startswith(" "):
            groups[line.split(":")[0]] = []
        elif line.startswith("  ") and not line.startswith("   ") and list(groups)[-1] in NAMES_ONLY:
            groups[list(groups)[-1]] += [name.strip() for name in line.split(": ", 1)[1].split(",")]
        elif line.startswith("  ") and not line.startswith("   "):
            name = line.split()[0] + (" *" if line.split()[1:2] == ["*"] else "")
            groups[list(groups)[-1]].append(name)
    return groups


@pytest.mark.parametrize(("app", "selected"), [("train", "plant=reactor"), ("evaluate", "controller=zero")])
def test_help_lists_the_apps_own_groups_and_options(tmp_path, app, selected):
    text = _help(tmp_path, app, selected)
    assert text.startswith(f"== python -m dhp_torch.{app} ==\n")
    groups = _groups(text)
    assert list(groups) == list(GROUPS[app])  # train has no controller; evaluate no algo, model, trainer, …
    for name, options in groups.items():
        on_disk = sorted(p.stem for p in (CONFIG_DIR / name).glob("*.yaml"))
        if name in NAMES_ONLY:  # one line: "23 presets: table1 (+9), …"
            assert options == _families(on_disk) and f"  {len(on_disk)} presets: " in text
            continue
        assert [o.removesuffix(" *") for o in options] == on_disk
        chosen = GROUPS[app][name]
        assert [o for o in options if o.endswith(" *")] == ([f"{chosen} *"] if chosen else [])
    assert "Example 3 (Section 5.3): two-stage chemical reactor" in text  # option descriptions
    examples = text.split("== Examples ==\n")[1].split("\n\n")[0].splitlines()
    assert len(examples) == 2 and all(e.startswith(f"python -m dhp_torch.{app} ") for e in examples)
    assert "--hydra-help" in text and "$" not in text
    assert len(text.splitlines()) <= 100  # the experiment presets by name: 174 lines at one a line


def test_train_help_describes_the_selected_experiment_below_the_names(tmp_path):
    text = _help(tmp_path, "train", "experiment=table3")
    entry = text.split("\nexperiment: ")[1].split("\n\n")[0]
    assert len(entry.splitlines()) <= 4  # the presets in one line, then the selected one's sentence
    assert "\n    table3 *: Table 3 (reactor): DHP in the paper's view" in entry


def test_option_description_is_the_first_sentence_of_the_header_comment():
    assert description("experiment", "table1") == (  # after "# @package _global_", over two lines
        "Table 1 (Example 1), the paper's protocol: DHP and HDP in the paper's view trained at τ = 2, "
        "evaluated at τ = 1…4 and Rand[1,5], beside the exact-delay LQR."
    )
    assert description("algo", "dhp").endswith("target eq. (26); action target eq. (28).")  # not cut at "eq."
    assert description("plant", "no_such_plant") == ""


def test_report_help_describes_with_an_example(tmp_path):
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.report", "--help"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "Tables 1-3" in text and "table.md" in text
    examples = text.split("examples:\n")[1].splitlines()
    assert any(e.strip().startswith("python -m dhp_torch.report outputs/multirun/") for e in examples)


def test_a_run_off_a_terminal_prints_the_summary_once_and_logs_the_rest(tmp_path):
    """No progress bar and no log lines on a pipe: stdout is the one summary line, stderr only warnings;
    the job log gets the identification, every iteration and the summary."""
    tiny = ["model.samples=300", "model.iterations=2", "trainer.i_max=2", "trainer.states=64"]
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.train", *tiny, f"hydra.run.dir={tmp_path}/run"],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "example1 | dhp/window, phase h=2 (F(k) periodic in k, one clock)"
    )
    assert "stopped at i_max=2, not converged" in lines[0]
    assert "\r" not in proc.stderr and len(proc.stderr) < 5000
    assert "stopped at i_max=2 without converging" in proc.stderr  # the warning reaches the terminal
    assert "dhp iteration" not in proc.stderr and "model identified" not in proc.stderr  # the rest does not
    log = (tmp_path / "run" / "train.log").read_text()
    assert "model identified on" in log and "dhp iteration 1:" in log and lines[0] in log


@pytest.mark.parametrize("app", ["train", "evaluate"])
def test_composing_an_apps_config_does_not_expand_its_help(app):
    """The help templates' resolvers run for ``--help`` only (their group merges after Hydra's own config,
    dhp_torch/config/cli_help.py), not at every compose: a template merged earlier is resolved by
    OmegaConf when Hydra's config is merged into it."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from dhp_torch.config import cli_help

    calls = []
    for name in (cli_help.RESOLVER, cli_help.NAMES_RESOLVER, cli_help.KEYS_RESOLVER, cli_help.TOP_RESOLVER):
        OmegaConf.register_new_resolver(name, lambda *a, _root_, n=name: calls.append(n) or "", replace=True)
    GlobalHydra.instance().clear()
    try:  # composed here, not through the tests' cache of composed configs
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose(app, overrides=[], return_hydra_config=True)
    finally:
        GlobalHydra.instance().clear()
        cli_help.register_resolver()
    assert calls == []
    assert "${dhp_options:" in OmegaConf.to_container(cfg.hydra.help)["template"]
