"""Parquet tables and the stage cache: schemas enforced, atomic writes, reuse and recompute."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pytest

from splatr_data.cache import StageCache
from splatr_data.errors import (
    CorruptFileError,
    FormatVersionError,
    OverwriteError,
    SchemaMismatchError,
)
from splatr_data.tables import TableSpec, embedding, read_table, table_metadata, write_table

DETECTIONS = TableSpec(
    "test_detections",
    "1",
    pa.schema(
        [
            ("frame", pa.int32()),
            ("t_ns", pa.int64()),
            ("score", pa.float32()),
            ("embedding", embedding(8)),
        ]
    ),
)


def rows(n=5):
    return [
        {
            "frame": i,
            "t_ns": i * 10**8,
            "score": 0.5 + i / 10,
            "embedding": np.arange(8, dtype=np.float32) + i,
        }
        for i in range(n)
    ]


def test_table_round_trip_with_metadata_opens_in_pandas_and_duckdb(tmp_path):
    import duckdb
    import pandas as pd

    p = write_table(tmp_path / "d.parquet", DETECTIONS, rows(), config_hash="abc123")
    t = read_table(p, DETECTIONS)
    assert t.num_rows == 5 and t.schema.field("embedding").type == pa.list_(pa.float32(), 8)
    md = table_metadata(p)
    assert md["splatr.table"] == "test_detections" and md["splatr.config_hash"] == "abc123"
    assert md["splatr.format_version"] == "1.0"
    df = pd.read_parquet(p)
    assert list(df.columns) == ["frame", "t_ns", "score", "embedding"] and len(df) == 5
    n, s = duckdb.sql(f"SELECT count(*), sum(frame) FROM '{p}'").fetchall()[0]
    assert (n, s) == (5, 10)


def test_table_schema_mismatch_version_and_foreign_files(tmp_path):
    p = write_table(tmp_path / "d.parquet", DETECTIONS, rows())
    other = TableSpec(
        "test_detections", "1", pa.schema([("frame", pa.int32()), ("score", pa.float64())])
    )
    with pytest.raises(SchemaMismatchError, match="schema differs"):
        read_table(p, other)
    with pytest.raises(SchemaMismatchError, match="holds table 'test_detections'"):
        read_table(p, dataclasses.replace(DETECTIONS, name="nodes"))
    with pytest.raises(SchemaMismatchError, match="version 1, this splatr reads 2"):
        read_table(p, dataclasses.replace(DETECTIONS, version="2"))
    with pytest.raises(SchemaMismatchError, match="do not fit"):
        write_table(tmp_path / "bad.parquet", DETECTIONS, [{"frame": "x"}])
    (tmp_path / "foreign.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(CorruptFileError, match="foreign.parquet"):
        read_table(tmp_path / "foreign.parquet", DETECTIONS)
    import pyarrow.parquet as pq

    t = pa.table({"frame": [1]}).replace_schema_metadata(
        {
            b"splatr.table": b"test_detections",
            b"splatr.format_version": b"7.0",
            b"splatr.table_version": b"1",
        }
    )
    pq.write_table(t, tmp_path / "newer.parquet")
    with pytest.raises(FormatVersionError, match="7.0"):
        read_table(tmp_path / "newer.parquet", DETECTIONS)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError):
        read_table(p, DETECTIONS)


def test_stage_cache_reuses_identical_inputs_and_recomputes_on_change(tmp_path):
    cache = StageCache(tmp_path / "stages")
    cfg = {"steps": 100, "lr": 0.01}
    inputs = {"recording:walkthrough": "h1"}
    k1 = cache.key("splat", "1", cfg, inputs)
    assert cache.key("splat", "1", dict(reversed(cfg.items())), inputs) == k1  # order-free
    assert cache.key("splat", "1", {**cfg, "steps": 101}, inputs) != k1
    assert cache.key("splat", "2", cfg, inputs) != k1
    assert cache.key("splat", "1", cfg, {"recording:walkthrough": "h2"}) != k1
    assert not cache.has("splat", k1)
    with cache.writer("splat", k1, version="1", config=cfg, inputs=inputs) as tmp:
        (tmp / "out.txt").write_text("gaussians")
        assert not cache.has("splat", k1)  # not visible until committed
    assert cache.has("splat", k1)
    rec = cache.record("splat", k1)
    assert rec["config"] == cfg and rec["inputs"] == inputs and "out.txt" in rec["files"]
    assert cache.verify("splat", k1) == []
    with pytest.raises(OverwriteError):
        with cache.writer("splat", k1, version="1", config=cfg, inputs=inputs):
            pass
    # a failing stage leaves nothing behind
    k2 = cache.key("splat", "1", {**cfg, "steps": 5}, inputs)
    with pytest.raises(RuntimeError):
        with cache.writer("splat", k2, version="1", config=cfg, inputs=inputs) as tmp:
            (tmp / "half.txt").write_text("partial")
            raise RuntimeError("killed")
    assert not cache.has("splat", k2)
    assert [p.name for p in (tmp_path / "stages" / "splat").iterdir()] == [k1]
    (cache.path("splat", k1) / "out.txt").write_text("gaussianz")
    assert any("sha256" in p for p in cache.verify("splat", k1))


@dataclass(frozen=True)
class CountConfig:
    factor: int = 2


def run_count(ctx):
    """A tiny real stage: counts recorded frames and writes factor * count."""
    from splatr_data.recording import RecordingReader

    n = len(RecordingReader(ctx.input_dir("recording:walkthrough")))
    (ctx.out_dir / "count.json").write_text(json.dumps({"value": n * ctx.config.factor}))
    CALLS.append(ctx.config.factor)


CALLS: list[int] = []


def test_run_stages_caches_and_recomputes(tmp_path, monkeypatch):
    from splatr_data.dataset import Dataset
    from splatr_data.types import EpisodeSpec
    from splatr_pipeline import stages as stages_mod
    from tests.splatr_data.test_recording import write_recording

    monkeypatch.setattr(
        stages_mod,
        "STAGES",
        [
            stages_mod.StageSpec(
                "count",
                "1",
                ("recording:walkthrough",),
                f"{__name__}:CountConfig",
                f"{__name__}:run_count",
            )
        ],
    )
    ds = Dataset.create(tmp_path / "ds")
    ep = ds.episode("room__dev__0")
    ep.write_spec(EpisodeSpec("room__dev__0", "mujoco", "room", "dev", 0, seed=1))
    write_recording(ep.recording_dir("walkthrough"), 3)
    ep.register_recording("walkthrough")
    CALLS.clear()
    r1 = stages_mod.run_stages(ds, "room__dev__0", stages_mod.ProcessOptions(device="cpu"))
    r2 = stages_mod.run_stages(ds, "room__dev__0", stages_mod.ProcessOptions(device="cpu"))
    assert [r.cached for r in r1 + r2] == [False, True] and CALLS == [2]
    assert r1[0].key == r2[0].key
    r3 = stages_mod.run_stages(
        ds,
        "room__dev__0",
        stages_mod.ProcessOptions(device="cpu", overrides={"count": {"factor": 3}}),
    )
    assert not r3[0].cached and r3[0].key != r1[0].key and CALLS == [2, 3]
    assert json.loads((r3[0].path / "count.json").read_text()) == {"value": 9}
    assert stages_mod.current_stage_dir(ep, "count") == r3[0].path
