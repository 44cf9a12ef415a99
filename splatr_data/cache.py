"""Stage cache: each offline stage's output is a folder keyed by what produced it.

``key = sha256(stage, stage version, config, input content hashes)``; a re-run with the same
inputs finds the folder and reuses it, any change to inputs, config or version gives a new key.
Outputs are written into a temp folder and renamed into place only when the stage finished, so a
killed stage leaves no half output (its temp folder is swept on the next run). Each committed
folder holds ``stage.json``: stage, version, config, inputs, file hashes, content hash, timing.

Layout: ``<cache root>/<stage>/<key>/``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from splatr_data import FORMAT_VERSION, __version__
from splatr_data.errors import IntegrityError, NotFoundError, OverwriteError
from splatr_data.io import (
    atomic_write_json,
    iter_files,
    read_json,
    sha256_bytes,
    sha256_file,
    stable_json,
)

log = logging.getLogger(__name__)

STAGE_FILE = "stage.json"
CHECKSUM_FILE = "checksums.json"


def checksum_tree(root: Path, *, exclude: tuple[str, ...] = (CHECKSUM_FILE,)) -> dict[str, list]:
    """``{relative path: [sha256, size]}`` of every file under ``root`` (sorted)."""
    root = Path(root)
    out: dict[str, list] = {}
    for p in iter_files(root):
        rel = p.relative_to(root).as_posix()
        if rel in exclude:
            continue
        out[rel] = [sha256_file(p), p.stat().st_size]
    return out


def tree_hash(checksums: dict[str, list]) -> str:
    """One hash for a folder's content: the hash of its sorted checksum listing."""
    return sha256_bytes(stable_json(checksums).encode())


def verify_tree(root: Path, checksums: dict[str, list]) -> list[str]:
    """Problems (one line each) where files under ``root`` differ from ``checksums``."""
    root = Path(root)
    problems = []
    for rel, (sha, size) in sorted(checksums.items()):
        p = root / rel
        if not p.is_file():
            problems.append(f"{p}: missing")
        elif p.stat().st_size != size:
            problems.append(f"{p}: size {p.stat().st_size} != {size} in the checksums")
        elif sha256_file(p) != sha:
            problems.append(f"{p}: sha256 differs from the checksums")
    return problems


def config_hash(config: dict[str, Any]) -> str:
    return sha256_bytes(stable_json(config).encode())[:16]


class StageCache:
    """Stage outputs of one episode (or any scope) under ``root``."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def key(self, stage: str, version: str, config: dict[str, Any], inputs: dict[str, str]) -> str:
        payload = {"stage": stage, "version": version, "config": config, "inputs": inputs}
        return sha256_bytes(stable_json(payload).encode())[:20]

    def path(self, stage: str, key: str) -> Path:
        return self.root / stage / key

    def has(self, stage: str, key: str) -> bool:
        return (self.path(stage, key) / STAGE_FILE).is_file()

    def record(self, stage: str, key: str) -> dict[str, Any]:
        p = self.path(stage, key) / STAGE_FILE
        return read_json(p, "stage record")

    def content_hash(self, stage: str, key: str) -> str:
        return self.record(stage, key)["content_hash"]

    def keys(self, stage: str) -> list[str]:
        d = self.root / stage
        if not d.is_dir():
            return []
        return sorted(p.name for p in d.iterdir() if (p / STAGE_FILE).is_file())

    def latest(self, stage: str) -> tuple[str, Path]:
        """The most recently committed output of ``stage``."""
        keys = self.keys(stage)
        if not keys:
            raise NotFoundError(f"no cached output of stage {stage!r}", self.root / stage)
        key = max(keys, key=lambda k: self.record(stage, k).get("created_ns", 0))
        return key, self.path(stage, key)

    def stages(self) -> list[str]:
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and self.keys(p.name))

    def sweep(self, stage: str) -> int:
        """Remove temp folders left by killed runs of ``stage``; returns how many."""
        d = self.root / stage
        n = 0
        if d.is_dir():
            for p in d.iterdir():
                if p.name.startswith(".tmp-"):
                    shutil.rmtree(p, ignore_errors=True)
                    n += 1
        return n

    @contextlib.contextmanager
    def writer(
        self,
        stage: str,
        key: str,
        *,
        version: str,
        config: dict[str, Any],
        inputs: dict[str, str],
        overwrite: bool = False,
    ) -> Iterator[Path]:
        """Yield a temp folder to write the stage's files into; commit it atomically on success."""
        final = self.path(stage, key)
        if self.has(stage, key) and not overwrite:
            raise OverwriteError(f"stage {stage!r} output {key} exists", final)
        self.sweep(stage)
        tmp = self.root / stage / f".tmp-{key}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir(parents=True)
        t0 = time.perf_counter()
        try:
            yield tmp
            files = checksum_tree(tmp, exclude=(STAGE_FILE,))
            record = {
                "kind": "splatr.stage",
                "format_version": FORMAT_VERSION,
                "splatr_version": __version__,
                "stage": stage,
                "version": version,
                "key": key,
                "config": config,
                "config_hash": config_hash(config),
                "inputs": inputs,
                "files": files,
                "content_hash": tree_hash(files),
                "seconds": round(time.perf_counter() - t0, 3),
                "created_ns": time.time_ns(),
            }
            atomic_write_json(tmp / STAGE_FILE, record)
            if final.exists():
                old = final.with_name(f".tmp-old-{key}-{uuid.uuid4().hex[:8]}")
                os.replace(final, old)
                os.replace(tmp, final)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def verify(self, stage: str, key: str) -> list[str]:
        rec = self.record(stage, key)
        problems = verify_tree(self.path(stage, key), rec["files"])
        if not problems and tree_hash(rec["files"]) != rec["content_hash"]:
            problems.append(
                f"{self.path(stage, key) / STAGE_FILE}: content hash does not match files"
            )
        return problems

    def check(self, stage: str, key: str) -> None:
        problems = self.verify(stage, key)
        if problems:
            raise IntegrityError("; ".join(problems[:3]), self.path(stage, key))
