"""Execute one episode: reset the unshuffle stage, replay the accepted matches, score, write.

Online and world-specific only through :class:`recorders.protocol.World`. Step accounting: the
recorded unshuffle exploration's steps plus the execution's steps count against the unshuffle
budget; execution stops when the budget is spent. Scoring uses ground truth (goal = walkthrough,
start = unshuffle start, end = ``world.object_states()`` after execution) and nothing else does.

Outputs in ``episodes/<id>/``: ``results/result.json`` + ``results/result.parquet`` (see
:mod:`splatr_pipeline.execute.results`), ``results/actions.json`` (the action timeline) and the
action log as a recording ``execute/`` (MCAP events + Zarr frames, like the stage recordings).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from recorders.protocol import World
from splatr_data.dataset import Dataset, EpisodeStore
from splatr_data.errors import NotFoundError, WorldError
from splatr_data.io import atomic_write_json
from splatr_data.types import Action, EpisodeSpec, ObjectState, Observation, StepBudget, StepResult
from splatr_pipeline.execute.agent import MatchOutcome, Rearranger, StepRecord
from splatr_pipeline.execute.config import ExecuteConfig
from splatr_pipeline.execute.results import EpisodeResult, write_result

log = logging.getLogger(__name__)

EXECUTE_STAGE = "execute"
MAP_FILE = "explore_map.npz"
ACTIONS_FILE = "actions.json"
MATCH_STAGE = "match"
MATCHES_FILE = "matches.parquet"


def load_matches(path: Path) -> list[dict[str, Any]]:
    """Rows of a ``matches.parquet`` as dicts, best (highest similarity) first."""
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise NotFoundError("matches table not found; run `splatr process` first", path)
    rows = pq.read_table(path).to_pylist()
    return sorted(rows, key=lambda r: -float(r.get("similarity", 0.0)))


def episode_matches(ep: EpisodeStore) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The match stage output of the episode's latest ``process`` run: (rows, stage record)."""
    from splatr_pipeline.stages import current_stage_dir

    path = current_stage_dir(ep, MATCH_STAGE)
    return load_matches(path / MATCHES_FILE), ep.stage_cache.record(MATCH_STAGE, path.name)


def order_matches(matches: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Moves first (most similar first), then openness pairs, then probes (highest priority
    first): a probe of a node whose move was carried out is skipped."""

    def key(m: dict[str, Any]) -> tuple[int, float, float]:
        kind = str(m.get("kind", "move"))
        pri = m.get("priority")
        return (
            {"move": 0, "open": 1}.get(kind, 2),
            -float(pri) if pri is not None and kind == "probe" else 0.0,
            -float(m.get("similarity", 0.0) or 0.0),
        )

    return sorted(matches, key=key)


def exploration_steps(ep: EpisodeStore) -> int:
    """Steps the recorded unshuffle exploration used (its last frame's step number)."""
    reader = ep.open_recording("unshuffle")
    steps = reader.steps()
    return int(steps.max()) if len(steps) else 0


def execute_matches(
    world: World,
    spec: EpisodeSpec,
    matches: list[dict[str, Any]],
    *,
    budget_steps: int,
    map_path: Path | None = None,
    config: ExecuteConfig | None = None,
    on_step: Callable[[Observation, Action, StepResult, int, int | None, str], None] | None = None,
    reset: bool = True,
) -> tuple[list[MatchOutcome], list[StepRecord], bool]:
    """Reset the unshuffle stage and replay ``matches`` within ``budget_steps`` steps.

    Returns (per-match outcomes, executed steps, whether the budget stopped it).
    """
    from recorders.agent.navigation import Navigator

    config = config or ExecuteConfig()
    if reset:
        world.reset(spec, "unshuffle")
    if map_path is not None and Path(map_path).is_file():
        nav = Navigator.from_map_file(world, Path(map_path), max_total_steps=budget_steps)
    else:
        log.info("no exploration map; the agent maps as it goes")
        nav = Navigator(world, max_total_steps=budget_steps)
    agent = Rearranger(nav, config, on_step=on_step)
    outcomes: list[MatchOutcome] = []
    done: dict[int, str] = {}
    stopped = False
    n_probes = 0
    for m in order_matches(matches):
        kind = str(m.get("kind", "move"))
        if kind != "probe" and float(m.get("similarity", 1.0)) < config.min_similarity:
            continue
        if kind == "probe":
            pair = m.get("pair_match_id")
            pair = -1 if pair is None else int(pair)
            if not config.probes or done.get(pair) == "placed" or n_probes >= config.max_probes:
                outcomes.append(
                    MatchOutcome(
                        int(m["match_id"]),
                        kind,
                        "skipped",
                        message=f"match {pair} was placed" if done.get(pair) == "placed" else "",
                    )
                )
                continue
            n_probes += 1
        if stopped:
            outcomes.append(MatchOutcome(int(m["match_id"]), str(m.get("kind", "move")), "budget"))
            continue
        out = agent.run_match(m)
        outcomes.append(out)
        done[out.match_id] = out.status
        log.info("match %s (%s): %s in %d steps", out.match_id, out.kind, out.status, out.steps)
        if out.status == "budget" or (nav.steps_left is not None and nav.steps_left <= 0):
            stopped = True
    return outcomes, agent.records, stopped


def check_start_state(recorded: list[ObjectState], now: list[ObjectState], episode_id: str) -> None:
    """The world must reproduce the recorded unshuffle start (same world version and episode
    generator); otherwise scoring against the recorded ground truth would be meaningless."""
    from splatr_pipeline.metrics import energies

    differ = [n for n, e in energies(recorded, now).items() if e > 0]
    if differ:
        raise WorldError(
            f"{episode_id}: the world's unshuffle start differs from the recorded one for "
            f"{', '.join(differ[:5])}{' …' if len(differ) > 5 else ''}; the episode was "
            "recorded with another world or generator version: record it again"
        )


def score(
    goal: list[ObjectState], start: list[ObjectState], end: list[ObjectState], episode_id: str
):
    """RoomR metrics of an episode (ground truth; scoring only)."""
    from splatr_pipeline.metrics import episode_metrics

    return episode_metrics(goal, start, end, episode_id=episode_id)


def object_rows(metrics, goal: list[ObjectState], end: list[ObjectState]) -> list[dict[str, Any]]:
    """Per object: start/end energy and whether it was (newly) misplaced."""
    end_by = {o.name: o for o in end}
    rows = []
    for g in goal:
        s = float(metrics.object_energies_start.get(g.name, 0.0))
        e = float(metrics.object_energies_end.get(g.name, 0.0))
        cur = end_by.get(g.name)
        rows.append(
            {
                "name": g.name,
                "category": g.category,
                "openable": bool(g.openable),
                "pickupable": bool(g.pickupable),
                "start_energy": s,
                "end_energy": e,
                "start_misplaced": s > 0,
                "end_misplaced": e > 0,
                "newly_misplaced": e > 0 and s == 0,
                "end_position": None if cur is None else [float(v) for v in cur.position],
            }
        )
    return rows


def execute_episode(
    dataset: Dataset,
    episode_id: str,
    world: World,
    *,
    budget: StepBudget | None = None,
    budget_name: str = "spec",
    profile: str | None = None,
    config: ExecuteConfig | None = None,
    matches: list[dict[str, Any]] | None = None,
    top_views: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> EpisodeResult:
    """Execute and score one episode of ``dataset``; writes its results (see module doc).

    ``matches`` overrides the episode's match stage output (tests plant match lists);
    ``budget`` overrides the episode spec's step budget; ``top_views`` also saves top-view
    images (before, after, goal) when the world can render them (``render_top_view``).
    ``progress(steps_done, steps_budget)`` is called after every step.
    """
    from splatr_data.recording import RecordingWriter

    config = config or ExecuteConfig()
    t0 = time.perf_counter()
    ep = dataset.require_episode(episode_id)
    spec = ep.spec
    budget = budget or spec.budget
    if matches is None:
        matches, record = episode_matches(ep)
        profile = profile or str(record.get("config", {}).get("profile", "unknown"))
    profile = profile or "planted"
    explored = exploration_steps(ep)
    left = max(int(budget.unshuffle) - explored, 0)
    goal = ep.read_ground_truth("goal")
    start = ep.read_ground_truth("start")

    obs0 = world.reset(spec, "unshuffle")
    check_start_state(start, world.object_states(), episode_id)
    results_dir = ep.results_dir
    results_dir.mkdir(parents=True, exist_ok=True)
    images: dict[str, np.ndarray] = {}
    render_top = getattr(world, "render_top_view", None) if top_views else None
    if render_top is not None:
        images["top_before"] = render_top()

    rec_dir = ep.recording_dir(EXECUTE_STAGE)
    with RecordingWriter(
        rec_dir,
        obs0.intrinsics,
        EXECUTE_STAGE,
        overwrite=True,
        expected_frames=min(left, 2048) + 1,
        extra_meta={"exploration_steps": explored, "budget_steps": int(budget.unshuffle)},
    ) as writer:
        writer.append(obs0, step=explored, objects=world.object_states(), held_object=None)

        def on_step(obs, action, result, step, match_id, phase):
            if step % max(config.record_every, 1) == 0:
                writer.append(
                    obs,
                    step=explored + step,
                    action=action,
                    result=result,
                    held_object=world.held_object,
                )
            if progress is not None:
                progress(step, left)

        outcomes, records, stopped = execute_matches(
            world,
            spec,
            matches,
            budget_steps=left,
            map_path=ep.recording_dir("unshuffle") / MAP_FILE,
            config=config,
            on_step=on_step,
            reset=False,
        )
        end = world.object_states()
        writer.append(
            world.observe(),
            step=explored + len(records),
            objects=end,
            held_object=world.held_object,
        )
    ep.register_recording(EXECUTE_STAGE)

    if render_top is not None:
        images["top_after"] = render_top()
        world.reset(spec, "walkthrough")
        images["top_goal"] = render_top()
        _save_images(results_dir, images)

    m = score(goal, start, end, episode_id)
    result = EpisodeResult(
        episode_id=episode_id,
        world=spec.world,
        profile=profile,
        budget_name=budget_name,
        budget_steps=int(budget.unshuffle),
        exploration_steps=explored,
        execution_steps=len(records),
        stopped_by_budget=bool(stopped),
        n_matches=len(matches),
        n_placed=sum(o.status == "placed" for o in outcomes),
        n_opened=sum(o.status == "opened" for o in outcomes),
        fixed_strict=m.prop_fixed_strict,
        fixed=m.prop_fixed,
        success=m.success,
        misplaced=m.prop_misplaced,
        energy_remaining=m.energy_prop,
        start_misplaced=m.num_initially_misplaced,
        end_misplaced=m.num_misplaced,
        newly_misplaced=m.num_newly_misplaced,
        start_energy=m.start_energy,
        end_energy=m.end_energy,
        seconds=round(time.perf_counter() - t0, 3),
        objects=object_rows(m, goal, end),
        outcomes=[asdict(o) for o in outcomes],
        config=asdict(config),
        metrics=m.to_dict(),
    )
    atomic_write_json(
        results_dir / ACTIONS_FILE,
        [
            {
                "step": explored + r.step,
                "match_id": r.match_id,
                "phase": r.phase,
                "action": r.action.to_dict(),
                "success": r.success,
                "message": r.message,
            }
            for r in records
        ],
    )
    write_result(results_dir, result)
    dataset.register_artifact(results_dir, kind="results", episode_id=episode_id)
    return result


def _save_images(results_dir: Path, images: dict[str, np.ndarray]) -> None:
    from PIL import Image

    for name, img in images.items():
        Image.fromarray(np.asarray(img, dtype=np.uint8)).save(results_dir / f"{name}.png")
