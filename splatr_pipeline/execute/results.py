"""Per-episode execution results: a JSON document and a one-row Parquet table per episode.

``results/result.json`` holds everything (metrics, per-object energies, per-match outcomes, step
accounting, config); ``results/result.parquet`` holds the :data:`RESULT_TABLE` row that
``splatr eval`` aggregates.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from splatr_data.io import atomic_write_json, read_json
from splatr_data.tables import TableSpec, read_table, write_table

RESULT_JSON = "result.json"
RESULT_PARQUET = "result.parquet"

RESULT_TABLE = TableSpec(
    name="execute_result",
    version="1",
    schema=pa.schema(
        [
            ("episode_id", pa.string()),
            ("world", pa.string()),
            ("profile", pa.string()),
            ("budget_name", pa.string()),
            ("budget_steps", pa.int64()),
            ("exploration_steps", pa.int64()),
            ("execution_steps", pa.int64()),
            ("stopped_by_budget", pa.bool_()),
            ("n_matches", pa.int64()),
            ("n_placed", pa.int64()),
            ("n_opened", pa.int64()),
            ("fixed_strict", pa.float64()),
            ("fixed", pa.float64()),
            ("success", pa.float64()),
            ("misplaced", pa.float64()),
            ("energy_remaining", pa.float64()),
            ("start_misplaced", pa.int64()),
            ("end_misplaced", pa.int64()),
            ("newly_misplaced", pa.int64()),
            ("start_energy", pa.float64()),
            ("end_energy", pa.float64()),
            ("seconds", pa.float64()),
        ]
    ),
)


@dataclass
class EpisodeResult:
    """The outcome of executing one episode. Metric names follow RoomR (fractions in [0, 1])."""

    episode_id: str
    world: str
    profile: str
    budget_name: str
    budget_steps: int
    exploration_steps: int
    execution_steps: int
    stopped_by_budget: bool
    n_matches: int
    n_placed: int
    n_opened: int
    fixed_strict: float
    fixed: float
    success: float
    #: None where no object started misplaced / the start energy is 0 (as the challenge)
    misplaced: float | None
    energy_remaining: float | None
    start_misplaced: int
    end_misplaced: int
    newly_misplaced: int
    start_energy: float
    end_energy: float
    seconds: float
    #: per object: name, category, start/end energy, misplaced flags (ground truth, scoring only)
    objects: list[dict[str, Any]] = field(default_factory=list)
    #: per match: asdict(MatchOutcome)
    outcomes: list[dict[str, Any]] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    #: splatr_pipeline.metrics.EpisodeMetrics.to_dict()
    metrics: dict[str, Any] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: d[k] for k in RESULT_TABLE.schema.names}

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "splatr.execute_result", "format_version": "1", **asdict(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeResult:
        names = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in names})


def write_result(results_dir: Path, result: EpisodeResult, *, config_hash: str = "") -> Path:
    """Write ``result.json`` and ``result.parquet`` into ``results_dir``; returns the JSON path."""
    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    write_table(results_dir / RESULT_PARQUET, RESULT_TABLE, [result.row()], config_hash=config_hash)
    p = results_dir / RESULT_JSON
    atomic_write_json(p, result.to_dict())
    return p


def read_result(results_dir: Path) -> EpisodeResult:
    return EpisodeResult.from_dict(read_json(Path(results_dir) / RESULT_JSON, "execution result"))


def has_result(results_dir: Path) -> bool:
    return (Path(results_dir) / RESULT_JSON).is_file() and (
        Path(results_dir) / RESULT_PARQUET
    ).is_file()


def read_result_rows(results_dirs: list[Path]) -> pa.Table:
    """All episodes' result rows as one table (schema-checked)."""
    tables = [read_table(Path(d) / RESULT_PARQUET, RESULT_TABLE) for d in results_dirs]
    if not tables:
        return RESULT_TABLE.empty()
    return pa.concat_tables(tables)
