"""Record one episode: for each stage, reset the world, let the explorer walk, stream every frame
into the dataset (RGB-D, pose, action, success; ground-truth object states on their own channel;
instance segmentation if the world renders it), and save the final exploration map beside the
recording as ``explore_map.npz``.

Ground truth is written for metrics only: ``ground_truth/goal.json`` (walkthrough reset) and
``ground_truth/start.json`` (unshuffle reset). The explorer never sees it.

Memory stays bounded: the writer flushes every ``flush_every`` frames.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

from recorders.agent import MAP_FILENAME, Explorer, ExplorerConfig
from recorders.protocol import World
from splatr_data.types import STAGES, Action, EpisodeSpec, StepResult

log = logging.getLogger(__name__)

#: ground-truth file written at each stage's reset
GT_WHICH = {"walkthrough": "goal", "unshuffle": "start"}

#: ``progress(stage, steps_done, steps_budget)`` after every frame
ProgressFn = Callable[[str, int, int], None]


@dataclass
class StageRecord:
    """What recording one stage took. Seconds of wall time; ``sim_s`` = reset, step, observe,
    ground truth and segmentation; ``io_s`` = writing; ``agent_s`` = mapping and planning."""

    stage: str
    frames: int = 0
    steps: int = 0
    budget: int = 0
    finished: bool = False
    failed_actions: int = 0
    free_area_m2: float = 0.0
    seen_area_m2: float = 0.0
    sim_s: float = 0.0
    io_s: float = 0.0
    agent_s: float = 0.0
    wall_s: float = 0.0
    skipped: bool = False


@dataclass
class RecordResult:
    episode_id: str
    stages: dict[str, StageRecord] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def skipped(self) -> bool:
        return all(s.skipped for s in self.stages.values())

    @property
    def frames(self) -> int:
        return sum(s.frames for s in self.stages.values() if not s.skipped)

    def totals(self) -> dict[str, float]:
        done = [s for s in self.stages.values() if not s.skipped]
        return {k: sum(getattr(s, k) for s in done) for k in ("sim_s", "io_s", "agent_s", "wall_s")}

    def to_dict(self) -> dict:
        return {
            "episode_id": self.episode_id,
            "wall_s": self.wall_s,
            "stages": {k: asdict(v) for k, v in self.stages.items()},
        }


def stage_complete(episode, stage: str) -> bool:
    """A stage is complete when its recording was closed and its map was saved."""
    return episode.has_recording(stage) and (episode.recording_dir(stage) / MAP_FILENAME).is_file()


def episode_complete(dataset, episode_id: str) -> bool:
    ep = dataset.episode(episode_id)
    return (ep.dir / "spec.json").is_file() and all(stage_complete(ep, s) for s in STAGES)


def record_stage(
    world: World,
    spec: EpisodeSpec,
    episode,
    stage: str,
    *,
    explorer_config: ExplorerConfig | None = None,
    progress: ProgressFn | None = None,
    flush_every: int = 16,
) -> StageRecord:
    """Reset to ``stage``, explore within the stage's step budget and write the recording."""
    from splatr_data.recording import RecordingWriter

    budget = int(getattr(spec.budget, stage))
    rec = StageRecord(stage=stage, budget=budget)
    t_start = time.perf_counter()
    with_seg = bool(world.settings.with_segmentation)

    t = time.perf_counter()
    obs = world.reset(spec, stage)
    objects = world.object_states()
    seg = world.segmentation() if with_seg else None
    seg_names = world.segmentation_names() if with_seg else None
    rec.sim_s += time.perf_counter() - t

    t = time.perf_counter()
    episode.write_ground_truth(GT_WHICH[stage], objects)
    out = episode.recording_dir(stage)
    writer = RecordingWriter(
        out,
        obs.intrinsics,
        stage,
        with_seg=with_seg,
        flush_every=flush_every,
        overwrite=True,  # callers decide whether an existing stage may be replaced
        expected_frames=budget + 1,
        extra_meta={"episode_id": spec.episode_id, "world": world.name, "budget": budget},
    )
    rec.io_s += time.perf_counter() - t

    explorer = Explorer(world.settings, explorer_config)
    action: Action | None = None
    result: StepResult | None = None
    try:
        step = 0
        while True:
            t = time.perf_counter()
            writer.append(
                obs,
                step=step,
                action=action,
                result=result,
                objects=objects,
                held_object=world.held_object,
                seg=seg,
                seg_names=seg_names if step == 0 else None,
            )
            rec.io_s += time.perf_counter() - t
            rec.frames += 1
            if progress is not None:
                progress(stage, step, budget)
            if step >= budget:
                break
            t = time.perf_counter()
            action = explorer.act(obs, action, result)
            rec.agent_s += time.perf_counter() - t
            if action is None:
                break
            t = time.perf_counter()
            result = world.step(action)
            obs = world.observe()
            objects = world.object_states()
            seg = world.segmentation() if with_seg else None
            rec.sim_s += time.perf_counter() - t
            step += 1
            rec.failed_actions += int(not result.success)
        t = time.perf_counter()
        writer.close()
        rec.io_s += time.perf_counter() - t
    except BaseException:
        writer.close()
        raise
    if explorer.map is not None and step >= budget:
        t = time.perf_counter()
        explorer.map.integrate(obs)  # the last frame, seen after the budget ran out
        rec.agent_s += time.perf_counter() - t
    rec.steps = step
    rec.finished = explorer.finished
    t = time.perf_counter()
    if explorer.map is not None:
        explorer.map.save(out / MAP_FILENAME)
        rec.free_area_m2 = explorer.map.free_area_m2()
        rec.seen_area_m2 = explorer.map.seen_area_m2()
    episode.register_recording(stage)
    rec.io_s += time.perf_counter() - t
    rec.wall_s = time.perf_counter() - t_start
    log.info(
        "%s/%s: %d frames (%s), %.1f s",
        spec.episode_id,
        stage,
        rec.frames,
        "covered" if rec.finished else "budget",
        rec.wall_s,
    )
    return rec


def record_episode(
    world: World,
    spec: EpisodeSpec,
    dataset,
    *,
    overwrite: bool = False,
    progress: ProgressFn | None = None,
    explorer_config: ExplorerConfig | None = None,
    stages: tuple[str, ...] = STAGES,
) -> RecordResult:
    """Record both stages of ``spec`` into ``dataset`` (a :class:`splatr_data.dataset.Dataset`).

    Without ``overwrite``, stages already complete are skipped (resume); an interrupted stage is
    recorded again from its reset.
    """
    t0 = time.perf_counter()
    ep = dataset.episode(spec.episode_id)
    ep.write_spec(spec, overwrite=overwrite)
    res = RecordResult(spec.episode_id)
    for stage in stages:
        if not overwrite and stage_complete(ep, stage):
            res.stages[stage] = StageRecord(stage=stage, skipped=True)
            continue
        res.stages[stage] = record_stage(
            world, spec, ep, stage, explorer_config=explorer_config, progress=progress
        )
    res.wall_s = time.perf_counter() - t0
    return res
