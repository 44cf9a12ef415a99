"""A splatr dataset on disk: episodes, their recordings, ground truth, stage caches, results.

Layout (paths relative to the dataset root; ``meta/info.json`` states them as templates)::

    meta/info.json                       kind, format version, layout, creation
    meta/manifest.json                   episodes, artifacts (content hash, size), provenance
    episodes/<episode_id>/spec.json      EpisodeSpec
    episodes/<episode_id>/<stage>/       recordings: walkthrough, unshuffle (and execute)
    episodes/<episode_id>/ground_truth/  goal/start object states — metrics only
    episodes/<episode_id>/stages/<stage>/<key>/   cached offline stage outputs
    episodes/<episode_id>/results/       execution results

Every recording, stage output and ground-truth folder is an *artifact*: the manifest holds its
content hash (the hash of its per-file checksum listing), so ``verify`` finds any changed byte.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import platform
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from splatr_data import FORMAT_VERSION, __version__
from splatr_data.cache import (
    CHECKSUM_FILE,
    STAGE_FILE,
    StageCache,
    checksum_tree,
    tree_hash,
)
from splatr_data.errors import (
    CorruptFileError,
    DataError,
    NotFoundError,
    OverwriteError,
)
from splatr_data.io import atomic_write_json, check_version, read_json, sha256_file
from splatr_data.types import EpisodeSpec, ObjectState

DATASET_KIND = "splatr.dataset"
INFO_FILE = "meta/info.json"
MANIFEST_FILE = "meta/manifest.json"
LAYOUT = {
    "spec": "episodes/{episode_id}/spec.json",
    "recording": "episodes/{episode_id}/{stage}",
    "ground_truth": "episodes/{episode_id}/ground_truth/{which}.json",
    "stage": "episodes/{episode_id}/stages/{stage}/{key}",
    "results": "episodes/{episode_id}/results",
}


def _now_iso() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


#: serialises manifest updates between threads of one process (flock is per process)
_MANIFEST_THREAD_LOCK = threading.RLock()


class EpisodeStore:
    """One episode's folder inside a dataset."""

    def __init__(self, dataset: Dataset, episode_id: str):
        self.dataset = dataset
        self.episode_id = episode_id
        self.dir = dataset.root / "episodes" / episode_id

    # spec
    @property
    def spec(self) -> EpisodeSpec:
        return EpisodeSpec.from_dict(read_json(self.dir / "spec.json", "episode spec"))

    def write_spec(self, spec: EpisodeSpec, *, overwrite: bool = False) -> None:
        p = self.dir / "spec.json"
        if p.exists() and not overwrite:
            if read_json(p, "episode spec") == json.loads(json.dumps(spec.to_dict())):
                return
            raise OverwriteError("episode spec exists and differs; pass overwrite", p)
        atomic_write_json(p, spec.to_dict())
        self.dataset.register_artifact(p, kind="spec", episode_id=self.episode_id)

    # recordings
    def recording_dir(self, stage: str) -> Path:
        return self.dir / stage

    def has_recording(self, stage: str) -> bool:
        """True when the stage's recording exists and was closed."""
        p = self.recording_dir(stage) / "recording.json"
        if not p.is_file():
            return False
        try:
            return bool(read_json(p, "recording metadata").get("complete"))
        except DataError:
            return False

    def open_recording(self, stage: str, **kwargs: Any):
        from splatr_data.recording import RecordingReader

        return RecordingReader(self.recording_dir(stage), **kwargs)

    def register_recording(self, stage: str) -> None:
        """Write the recording's checksums and enter it in the manifest (after it closed)."""
        self.dataset.register_artifact(
            self.recording_dir(stage), kind="recording", episode_id=self.episode_id, stage=stage
        )

    # ground truth (metrics only)
    def ground_truth_path(self, which: str) -> Path:
        return self.dir / "ground_truth" / f"{which}.json"

    def write_ground_truth(self, which: str, objects: list[ObjectState], **extra: Any) -> None:
        p = self.ground_truth_path(which)
        atomic_write_json(
            p,
            {
                "kind": "splatr.ground_truth",
                "format_version": FORMAT_VERSION,
                "which": which,
                "objects": [o.to_dict() for o in objects],
                **extra,
            },
        )
        self.dataset.register_artifact(p, kind="ground_truth", episode_id=self.episode_id)

    def read_ground_truth(self, which: str) -> list[ObjectState]:
        p = self.ground_truth_path(which)
        d = read_json(p, "ground-truth states")
        check_version(str(d.get("format_version", "")), FORMAT_VERSION, p, "ground truth")
        return [ObjectState.from_dict(o) for o in d["objects"]]

    # caches and results
    @property
    def stage_cache(self) -> StageCache:
        return StageCache(self.dir / "stages")

    @property
    def results_dir(self) -> Path:
        return self.dir / "results"


class Dataset:
    """A dataset root. ``create`` makes a new one; ``open`` checks kind and format version."""

    def __init__(self, root: Path, info: dict[str, Any]):
        self.root = Path(root)
        self.info = info

    @classmethod
    def create(cls, root: str | Path, *, exist_ok: bool = False) -> Dataset:
        root = Path(root)
        if (root / INFO_FILE).is_file():
            if exist_ok:
                return cls.open(root)
            raise OverwriteError("a dataset exists here; open it instead", root)
        if root.exists() and any(root.iterdir()):
            raise OverwriteError("folder exists, is not empty and is not a splatr dataset", root)
        info = {
            "kind": DATASET_KIND,
            "format_version": FORMAT_VERSION,
            "splatr_version": __version__,
            "created": _now_iso(),
            "layout": LAYOUT,
            "recording": {
                "arrays": "arrays.zarr (Zarr v3): rgb uint8 [T,H,W,3], depth_mm uint16 [T,H,W], "
                "T_world_cam float64 [T,4,4] camera-to-world (OpenCV camera, z-up world, metres), "
                "step int64 [T], t_ns int64 [T], seg int32 [T,H,W] (ground truth, optional)",
                "events": "events.mcap: foxglove.CompressedImage, foxglove.CameraCalibration, "
                "foxglove.FrameTransform, splatr.AgentAction, splatr.GroundTruthObjects",
            },
        }
        atomic_write_json(root / INFO_FILE, info)
        ds = cls(root, info)
        atomic_write_json(
            root / MANIFEST_FILE,
            {
                "kind": "splatr.manifest",
                "format_version": FORMAT_VERSION,
                "episodes": {},
                "artifacts": {},
                "provenance": [],
            },
        )
        return ds

    @classmethod
    def open(cls, root: str | Path) -> Dataset:
        root = Path(root)
        if not root.is_dir():
            raise NotFoundError("dataset folder not found", root)
        info = read_json(root / INFO_FILE, "dataset info (meta/info.json)")
        if not isinstance(info, dict) or info.get("kind") != DATASET_KIND:
            raise CorruptFileError("not a splatr dataset info file", root / INFO_FILE)
        check_version(
            str(info.get("format_version", "")), FORMAT_VERSION, root / INFO_FILE, "dataset"
        )
        return cls(root, info)

    @classmethod
    def open_or_create(cls, root: str | Path) -> Dataset:
        return cls.create(root, exist_ok=True)

    # episodes
    def episode_ids(self) -> list[str]:
        d = self.root / "episodes"
        if not d.is_dir():
            return []
        return sorted(p.name for p in d.iterdir() if (p / "spec.json").is_file())

    def episode(self, episode_id: str) -> EpisodeStore:
        return EpisodeStore(self, episode_id)

    def require_episode(self, episode_id: str) -> EpisodeStore:
        ep = self.episode(episode_id)
        if not (ep.dir / "spec.json").is_file():
            raise NotFoundError(f"episode {episode_id!r} is not in this dataset", self.root)
        return ep

    # manifest
    @contextlib.contextmanager
    def _manifest_locked(self) -> Iterator[dict[str, Any]]:
        lock_path = self.root / "meta" / ".manifest.lock"
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        # flock excludes other processes; threads of this one (a recording closing in the
        # background while the next stage starts) are excluded by the thread lock
        with _MANIFEST_THREAD_LOCK, open(lock_path, "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                manifest = self.manifest()
                yield manifest
                atomic_write_json(self.root / MANIFEST_FILE, manifest)
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def manifest(self) -> dict[str, Any]:
        p = self.root / MANIFEST_FILE
        m = read_json(p, "dataset manifest")
        check_version(str(m.get("format_version", "")), FORMAT_VERSION, p, "manifest")
        return m

    def register_artifact(
        self, path: Path, *, kind: str, episode_id: str | None = None, **extra: Any
    ) -> dict[str, Any]:
        """Hash a file or folder and enter it in the manifest (folders get a checksums.json)."""
        path = Path(path)
        rel = path.relative_to(self.root).as_posix()
        if path.is_dir():
            if (path / STAGE_FILE).is_file():
                rec = read_json(path / STAGE_FILE, "stage record")
                files, content = rec["files"], rec["content_hash"]
            else:
                files = checksum_tree(path)
                atomic_write_json(path / CHECKSUM_FILE, files)
                content = tree_hash(files)
            size = sum(s for _, s in files.values())
            n_files = len(files)
        else:
            content, size, n_files = sha256_file(path), path.stat().st_size, 1
        entry = {"kind": kind, "content_hash": content, "size": size, "n_files": n_files, **extra}
        if episode_id is not None:
            entry["episode"] = episode_id
        with self._manifest_locked() as m:
            m["artifacts"][rel] = entry
            if episode_id is not None:
                ep = m["episodes"].setdefault(episode_id, {"artifacts": []})
                if rel not in ep["artifacts"]:
                    ep["artifacts"].append(rel)
                    ep["artifacts"].sort()
        return entry

    def add_provenance(self, command: str, configs: dict[str, Any] | None = None) -> None:
        with self._manifest_locked() as m:
            m["provenance"].append(
                {
                    "time": _now_iso(),
                    "command": command,
                    "splatr_version": __version__,
                    "python": sys.version.split()[0],
                    "host": socket.gethostname(),
                    "platform": platform.platform(),
                    "configs": configs or {},
                }
            )
