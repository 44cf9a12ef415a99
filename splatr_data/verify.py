"""Dataset inspection and verification: what a dataset holds, and whether every byte is intact.

``verify_dataset`` checks the manifest's artifacts against their checksum listings and content
hashes, every file's sha256 and size, recordings' metadata and array schemas, and every Parquet
file's readability and splatr metadata. It returns problems as one line each; an empty list means
the dataset is intact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from splatr_data.cache import CHECKSUM_FILE, STAGE_FILE, tree_hash, verify_tree
from splatr_data.dataset import Dataset
from splatr_data.errors import DataError
from splatr_data.io import read_json, sha256_file


@dataclass
class VerifyReport:
    checked_artifacts: int = 0
    checked_files: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _verify_parquet(path: Path) -> list[str]:
    import pyarrow.parquet as pq

    from splatr_data.tables import table_metadata

    try:
        md = table_metadata(path)
        if "splatr.table" not in md:
            return [f"{path}: Parquet file without splatr table metadata"]
        pq.read_table(path)
    except DataError as exc:
        return [str(exc)]
    except Exception as exc:  # any read failure is a problem to report
        return [f"{path}: unreadable Parquet ({exc.__class__.__name__}: {exc})"]
    return []


def _verify_recording(path: Path) -> list[str]:
    from splatr_data.recording import RecordingReader

    try:
        r = RecordingReader(path)
        r.actions()
        if len(r):
            r.rgb(len(r) - 1)
            r.depth_m(len(r) - 1)
    except DataError as exc:
        return [str(exc)]
    return []


def verify_dataset(ds: Dataset) -> VerifyReport:
    report = VerifyReport()
    try:
        manifest = ds.manifest()
    except DataError as exc:
        report.problems.append(str(exc))
        return report
    for rel, entry in sorted(manifest.get("artifacts", {}).items()):
        path = ds.root / rel
        report.checked_artifacts += 1
        kind = entry.get("kind")
        if not path.exists():
            report.problems.append(f"{path}: artifact in the manifest is missing")
            continue
        if path.is_file():
            report.checked_files += 1
            if path.stat().st_size != entry["size"]:
                report.problems.append(f"{path}: size {path.stat().st_size} != {entry['size']}")
            elif sha256_file(path) != entry["content_hash"]:
                report.problems.append(f"{path}: sha256 differs from the manifest")
            continue
        listing = STAGE_FILE if (path / STAGE_FILE).is_file() else CHECKSUM_FILE
        try:
            doc = read_json(path / listing, "checksum listing")
            files = doc["files"] if listing == STAGE_FILE else doc
        except (DataError, KeyError) as exc:
            report.problems.append(str(exc))
            continue
        if tree_hash(files) != entry["content_hash"]:
            report.problems.append(f"{path / listing}: content hash differs from the manifest")
        report.checked_files += len(files)
        report.problems.extend(verify_tree(path, files))
        for rel_file in files:
            if rel_file.endswith(".parquet"):
                report.problems.extend(_verify_parquet(path / rel_file))
        if kind == "recording":
            report.problems.extend(_verify_recording(path))
    return report


def dataset_info(ds: Dataset) -> dict[str, Any]:
    """A summary: episodes, their recordings (frames, bytes), cached stages, sizes."""
    from splatr_data.errors import IncompleteRecordingError
    from splatr_data.recording import read_recording_meta
    from splatr_data.types import STAGES

    manifest = ds.manifest()
    episodes = []
    total = 0
    for eid in ds.episode_ids():
        ep = ds.episode(eid)
        row: dict[str, Any] = {"episode_id": eid, "recordings": {}, "stages": []}
        try:
            spec = ep.spec
            row.update(world=spec.world, room=spec.room, split=spec.split)
        except DataError:
            row.update(world="?", room="?", split="?")
        for stage in (*STAGES, "execute"):
            rdir = ep.recording_dir(stage)
            if not (rdir / "recording.json").is_file():
                continue
            try:
                meta = read_recording_meta(rdir, allow_incomplete=True)
            except (DataError, IncompleteRecordingError) as exc:
                row["recordings"][stage] = {"error": str(exc)}
                continue
            size = sum(p.stat().st_size for p in rdir.rglob("*") if p.is_file())
            total += size
            row["recordings"][stage] = {
                "frames": meta.get("num_frames")
                if meta.get("complete")
                else meta.get("flushed_frames"),
                "complete": bool(meta.get("complete")),
                "bytes": size,
            }
        row["stages"] = ep.stage_cache.stages()
        row["has_results"] = (ep.results_dir / "result.json").is_file()
        episodes.append(row)
    return {
        "root": str(ds.root),
        "format_version": ds.info.get("format_version"),
        "created": ds.info.get("created"),
        "episodes": episodes,
        "artifacts": len(manifest.get("artifacts", {})),
        "recording_bytes": total,
        "provenance_entries": len(manifest.get("provenance", [])),
    }
