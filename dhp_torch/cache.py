"""Reuse of a training across evaluation settings (the paper trains at τ = 2, evaluates τ = 1…4).

``train_cache=DIR`` keys a training by the configuration that determines it (plant, training
delay, algorithm, model, trainer, seed): a sweep over ``eval.delay`` trains once per key and every
other job loads the stored networks. Entries are written to a temporary folder and renamed into
place; a file lock per key makes parallel jobs (joblib, submitit) wait for the one that trains.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from dhp_torch.checkpoint import MODEL_FILE, NETWORKS_FILE

TRAINING_KEYS = ("plant", "delay", "algo", "model", "trainer", "seed")
FILES = (NETWORKS_FILE, MODEL_FILE, "training.json")
IGNORED = {"trainer": ("progress",)}  # settings that do not change the result


def training_key(cfg: DictConfig) -> str:
    """sha256 of the resolved training-relevant config."""
    part = {
        k: OmegaConf.to_container(cfg[k], resolve=True) if isinstance(cfg[k], DictConfig) else cfg[k]
        for k in TRAINING_KEYS
        if k in cfg
    }
    for k, names in IGNORED.items():
        for name in names:
            part.get(k, {}).pop(name, None)
    return hashlib.sha256(OmegaConf.to_yaml(OmegaConf.create(part)).encode()).hexdigest()


class TrainingCache:
    """One cache entry: ``root/<plant>-<algo>-seed<seed>-<key>/`` holding :data:`FILES`."""

    def __init__(self, root: str | Path, cfg: DictConfig, algo: str) -> None:
        self.root = Path(root).expanduser()
        key = training_key(cfg)
        self.dir = self.root / f"{cfg.plant.name}-{algo}-seed{cfg.seed}-{key[:16]}"
        self.key = key

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the entry's lock: a second job with the same key waits, then finds the entry."""
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / f"{self.dir.name}.lock", "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def hit(self) -> bool:
        """A complete entry: its key and training.json (networks.pt too, unless that training diverged)."""
        return (self.dir / "key").is_file() and (self.dir / "training.json").is_file()

    def store(self, run_dir: Path) -> None:
        """Copy the run's training files into the entry, atomically (tmp folder, then rename)."""
        tmp = Path(tempfile.mkdtemp(dir=self.root, prefix=f".{self.dir.name}."))
        try:
            for f in FILES:
                if (run_dir / f).is_file():
                    shutil.copy2(run_dir / f, tmp / f)
            (tmp / "key").write_text(self.key + "\n")
            if self.dir.exists():
                shutil.rmtree(self.dir)
            tmp.rename(self.dir)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)

    def restore(self, run_dir: Path) -> None:
        """Copy the entry's files into ``run_dir`` so that the run directory stands alone."""
        run_dir.mkdir(parents=True, exist_ok=True)
        for f in FILES:
            if (self.dir / f).is_file():
                shutil.copy2(self.dir / f, run_dir / f)
