"""The typed config: the shipped YAML equals the schema, every key is documented, --help is generated.

:mod:`dhp_torch.config.schema` holds every leaf key of the ``train`` config with its default and its
meaning; the YAML of ``configs/`` must compose to exactly those values (and types), the groups a run takes
as settings are the settings classes themselves, the constructors of the algorithm and the networks
default to the schema, and docs/config.md and ``--help`` are generated from it.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys

from omegaconf import OmegaConf

from dhp_torch.algorithms.adp import ADPAlgorithm
from dhp_torch.algorithms.dhp import DHP
from dhp_torch.config import cli_help, job_dirname, near_keys, reference, schema
from dhp_torch.config.settings.analysis import AnalysisSettings
from dhp_torch.config.settings.model import IdentificationSettings
from dhp_torch.models.networks import ActionNet, CriticNet, ModelNet
from dhp_torch.pipeline.settings import RunSettings
from dhp_torch.training.trainer import TrainerSettings
from dhp_torch.training.verify import VerifySettings
from tests import apps


def _leaves(tree: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict) and v:
            out.update(_leaves(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_the_shipped_yaml_composes_to_the_schema_defaults(compose_cfg):
    """Every leaf of ``train --cfg job`` is a user key of the schema, with the same value and type; the
    research keys are left out, and with their schema defaults the tree is the schema's whole tree."""
    cfg = compose_cfg("train")
    composed = _leaves(OmegaConf.to_container(cfg, resolve=True))
    expected = {k.path: k.default for k in schema.leaves() if not k.research}
    assert sorted(composed) == sorted(expected)
    for path, value in composed.items():
        assert (value, type(value)) == (expected[path], type(expected[path])), path
    for k in schema.leaves():
        if k.research:
            OmegaConf.update(cfg, k.path, k.default, force_add=True)
    assert OmegaConf.to_container(cfg, resolve=True) == schema.defaults()


def test_the_default_config_has_at_most_55_leaf_keys(compose_cfg):
    assert len(_leaves(OmegaConf.to_container(compose_cfg("train"), resolve=True))) <= 55


SETTINGS_GROUPS = {"model": IdentificationSettings, "trainer": TrainerSettings, "verify": VerifySettings}
"""The groups a run takes as settings: the schema's tree holds these classes, not copies of them."""


def _defaults_of(fn) -> dict:
    return {n: p.default for n, p in inspect.signature(fn).parameters.items() if p.default is not p.empty}


def test_the_code_defaults_a_research_key_to_the_schema():
    """What a run uses when the config leaves a research key out: the constructors' own defaults (the
    algorithm, the networks); the settings groups' defaults are the schema's fields themselves."""
    homes = {
        "algo": {
            **_defaults_of(ADPAlgorithm.__init__),
            **_defaults_of(DHP.__init__),
            "start": RunSettings.start,
        },
        "algo.critic": _defaults_of(CriticNet.__init__),
        "algo.action": _defaults_of(ActionNet.__init__),
        "model.net": _defaults_of(ModelNet.__init__),
        "eval": {"dual_mode": RunSettings.dual_mode, "figures": RunSettings.figures},
    }
    research = [k for k in schema.leaves() if k.research]
    assert len(research) >= 36
    for k in research:
        group, _, name = k.path.rpartition(".")
        if group not in SETTINGS_GROUPS:
            assert homes[group][name] == k.default, k.path


def test_the_schema_holds_the_settings_classes_a_run_builds():
    """One class per group: the default, meaning and check of ``trainer.eps`` are written once."""
    fields = {f.name: f for f in dataclasses.fields(schema.TrainConfig)}
    for name, cls in SETTINGS_GROUPS.items():
        assert fields[name].default_factory is cls, name
        assert type(getattr(schema.TrainConfig(), name)) is cls, name


def test_the_analyze_app_ships_its_settings_classs_defaults(compose_cfg):
    """configs/analyze.yaml (what the app composes) and AnalysisSettings (what the API builds) agree."""
    cfg = compose_cfg("analyze", ["run=x"])
    shipped = {f.name: cfg[f.name] for f in dataclasses.fields(AnalysisSettings)}
    assert shipped == dataclasses.asdict(AnalysisSettings())
    assert all(f.metadata[schema.HELP].strip() for f in dataclasses.fields(AnalysisSettings))


def test_a_research_key_is_set_as_any_key(compose_cfg):
    """``algo.phase=3`` adds the key the YAML leaves out; where an option file has it, it sets it."""
    assert schema.research_overrides(["algo.phase=3", "algo=dhp", "+x=1", "-m"]) == [
        "++algo.phase=3",
        "algo=dhp",
        "+x=1",
        "-m",
    ]
    assert compose_cfg("train", ["algo.phase=3"]).algo.phase == 3
    assert compose_cfg("train", ["algo=dhp_window", "algo.critic.linear=false"]).algo.critic.linear is False


def test_every_key_has_a_meaning_and_the_reference_page_is_current(compose_cfg):
    page = reference.PAGE.read_text(encoding="utf-8")
    assert page == reference.config_page(), "run: python -m dhp_torch.config.reference"
    for path in _leaves(OmegaConf.to_container(compose_cfg("train"), resolve=True)):
        assert f"| `{path}` |" in page, path
    assert all(k.meaning.strip() for k in schema.leaves())
    assert reference.main(["--check"]) == 0


def test_the_check_refuses_a_stale_page(tmp_path):
    stale = tmp_path / "config.md"
    stale.write_text(reference.config_page().replace("iterations at most", "at most"), encoding="utf-8")
    assert reference.main(["--check", "--out", str(stale)]) == 1
    assert reference.main(["--out", str(stale)]) == 0
    assert reference.main(["--check", "--out", str(stale)]) == 0


def test_train_help_lists_every_user_key_with_its_meaning_in_100_lines(tmp_path):
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.train", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert len(text.splitlines()) <= 100
    flat = " ".join(text.split())
    for k in schema.leaves():
        if k.research or k.path.endswith("._target_"):
            continue
        name = k.path.partition(".")[2]
        shown = f"{name}: {k.meaning}" if name else f"{k.path}={cli_help.inline(k.default)}: {k.meaning}"
        assert " ".join(shown.split()) in flat, k.path
    assert "docs/config.md" in text


def test_the_train_app_takes_a_research_key_as_any_key(tmp_path):
    proc = apps.run(
        [sys.executable, "-m", "dhp_torch.train", "algo.phase=2", "trainer.gn_states=64", "--cfg", "job"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    cfg = OmegaConf.create(proc.stdout)
    assert (cfg.algo.phase, cfg.trainer.gn_states) == (2, 64)


def test_a_mistyped_research_key_is_answered_with_its_name():
    assert "trainer.gn_states" in near_keys("trainer.gn_state")


def test_a_sweep_folder_is_named_as_the_users_key_value_gave():
    """``++algo.phase=1`` (the app's rewrite) names the folder as ``algo.phase=1`` did, in Hydra's order."""
    name = job_dirname("++algo.phase=1,++x=[1,2],algo=dhp,delay=tau2")
    assert name == "algo.phase=1,algo=dhp,delay=tau2,x=[1,2]"
    assert job_dirname("algo=dhp,delay=tau2") == "algo=dhp,delay=tau2"
