"""Parquet tables with declared schemas.

Every table splatr writes has a :class:`TableSpec` (name, version, pyarrow schema). Files carry
the table name, table version, dataset format version and the producing config's hash in their
Parquet key-value metadata, so a reader can say exactly what is wrong with a file it is given.
Columns are snake_case; times are int64 nanoseconds; embeddings are fixed-size float32 lists.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from splatr_data import FORMAT_VERSION
from splatr_data.errors import CorruptFileError, NotFoundError, SchemaMismatchError
from splatr_data.io import atomic_write_bytes, check_version

META_TABLE = b"splatr.table"
META_TABLE_VERSION = b"splatr.table_version"
META_FORMAT = b"splatr.format_version"
META_CONFIG = b"splatr.config_hash"


@dataclass(frozen=True)
class TableSpec:
    """A declared table: readers and writers agree on ``schema`` exactly."""

    name: str
    version: str
    schema: pa.Schema

    def empty(self) -> pa.Table:
        return self.schema.empty_table()


def embedding(dim: int) -> pa.DataType:
    """Fixed-size float32 list type for an embedding of ``dim`` values."""
    return pa.list_(pa.float32(), dim)


def _as_table(spec: TableSpec, rows: pa.Table | list[dict[str, Any]]) -> pa.Table:
    if isinstance(rows, pa.Table):
        table = rows
    else:
        try:
            table = pa.Table.from_pylist(list(rows), schema=spec.schema)
        except (pa.ArrowInvalid, pa.ArrowTypeError, KeyError, TypeError) as exc:
            raise SchemaMismatchError(f"rows do not fit table {spec.name!r}: {exc}") from None
    if not table.schema.equals(spec.schema, check_metadata=False):
        try:
            table = table.select(spec.schema.names).cast(spec.schema)
        except (pa.ArrowInvalid, KeyError, ValueError) as exc:
            raise SchemaMismatchError(
                f"table {spec.name!r} has schema {table.schema}, expected {spec.schema} ({exc})"
            ) from None
    return table


def write_table(
    path: str | Path,
    spec: TableSpec,
    rows: pa.Table | list[dict[str, Any]],
    *,
    config_hash: str = "",
    extra_metadata: dict[str, str] | None = None,
) -> Path:
    """Write ``rows`` as a Parquet file (temp + rename). Returns the path."""
    path = Path(path)
    table = _as_table(spec, rows)
    meta = {
        META_TABLE: spec.name.encode(),
        META_TABLE_VERSION: spec.version.encode(),
        META_FORMAT: FORMAT_VERSION.encode(),
        META_CONFIG: config_hash.encode(),
        **{f"splatr.{k}".encode(): str(v).encode() for k, v in (extra_metadata or {}).items()},
    }
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    atomic_write_bytes(path, buf.getvalue())
    return path


def table_metadata(path: str | Path) -> dict[str, str]:
    """The splatr key-value metadata of a Parquet file (without reading its data)."""
    path = Path(path)
    if not path.is_file():
        raise NotFoundError("table not found", path)
    try:
        schema = pq.read_schema(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise CorruptFileError(f"not a readable Parquet file ({exc})", path) from None
    md = schema.metadata or {}
    return {k.decode(): v.decode() for k, v in md.items() if k.startswith(b"splatr.")}


def read_table(path: str | Path, spec: TableSpec) -> pa.Table:
    """Read a table and check it is ``spec``: name, version, format version and schema."""
    path = Path(path)
    md = table_metadata(path)
    name = md.get(META_TABLE.decode())
    if name is None:
        raise CorruptFileError("Parquet file was not written by splatr (no splatr.table)", path)
    if name != spec.name:
        raise SchemaMismatchError(f"holds table {name!r}, expected {spec.name!r}", path)
    check_version(md.get(META_FORMAT.decode(), "0"), FORMAT_VERSION, path, "table")
    found_version = md.get(META_TABLE_VERSION.decode())
    if found_version != spec.version:
        raise SchemaMismatchError(
            f"table {spec.name!r} has version {found_version}, this splatr reads {spec.version}; "
            "re-run the stage that writes it",
            path,
        )
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise CorruptFileError(f"truncated or damaged Parquet file ({exc})", path) from None
    if not table.schema.equals(spec.schema, check_metadata=False):
        raise SchemaMismatchError(
            f"schema differs from table {spec.name!r} v{spec.version}: "
            f"found {_describe(table.schema)}, expected {_describe(spec.schema)}",
            path,
        )
    return table


def _describe(schema: pa.Schema) -> str:
    return "{" + ", ".join(f"{f.name}: {f.type}" for f in schema) + "}"
