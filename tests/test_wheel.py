"""The wheel is the product: it carries every config file, and installed from it (not from a checkout)
the Python API, ``--help``, a training and a user's own config folder work from an empty folder.

The wheel is built from a copy of the package's sources (no ``build/`` left in the checkout, nothing
stale from an earlier build) and installed with ``pip install --target``, once per session; the apps
then run with only that folder on PYTHONPATH and the working directory outside the checkout.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.test_security import TINY_CLI

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "dhp_torch", "configs")
"""What ``pip wheel .`` reads from the checkout."""


def _pip(*args: str, cwd: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "pip", *args, "--no-deps", "--quiet", "--disable-pip-version-check"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )
    assert proc.returncode == 0, proc.stderr


@contextlib.contextmanager
def _session_folder(tmp_path_factory) -> Iterator[Path]:
    """A folder of this session, held alone: under ``pytest -n 2`` both workers see the same one (the
    parent of their base folders), so the wheel is built and installed once per session, not per worker."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "wheel"
    root.mkdir(exist_ok=True)
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # the other worker waits until the build below is done
        yield root


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """``pip wheel .`` of a copy of the checkout's sources."""
    with _session_folder(tmp_path_factory) as root:
        if not list((root / "dist").glob("dhp_torch-*.whl")):
            src = Path(tempfile.mkdtemp(prefix="src-", dir=root))
            for name in SOURCES:
                if (REPO / name).is_dir():
                    shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
                else:
                    shutil.copy2(REPO / name, src / name)
            _pip("wheel", "--no-build-isolation", "-w", str(root / "dist"), ".", cwd=src)
        (found,) = (root / "dist").glob("dhp_torch-*.whl")
    return found


@pytest.fixture(scope="module")
def site(wheel, tmp_path_factory) -> Path:
    """The wheel installed into a folder of its own."""
    with _session_folder(tmp_path_factory) as root:
        target = root / "site"
        if not (root / "installed").exists():
            shutil.rmtree(target, ignore_errors=True)  # a half-done install of a failed attempt
            _pip("install", "--target", str(target), str(wheel), cwd=wheel.parent)
            (root / "installed").touch()
    return target


def _run(site: Path, cwd: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python *args`` with only the installed wheel importable as dhp_torch, from ``cwd``."""
    env = {**os.environ, "PYTHONPATH": str(site), "OMP_NUM_THREADS": "1"}
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env
    )


def test_the_wheel_carries_every_config_file_and_module(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = {
        f"dhp_torch/configs/{p.relative_to(REPO / 'configs').as_posix()}"
        for p in REPO.glob("configs/**/*.yaml")
    }
    modules = {p.relative_to(REPO).as_posix() for p in REPO.glob("dhp_torch/**/*.py")}
    assert len(configs) > 50 and "dhp_torch/configs/hydra/app_help/train.yaml" in configs
    assert configs - names == set()
    assert modules - names == set()  # pyproject.toml lists the packages: a new subpackage must be added


def test_the_installed_wheel_finds_its_configs_from_an_empty_folder(site, tmp_path):
    code = (
        "import dhp_torch, dhp_torch.config as c\n"
        "from dhp_torch import make_plant\n"
        "plant = make_plant('example1')\n"
        "print(dhp_torch.__file__); print(c.CONFIG_DIR); print(plant.name, plant.n, plant.m)\n"
    )
    proc = _run(site, tmp_path, "-c", code)
    assert proc.returncode == 0, proc.stderr
    module, config_dir, plant = proc.stdout.splitlines()
    assert Path(module).is_relative_to(site) and Path(config_dir) == site / "dhp_torch" / "configs"
    assert plant == "example1 2 1"


def test_the_installed_apps_help_and_train_with_a_users_config_folder(site, tmp_path):
    mine = tmp_path / "my_configs" / "plant"  # docs/extending.md: a plant of the user's own
    mine.mkdir(parents=True)
    text = (site / "dhp_torch" / "configs" / "plant" / "example1.yaml").read_text(encoding="utf-8")
    (mine / "mine.yaml").write_text(text.replace("name: example1", "name: mine"), encoding="utf-8")
    searchpath = "hydra.searchpath=[file://my_configs]"

    proc = _run(site, tmp_path, "-m", "dhp_torch.train", "--help", searchpath)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("== python -m dhp_torch.train ==\n")
    assert "Example 3 (Section 5.3): two-stage chemical reactor" in proc.stdout  # read from the wheel
    plants = proc.stdout.split("\nplant: ")[1].split("\ndelay: ")[0]
    assert "\n  mine " in plants and "\n  example1 *" in plants  # the user's folder is listed too

    args = [searchpath, "plant=mine", "hydra.run.dir=run", *TINY_CLI]
    proc = _run(site, tmp_path, "-m", "dhp_torch.train", *args)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("mine | dhp | train tau=2"), proc.stdout
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())
