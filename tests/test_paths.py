"""Nothing escapes its folder: names are checked, paths built from them stay below their root."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dhp_torch import train
from dhp_torch.config import ConfigError, job_dirname
from dhp_torch.core import artifacts, paths
from dhp_torch.plants import build_plant
from dhp_torch.runs.cache import TrainingCache

from .test_cache import TINY

BAD_NAMES = ["../../escaped", "sub/dir", "..", ".hidden", "", "a..b", "-rf", "x" * 101, "a\0b", "é"]


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


@pytest.mark.parametrize("name", BAD_NAMES)
def test_bad_names_are_refused(name):
    with pytest.raises(ConfigError, match=r"'plant\.name'"):
        paths.check_name(name, "plant.name")
    with pytest.raises(ConfigError, match=r"'plant\.name'"):
        paths.child("/tmp/root", name, key="plant.name")


@pytest.mark.parametrize("name", ["example1", "my-plant_2.v3", "A"])
def test_good_names_pass(name):
    assert paths.check_name(name, "k") == name
    assert paths.child("/tmp/root", name, key="k") == Path("/tmp/root") / name


def test_child_refuses_a_symlink_out(tmp_path):
    (tmp_path / "root").mkdir()
    os.symlink(tmp_path, tmp_path / "root" / "up")
    with pytest.raises(ConfigError, match="leads outside"):
        paths.child(tmp_path / "root", "up", "x", key="k")


@pytest.mark.parametrize("name", ["../../escaped", "sub/dir"])
def test_plant_name_checked_when_built(compose_cfg, name):
    with pytest.raises(ConfigError, match=r"config key 'plant\.name'"):
        build_plant(compose_cfg("train", [f"plant.name={name}"]).plant)


def test_plant_name_cannot_move_the_cache_entry(compose_cfg, tmp_path):
    """plant.name=../../escaped train_cache=…: refused before training, nothing written outside."""
    root = tmp_path / "a" / "b"
    root.mkdir(parents=True)
    (tmp_path / "escaped-dhp").mkdir()  # a folder store() would have removed
    before = _files(tmp_path)
    cfg = compose_cfg("train", [*TINY, "plant.name=../../escaped", f"train_cache={root / 'cache'}"])
    with pytest.raises(ConfigError, match=r"plant\.name"):
        train.run(cfg, out_dir=root / "run")
    assert _files(tmp_path) - before <= {root / "run"}
    with pytest.raises(ConfigError, match=r"plant\.name"):  # the cache refuses it by itself too
        TrainingCache(root / "cache", cfg, "dhp")


def test_sub_dir_plant_name_fails_before_training(compose_cfg, tmp_path):
    cfg = compose_cfg("train", [*TINY, "plant.name=sub/dir", f"train_cache={tmp_path / 'cache'}"])
    with pytest.raises(ConfigError, match=r"plant\.name"):
        train.run(cfg, out_dir=tmp_path / "run")
    assert not (tmp_path / "run" / "networks.pt").exists()


def test_job_dirname_is_one_to_one_and_readable():
    assert job_dirname("algo=dhp,delay@eval.delay=tau4,seed=3") == "algo=dhp,delay@eval.delay=tau4,seed=3"
    assert job_dirname("") == "defaults"
    names = ["plant.name=a/b", "plant.name=a_b", "plant.name=a%2Fb", "plant.name=a%252Fb", "x=~y", "x=%7Ey"]
    assert len({job_dirname(n) for n in names}) == len(names)
    long = ["plant.rho=0.1," + "trainer.i_max=" + "9" * 300 + s for s in ("0", "1")]
    long += ["ρ" * 200, "ρ" * 199 + "p", "ρ" * 100]  # 2 bytes each
    dirs = [job_dirname(n) for n in long]
    assert len(set(dirs)) == len(dirs) and all(len(d.encode()) <= 200 for d in dirs)
    assert dirs[0].startswith("plant.rho=0.1,trainer.i_max=999")
    # a cut name (ends in ~hash) never equals an uncut one
    assert job_dirname(dirs[0]) != dirs[0] and "/" not in "".join(dirs)


def test_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        a = artifacts.write_text(tmp_path / "a.txt", "x")
        os.umask(0o077)
        b = artifacts.write_json(tmp_path / "b.json", {"x": 1})
    finally:
        os.umask(old)
    assert oct(a.stat().st_mode & 0o777) == oct(0o644)
    assert oct(b.stat().st_mode & 0o777) == oct(0o600)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.json"]  # no temporary left


def test_slug_is_a_valid_name():
    for text in ("tau=2", "Rand[1,5]", "ρ=0.1", "dhp/../../x", "../..", "", "a" * 200, "example2 tau=2"):
        name = paths.slug(text)
        assert paths.check_name(name, "k") == name
    assert paths.slug("Rand[1,5]") == "Rand1-5" and paths.slug("ρ=0.1") == "rho0.1"
    assert paths.slug("tau=2") == "tau2" and paths.slug("example2 tau=2") == "example2_tau2"
