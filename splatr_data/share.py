"""Share datasets by URL: push to / pull from any fsspec target (local path, s3://, hf://, ...)."""

from __future__ import annotations

import logging
from pathlib import Path

from splatr_data.dataset import INFO_FILE, Dataset
from splatr_data.errors import NotFoundError, OverwriteError

log = logging.getLogger(__name__)


def _fs(url: str):
    import fsspec

    fs, path = fsspec.core.url_to_fs(url)
    return fs, path.rstrip("/")


def push(root: str | Path, url: str, *, overwrite: bool = False) -> int:
    """Copy a dataset to ``url``; returns the number of files. Refuses to replace one there."""
    ds = Dataset.open(root)
    fs, base = _fs(url)
    if fs.exists(f"{base}/{INFO_FILE}") and not overwrite:
        raise OverwriteError(f"a dataset exists at {url}; pass --overwrite to replace it")
    files = [p for p in sorted(ds.root.rglob("*")) if p.is_file() and not p.name.endswith(".lock")]
    for p in files:
        rel = p.relative_to(ds.root).as_posix()
        fs.makedirs(f"{base}/{Path(rel).parent.as_posix()}", exist_ok=True)
        fs.put_file(str(p), f"{base}/{rel}")
    return len(files)


def pull(url: str, root: str | Path, *, overwrite: bool = False) -> int:
    """Copy a dataset from ``url`` into ``root`` (which must not hold data unless overwrite)."""
    fs, base = _fs(url)
    if not fs.exists(f"{base}/{INFO_FILE}"):
        raise NotFoundError(f"no splatr dataset at {url} (no {INFO_FILE})")
    root = Path(root)
    if root.exists() and any(root.iterdir()) and not overwrite:
        raise OverwriteError("folder is not empty; pass --overwrite", root)
    n = 0
    for remote in sorted(fs.find(base)):
        rel = remote[len(base) :].lstrip("/")
        local = root / rel
        local.parent.mkdir(parents=True, exist_ok=True)
        fs.get_file(remote, str(local))
        n += 1
    return n
