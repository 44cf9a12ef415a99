"""Small file helpers every writer uses: atomic writes, content hashes, JSON with checks."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from splatr_data.errors import CorruptFileError, NotFoundError

CHUNK = 1 << 20


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(CHUNK):
            h.update(block)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def stable_json(obj: Any) -> str:
    """Canonical JSON (sorted keys, no spaces): the text hashed for config and input keys."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "value"):  # enums
        return o.value
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_json(path: Path, obj: Any) -> None:
    text = json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n"
    atomic_write_bytes(path, text.encode())


def read_json(path: Path, what: str = "JSON file") -> Any:
    path = Path(path)
    if not path.is_file():
        raise NotFoundError(f"{what} not found", path)
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CorruptFileError(
            f"not a valid {what} ({exc.__class__.__name__}: {exc})", path
        ) from None


def iter_files(root: Path) -> Iterator[Path]:
    """Every regular file under ``root``, sorted, skipping temp files (``.*.tmp``)."""
    for p in sorted(Path(root).rglob("*")):
        if p.is_file() and not (p.name.startswith(".") and p.name.endswith(".tmp")):
            yield p


def check_version(found: str, supported: str, path: Path, what: str) -> None:
    """Refuse files of a newer major format version than this splatr reads."""
    from splatr_data.errors import FormatVersionError

    try:
        f_major = int(str(found).split(".")[0])
    except ValueError:
        raise FormatVersionError(
            f"{what} has an unreadable format version {found!r}", path
        ) from None
    s_major = int(supported.split(".")[0])
    if f_major > s_major:
        raise FormatVersionError(
            f"{what} has format version {found}, newer than {supported} which this splatr reads; "
            "upgrade splatr (pip install -U splatr)",
            path,
        )
    if f_major < s_major:
        raise FormatVersionError(
            f"{what} has old format version {found}; this splatr reads {supported}; "
            "re-record or convert it with an older splatr",
            path,
        )
