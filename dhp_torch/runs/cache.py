"""Reuse of a training across evaluation settings (the paper trains at τ = 2, evaluates τ = 1…4).

``train_cache=DIR`` keys a training by everything that determines it: the configuration (plant,
training delay, algorithm, model, trainer, seed) and the code that runs it (:func:`code_identity`).
A sweep over ``eval.delay`` trains once per key and every other job loads the stored networks.

Entries are written to a temporary folder and renamed into place; a file lock per key makes
parallel jobs (joblib, submitit) wait for the one that trains. Each entry's ``key`` file lists the
sha256 of every file stored with it, and an entry is reused only if every file is there and
matches: a truncated, missing or foreign file makes the entry be discarded (one warning line) and
the training run again, so a corrupt file is never copied into a run.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import importlib.util
import json
import logging
import shutil
from collections.abc import Iterator
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from dhp_torch.config import ConfigError, short_reason
from dhp_torch.core.artifacts import atomic_write, read_json, temp_dir
from dhp_torch.core.constants import PACKAGE_DIR, VERSION
from dhp_torch.core.paths import child
from dhp_torch.runs.checkpoint import MODEL_FILE, NETWORKS_FILE, load_networks

TRAINING_KEYS = ("plant", "delay", "algo", "model", "trainer", "verify", "sizing", "seed", "ensemble")
FILES = (NETWORKS_FILE, MODEL_FILE, "training.json")
KEY_FILE = "key"
IGNORED = {"trainer": ("progress",)}  # settings that do not change the result
PACKAGE = "dhp_torch"

log = logging.getLogger(__name__)


@functools.cache
def package_source_hash(root: Path | None = None) -> str:
    """sha256 over every ``.py`` file of the package (``root``, default: where dhp_torch was imported
    from), in sorted order, each as its relative path and its content.

    The source itself rather than a git commit: it works the same for a wheel, an sdist or a
    checkout, and an uncommitted edit or a new untracked module changes it without asking git.
    """
    root = Path(root or PACKAGE_DIR)
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def module_source_hash(dotted: str) -> str:
    """sha256 of the source file of the module a dotted name lives in (``pkg.mod:fn``, ``pkg.mod.Cls``).

    The longest importable prefix is the module; a name that cannot be found gives "unresolved"
    (the job that names it fails when it builds the object, before any training).
    """
    parts = dotted.replace(":", ".").split(".")
    for i in range(len(parts), 0, -1):
        try:
            spec = importlib.util.find_spec(".".join(parts[:i]))
        except (ImportError, ValueError, AttributeError):
            continue
        if spec is not None and spec.origin and Path(spec.origin).is_file():
            return hashlib.sha256(Path(spec.origin).read_bytes()).hexdigest()
    return "unresolved"


def user_code(part: object) -> dict[str, str]:
    """{dotted name: source hash} of every user callable or class a config names.

    That is every ``_target_`` outside the dhp_torch package and every ``plant.f`` of the form
    ``module:function``; dhp_torch's own code is covered by :func:`package_source_hash`.
    """
    found: dict[str, str] = {}

    def walk(node: object, key: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, str(k))
        elif isinstance(node, list):
            for v in node:
                walk(v, key)
        elif isinstance(node, str) and (
            (key == "_target_" and not node.startswith(f"{PACKAGE}."))
            or (key == "f" and ":" in node and not node.startswith(f"{PACKAGE}."))
        ):
            found[node] = module_source_hash(node)

    walk(part, "")
    return dict(sorted(found.items()))


def code_identity(part: object) -> dict:
    """The code a training depends on: dhp_torch's version and source hash, and the user's code."""
    return {"version": VERSION, "source": package_source_hash(), "user": user_code(part)}


def training_config(cfg: DictConfig) -> dict:
    """The resolved part of ``cfg`` that determines a training (:data:`TRAINING_KEYS` but :data:`IGNORED`)."""
    part = {
        k: OmegaConf.to_container(cfg[k], resolve=True) if isinstance(cfg[k], DictConfig) else cfg[k]
        for k in TRAINING_KEYS
        if k in cfg
    }
    for k, names in IGNORED.items():
        for name in names:
            part.get(k, {}).pop(name, None)
    return part


def training_key(cfg: DictConfig) -> str:
    """sha256 of the resolved training-relevant config, of :func:`code_identity` and of the content of
    ``model.checkpoint`` (a file replaced under the same path is another training)."""
    part = training_config(cfg)
    inputs = {"config": part, "code": code_identity(part)}
    checkpoint = (part.get("model") or {}).get("checkpoint")
    if checkpoint:
        path = Path(str(checkpoint)).expanduser()
        inputs["checkpoint_sha256"] = _sha256(path) if path.is_file() else "missing"
    text = json.dumps(inputs, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_record(path: Path, key: str) -> dict:
    """A run folder's JSON file as a dict; a missing, damaged or non-object file is a :class:`ConfigError`."""
    try:
        data = read_json(path)
    except FileNotFoundError:
        raise ConfigError(key, f"no such file: {path}") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(key, f"cannot read {path} as JSON (damaged?): {short_reason(exc)}") from None
    if not isinstance(data, dict):
        problem = f"{path} is not a JSON object (got a {type(data).__name__}): damaged or not a run's"
        raise ConfigError(key, problem)
    return data


class TrainingCache:
    """One cache entry: ``root/<plant>-<algo>-seed<seed>-<key>/`` holding :data:`FILES` and ``key``.

    ``key`` is JSON: ``{"key": <training_key>, "files": {name: sha256}}``, written last.
    """

    def __init__(self, root: str | Path, cfg: DictConfig, algo: str) -> None:
        self.root = Path(root).expanduser()
        self.key = training_key(cfg)
        name = f"{cfg.plant.name}-{algo}-seed{cfg.seed}-{self.key[:16]}"
        self.dir = child(self.root, name, key="plant.name")

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the entry's lock: a second job with the same key waits, then finds the entry."""
        self.root.mkdir(parents=True, exist_ok=True)
        with open(child(self.root, f"{self.dir.name}.lock", key="train_cache"), "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def problem(self) -> str | None:
        """Why the entry cannot be reused (None: it is complete and every file matches its checksum)."""
        try:
            listed = json.loads((self.dir / KEY_FILE).read_text())
            files = dict(listed["files"])
        except FileNotFoundError:
            return f"its {KEY_FILE} file is missing"
        except (OSError, ValueError, KeyError, TypeError):
            return f"its {KEY_FILE} file is unreadable"
        if listed.get("key") != self.key:
            return "it was stored under another key"
        if "training.json" not in files:
            return "it holds no training.json"
        for name, digest in files.items():
            path = self.dir / name
            if not path.is_file():
                return f"{name} is missing"
            if _sha256(path) != digest:
                return f"{name} does not match its checksum (truncated or changed)"
        try:
            diverged = json.loads((self.dir / "training.json").read_text()).get("diverged")
        except (OSError, ValueError, AttributeError):
            return "training.json is not a JSON object"
        if not diverged and NETWORKS_FILE not in files:
            return f"it holds no {NETWORKS_FILE}"
        return self._damage()

    def _damage(self) -> str | None:
        """Why the entry's files cannot be used as they are (a shared cache is data, like a run folder).

        The checksums in ``key`` only show that the files are the ones stored with it; whoever can write
        the cache can write both. So training.json must be a JSON object and every network must load
        with ``weights_only=True`` and pass the checks of :func:`~dhp_torch.runs.checkpoint.load_networks`.
        """
        try:
            read_record(self.dir / "training.json", "train_cache")
            for name in (NETWORKS_FILE, MODEL_FILE):
                if (self.dir / name).is_file():
                    load_networks(self.dir / name, key="train_cache")
        except ConfigError as exc:
            return str(exc).split(": ", 1)[1]
        return None

    def hit(self) -> bool:
        """A complete, intact entry; a damaged one is removed with one warning (then train again)."""
        if not self.dir.exists():
            return False
        if (why := self.problem()) is None:
            return True
        log.warning("train_cache: discarding %s: %s; training again", self.dir, why)
        shutil.rmtree(self.dir, ignore_errors=True)
        return False

    def store(self, run_dir: Path) -> None:
        """Copy the run's training files into the entry, atomically (tmp folder, then rename)."""
        tmp = temp_dir(self.root, prefix=f".{self.dir.name}.")
        try:
            files = {}
            for f in FILES:
                if (run_dir / f).is_file():
                    shutil.copyfile(run_dir / f, tmp / f)
                    files[f] = _sha256(tmp / f)
            (tmp / KEY_FILE).write_text(json.dumps({"key": self.key, "files": files}, indent=2) + "\n")
            if self.dir.exists():
                shutil.rmtree(self.dir)
            tmp.rename(self.dir)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)

    def restore(self, run_dir: Path) -> None:
        """Copy the entry's files into ``run_dir``, each atomically, so that the run folder stands alone."""
        run_dir.mkdir(parents=True, exist_ok=True)
        for f in FILES:
            if (self.dir / f).is_file():
                atomic_write(run_dir / f, lambda p, src=self.dir / f: shutil.copyfile(src, p))
