"""``splatr eval``: record → process → execute over a set of episodes, then the paper's table and
a failure analysis.

Every step resumes: an episode already recorded is not re-recorded, cached offline stages are
reused by the stage runner, an episode whose result exists (same budget and profile) is not
re-executed. The table aggregates with :func:`splatr_pipeline.metrics.aggregate`.

The failure analysis uses ground truth **for scoring only**: for every object that ends
misplaced it names the first stage that went wrong — ``missed detection`` (no node near where the
object is, or where it belongs), ``wrong match`` (nodes exist, no match pairs them), ``failed
pick``, ``failed place``, ``openness`` (an openable left at the wrong openness), ``budget`` — and
counts objects newly misplaced by false matches.
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from splatr_data.dataset import Dataset, EpisodeStore
from splatr_data.errors import ConfigError
from splatr_data.io import atomic_write_json, read_json
from splatr_data.types import EpisodeSpec, ObjectState, StepBudget
from splatr_pipeline.execute.results import EpisodeResult, has_result, read_result

log = logging.getLogger(__name__)

TABLE_JSON = "table.json"
TABLE_MD = "table.md"
#: per episode, how long recording took when ``splatr eval`` recorded it
RECORD_SECONDS = "record_seconds.json"

CAUSES = (
    "missed detection",
    "wrong match",
    "failed pick",
    "failed place",
    "openness",
    "budget",
)


# ---- failure analysis (ground truth: scoring only) ---------------------------------------------


def _near_box(point: np.ndarray, obj: ObjectState, margin_m: float) -> bool:
    """Whether a point lies within ``margin_m`` of an object's oriented box (axis-aligned test
    on the corners' bounds, inflated)."""
    lo = obj.box_corners.min(axis=0) - margin_m
    hi = obj.box_corners.max(axis=0) + margin_m
    return bool(np.all(point >= lo) and np.all(point <= hi))


@dataclass(frozen=True)
class ObjectFailure:
    episode_id: str
    object_name: str
    category: str
    cause: str
    detail: str = ""


def analyse_episode(
    result: EpisodeResult,
    goal: list[ObjectState],
    start: list[ObjectState],
    nodes: list[dict[str, Any]] | None,
    matches: list[dict[str, Any]] | None,
    *,
    margin_m: float = 0.1,
) -> list[ObjectFailure]:
    """The biggest cause, by stage, for every object misplaced at the end of an episode."""
    goal_by = {o.name: o for o in goal}
    start_by = {o.name: o for o in start}
    outcomes = {int(o["match_id"]): o for o in result.outcomes}
    nodes = [n for n in (nodes or []) if n.get("kept", True)]
    matches = matches or []
    out: list[ObjectFailure] = []
    for row in result.objects:
        if not row["end_misplaced"]:
            continue
        name = row["name"]
        g, s = goal_by.get(name), start_by.get(name)
        if g is None or s is None:
            continue
        if row["newly_misplaced"]:
            moved_by = [o for o in result.outcomes if o.get("held_name") == name]
            detail = f"moved by match {moved_by[0]['match_id']}" if moved_by else "disturbed"
            out.append(ObjectFailure(result.episode_id, name, g.category, "wrong match", detail))
            continue
        if g.openable and not g.pickupable:
            hit = [
                m
                for m in matches
                if m.get("kind") in ("open", "probe")
                and (
                    _near_box(np.asarray(m["current_centroid"]), s, margin_m)
                    or _near_box(np.asarray(m["goal_centroid"]), g, margin_m)
                )
            ]
            if not hit:
                out.append(
                    ObjectFailure(
                        result.episode_id,
                        name,
                        g.category,
                        "openness",
                        "openness change not detected (no open match or probe near it)",
                    )
                )
            else:
                sts = [
                    f"{m['kind']} {m['match_id']} "
                    + outcomes.get(int(m["match_id"]), {}).get("status", "not run")
                    for m in hit
                ]
                out.append(
                    ObjectFailure(result.episode_id, name, g.category, "openness", "; ".join(sts))
                )
            continue
        cur_nodes = [
            n
            for n in nodes
            if n.get("side") == "current" and _near_box(np.asarray(n["centroid"]), s, margin_m)
        ]
        goal_nodes = [
            n
            for n in nodes
            if n.get("side") == "goal" and _near_box(np.asarray(n["centroid"]), g, margin_m)
        ]
        if not cur_nodes or not goal_nodes:
            which = "current" if not cur_nodes else "goal"
            if not cur_nodes and not goal_nodes:
                which = "both sides"
            out.append(
                ObjectFailure(
                    result.episode_id,
                    name,
                    g.category,
                    "missed detection",
                    f"no node on the {which}",
                )
            )
            continue
        cur_ids = {int(n["node_id"]) for n in cur_nodes}
        goal_ids = {int(n["node_id"]) for n in goal_nodes}
        right = [
            m
            for m in matches
            if m.get("kind") != "probe"
            and int(m["current_node_id"]) in cur_ids
            and int(m["goal_node_id"]) in goal_ids
        ]
        if not right:
            out.append(
                ObjectFailure(
                    result.episode_id,
                    name,
                    g.category,
                    "wrong match",
                    "its nodes were not matched to each other",
                )
            )
            continue
        oc = outcomes.get(int(right[0]["match_id"]), {})
        status = oc.get("status", "skipped")
        if status == "budget":
            cause = "budget"
        elif not oc.get("picked") or oc.get("held_name") != name:
            cause = "failed pick"
        else:
            cause = "failed place"
        out.append(
            ObjectFailure(
                result.episode_id,
                name,
                g.category,
                cause,
                f"match {right[0]['match_id']}: {status} {oc.get('message', '')}".strip(),
            )
        )
    return out


def _stage_rows(ep: EpisodeStore, stage: str, file: str) -> list[dict[str, Any]] | None:
    import pyarrow.parquet as pq

    from splatr_data.errors import NotFoundError
    from splatr_pipeline.stages import current_stage_dir

    try:
        p = current_stage_dir(ep, stage) / file
    except NotFoundError:
        return None
    if not p.is_file():
        return None
    cols = [
        c
        for c in pq.read_schema(p).names
        if c not in ("descriptor", "points", "best_mask_png", "refined_mask_png", "mask_png")
    ]
    return pq.read_table(p, columns=cols).to_pylist()


# ---- the table ---------------------------------------------------------------------------------


@dataclass
class EvalTable:
    """The paper's table for one set of episodes, plus counts, timings and failures."""

    world: str
    profile: str
    budget_name: str
    budget: dict[str, int]
    n_episodes: int
    fixed_strict_pct: float
    success_pct: float
    misplaced: float | None
    energy_remaining: float | None
    fixed_pct: float
    counts: dict[str, float]
    seconds_per_stage: dict[str, float]
    failures: dict[str, int]
    failure_rows: list[dict[str, Any]] = field(default_factory=list)
    episodes: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def markdown(self) -> str:
        def f(v: float | None, pct: bool = False) -> str:
            if v is None:
                return "–"
            return f"{v:.2f}" if pct else f"{v:.3f}"

        lines = [
            f"# splatr eval — {self.world}, profile {self.profile}, budget {self.budget_name} "
            f"({self.budget.get('walkthrough')}/{self.budget.get('unshuffle')})",
            "",
            "| episodes | %FixedStrict | %Success | Misplaced | Energy Remaining | %Fixed |",
            "| ---: | ---: | ---: | ---: | ---: | ---: |",
            f"| {self.n_episodes} | {f(self.fixed_strict_pct, True)} | {f(self.success_pct, True)}"
            f" | {f(self.misplaced)} | {f(self.energy_remaining)} | {f(self.fixed_pct, True)} |",
            "",
            "Misplaced and Energy Remaining are fractions (end / start), as in the SplatR paper.",
            "",
            "## Counts",
            "",
            *[f"- {k}: {v:g}" for k, v in self.counts.items()],
            "",
            "## Mean seconds per stage",
            "",
            "| stage | seconds |",
            "| --- | ---: |",
            *[f"| {k} | {v:.1f} |" for k, v in self.seconds_per_stage.items()],
            "",
            "## Failure analysis (objects misplaced at the end, biggest cause by stage)",
            "",
            "| cause | objects |",
            "| --- | ---: |",
            *[f"| {k} | {v} |" for k, v in self.failures.items()],
            "",
        ]
        if self.failure_rows:
            lines += ["| episode | object | cause | detail |", "| --- | --- | --- | --- |"]
            lines += [
                f"| {r['episode_id']} | {r['object_name']} | {r['cause']} | {r['detail']} |"
                for r in self.failure_rows
            ]
        return "\n".join(lines) + "\n"


def stage_seconds(ep: EpisodeStore) -> dict[str, float]:
    """Seconds each cached offline stage took when it was computed (from its stage record)."""
    from splatr_pipeline.stages import current_stages

    out = {}
    for stage, key in current_stages(ep).items():
        if ep.stage_cache.has(stage, key):
            out[stage] = float(ep.stage_cache.record(stage, key).get("seconds", 0.0))
    return out


def build_table(
    dataset: Dataset,
    episode_ids: Sequence[str],
    *,
    world: str,
    profile: str,
    budget_name: str,
    extra_seconds: dict[str, dict[str, float]] | None = None,
) -> EvalTable:
    """Aggregate the results of ``episode_ids`` into the paper's table (see module doc)."""
    from splatr_pipeline.metrics import EpisodeMetrics, aggregate

    results, metrics, failures = [], [], []
    secs: dict[str, list[float]] = {}
    for eid in episode_ids:
        ep = dataset.episode(eid)
        if not has_result(ep.results_dir):
            log.warning("%s has no execution result; left out of the table", eid)
            continue
        r = read_result(ep.results_dir)
        results.append(r)
        metrics.append(EpisodeMetrics.from_dict(r.metrics))
        rec_p = ep.results_dir / RECORD_SECONDS
        recorded = read_json(rec_p, "record timing") if rec_p.is_file() else {}
        timing = {
            **recorded,
            **(extra_seconds or {}).get(eid, {}),
            **stage_seconds(ep),
            "execute": r.seconds,
        }
        for k, v in timing.items():
            secs.setdefault(k, []).append(v)
        failures += analyse_episode(
            r,
            ep.read_ground_truth("goal"),
            ep.read_ground_truth("start"),
            _stage_rows(ep, "refine", "nodes.parquet") or _stage_rows(ep, "nodes", "nodes.parquet"),
            _stage_rows(ep, "match", "matches.parquet"),
        )
    if not results:
        raise ConfigError("no episode has an execution result; run `splatr execute` first")
    agg = aggregate(metrics)
    row = agg.table_row()
    budget = {"walkthrough": 0, "unshuffle": results[0].budget_steps}
    if budget_name in ("official", "splatr"):
        b = StepBudget.named(budget_name)
    else:
        b = dataset.episode(results[0].episode_id).spec.budget
    budget = {"walkthrough": b.walkthrough, "unshuffle": b.unshuffle}
    counts = {
        "episodes": len(results),
        "objects initially misplaced": int(sum(m.num_initially_misplaced for m in metrics)),
        "objects fixed": int(sum(m.num_fixed for m in metrics)),
        "objects newly misplaced": int(sum(m.num_newly_misplaced for m in metrics)),
        "objects misplaced at end": int(sum(m.num_misplaced for m in metrics)),
        "episodes stopped by the budget": int(sum(r.stopped_by_budget for r in results)),
        "matches replayed": int(sum(r.n_matches for r in results)),
        "objects placed": int(sum(r.n_placed for r in results)),
        "openables operated": int(sum(r.n_opened for r in results)),
        "mean exploration steps": float(np.mean([r.exploration_steps for r in results])),
        "mean execution steps": float(np.mean([r.execution_steps for r in results])),
    }
    cause_counts = Counter(f.cause for f in failures)
    return EvalTable(
        world=world,
        profile=profile,
        budget_name=budget_name,
        budget=budget,
        n_episodes=len(results),
        fixed_strict_pct=float(row["fixed_strict_pct"]),
        success_pct=float(row["success_pct"]),
        misplaced=agg.prop_misplaced,
        energy_remaining=agg.energy_prop,
        fixed_pct=float(row["fixed_pct"]),
        counts=counts,
        seconds_per_stage={k: float(np.mean(v)) for k, v in secs.items()},
        failures={c: int(cause_counts.get(c, 0)) for c in CAUSES},
        failure_rows=[asdict(f) for f in failures],
        episodes=[
            {
                "episode_id": r.episode_id,
                **{
                    k: getattr(r, k)
                    for k in (
                        "fixed_strict",
                        "success",
                        "misplaced",
                        "energy_remaining",
                        "fixed",
                        "start_misplaced",
                        "end_misplaced",
                        "newly_misplaced",
                        "exploration_steps",
                        "execution_steps",
                    )
                },
            }
            for r in results
        ],
    )


def write_table_files(dataset: Dataset, table: EvalTable) -> tuple[Path, Path]:
    out = dataset.root / "results"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / TABLE_JSON, table.to_dict())
    md = out / TABLE_MD
    tmp = md.with_name(md.name + ".tmp")
    tmp.write_text(table.markdown(), encoding="utf-8")
    tmp.replace(md)
    return out / TABLE_JSON, md


def print_table(table: EvalTable, console=None) -> None:
    """The table and the failure counts as rich tables."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    t = Table(
        title=f"splatr eval · {table.world} · profile {table.profile} · budget "
        f"{table.budget_name} ({table.budget['walkthrough']}/{table.budget['unshuffle']})"
    )
    for c in ("episodes", "%FixedStrict", "%Success", "Misplaced", "Energy Remaining", "%Fixed"):
        t.add_column(c, justify="right")

    def f(v, nd=3):
        return "–" if v is None else f"{v:.{nd}f}"

    t.add_row(
        str(table.n_episodes),
        f(table.fixed_strict_pct, 2),
        f(table.success_pct, 2),
        f(table.misplaced),
        f(table.energy_remaining),
        f(table.fixed_pct, 2),
    )
    console.print(t)
    c = Table(title="counts")
    c.add_column("what")
    c.add_column("value", justify="right")
    for k, v in table.counts.items():
        c.add_row(k, f"{v:g}")
    console.print(c)
    s = Table(title="mean seconds per stage")
    s.add_column("stage")
    s.add_column("s", justify="right")
    for k, v in table.seconds_per_stage.items():
        s.add_row(k, f"{v:.1f}")
    console.print(s)
    fl = Table(title="failure analysis: objects misplaced at the end, by cause")
    fl.add_column("cause")
    fl.add_column("objects", justify="right")
    for k, v in table.failures.items():
        fl.add_row(k, str(v))
    console.print(fl)


# ---- the loop ----------------------------------------------------------------------------------


@dataclass
class EvalOptions:
    world: str = "mujoco"
    profile: str = "auto"
    budget_name: str = "official"
    device: str = "auto"
    preset: str = "auto"
    show_progress: bool = True
    top_views: bool = False
    #: execute again even where a current result exists (e.g. after changing the executor)
    reexecute: bool = False
    #: stage name -> config overrides (``--set STAGE.FIELD=VALUE``)
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)


def preload_torch() -> None:
    """Import torch (and its compiler stack) before a simulator's GL libraries are loaded.

    In one process with the MuJoCo world (EGL), triton's native library loaded *after* MuJoCo's
    GL stack segfaults (seen on this machine: torch.optim -> torch._dynamo -> triton). Commands
    that run a world and torch stages in one process (eval, demo) call this first.
    """
    try:
        import torch
        import torch._dynamo  # noqa: F401
    except ImportError:  # no torch installed: nothing to preload
        pass


def open_world(name: str, spec: EpisodeSpec | None = None):
    """Construct a world backend from the registry with the episode's camera settings."""
    from recorders.protocol import WorldSettings
    from recorders.registry import get_world

    preload_torch()

    settings = WorldSettings()
    if spec is not None:
        settings = WorldSettings(width=spec.width, height=spec.height, vfov_deg=spec.vfov_deg)
    return get_world(name).world_cls()(settings)


def evaluate(
    dataset: Dataset,
    specs: Sequence[EpisodeSpec],
    options: EvalOptions,
    *,
    on_episode: Callable[[str, str], None] | None = None,
    on_record_step: Callable[[str, int, int], None] | None = None,
) -> EvalTable:
    """Record, process and execute every episode (resuming), then build and write the table.

    ``on_episode(episode_id, phase)`` reports progress (phase: record/process/execute/done);
    ``on_record_step(stage, step, budget)`` is handed to the recorder.
    """
    from recorders.record import episode_complete, record_episode
    from splatr_pipeline.execute.config import split_overrides
    from splatr_pipeline.execute.run import execute_episode
    from splatr_pipeline.stages import ProcessOptions, run_stages

    budget = StepBudget.named(options.budget_name)
    stage_overrides, exec_config = split_overrides(options.overrides)
    extra: dict[str, dict[str, float]] = {}
    world = None
    try:
        for spec in specs:
            eid = spec.episode_id
            extra[eid] = {}
            if episode_complete(dataset, eid):
                recorded = dataset.episode(eid).spec.budget
                if recorded != budget:
                    log.warning(
                        "%s was recorded with budget %s/%s; executing under %s/%s",
                        eid,
                        recorded.walkthrough,
                        recorded.unshuffle,
                        budget.walkthrough,
                        budget.unshuffle,
                    )
            else:
                if on_episode:
                    on_episode(eid, "record")
                if world is None:
                    world = open_world(options.world, spec)
                t0 = time.perf_counter()
                record_episode(world, spec, dataset, progress=on_record_step)
                extra[eid]["record"] = time.perf_counter() - t0
                ep = dataset.episode(eid)
                ep.results_dir.mkdir(parents=True, exist_ok=True)
                atomic_write_json(ep.results_dir / RECORD_SECONDS, {"record": extra[eid]["record"]})
            if on_episode:
                on_episode(eid, "process")
            t0 = time.perf_counter()
            runs = run_stages(
                dataset,
                eid,
                ProcessOptions(
                    device=options.device,
                    profile=options.profile,
                    preset=options.preset,
                    show_progress=options.show_progress,
                    overrides=stage_overrides,
                ),
            )
            ep = dataset.episode(eid)
            if not options.reexecute and _result_current(ep, options, runs, exec_config):
                if on_episode:
                    on_episode(eid, "done")
                continue
            if on_episode:
                on_episode(eid, "execute")
            if world is None:
                world = open_world(options.world, spec)
            execute_episode(
                dataset,
                eid,
                world,
                budget=budget,
                budget_name=options.budget_name,
                config=exec_config,
                top_views=options.top_views,
            )
            if on_episode:
                on_episode(eid, "done")
    finally:
        if world is not None:
            world.close()
    ids = [s.episode_id for s in specs]
    profile = _profile_of(dataset, ids) or options.profile
    table = build_table(
        dataset,
        ids,
        world=options.world,
        profile=profile,
        budget_name=options.budget_name,
        extra_seconds=extra,
    )
    write_table_files(dataset, table)
    return table


def _profile_of(dataset: Dataset, episode_ids: Sequence[str]) -> str | None:
    for eid in episode_ids:
        ep = dataset.episode(eid)
        if has_result(ep.results_dir):
            return read_result(ep.results_dir).profile
    return None


def _result_current(ep: EpisodeStore, options: EvalOptions, runs, config) -> bool:
    """An execution result exists for this budget and executor config, newer than every stage
    output it used."""
    if not has_result(ep.results_dir):
        return False
    r = read_result(ep.results_dir)
    if r.budget_name != options.budget_name:
        return False
    if json.loads(json.dumps(r.config)) != json.loads(json.dumps(asdict(config))):
        return False
    return not any(not run.cached for run in runs)
