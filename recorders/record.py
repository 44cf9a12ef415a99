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
from typing import Any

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
    ground truth and segmentation; ``io_s`` = time the loop spent writing or waiting for the
    writer; ``io_busy_s`` = the writer's own time (in a worker thread with background IO);
    ``agent_s`` = mapping and planning."""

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
    io_busy_s: float = 0.0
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
        keys = ("sim_s", "io_s", "io_busy_s", "agent_s", "wall_s")
        return {k: sum(getattr(s, k) for s in done) for k in keys}

    def to_dict(self) -> dict:
        return {
            "episode_id": self.episode_id,
            "wall_s": self.wall_s,
            "stages": {k: asdict(v) for k, v in self.stages.items()},
        }


def stage_complete(episode, stage: str) -> bool:
    """A stage is complete when its recording was closed and its map was saved."""
    return episode.has_recording(stage) and (episode.recording_dir(stage) / MAP_FILENAME).is_file()


def episode_complete(dataset, episode: EpisodeSpec | str) -> bool:
    """Both stages complete; given a spec, the stored spec must also equal it (same budget,
    camera, seed), else the episode counts as not recorded (and recording it again says why)."""
    eid = episode.episode_id if isinstance(episode, EpisodeSpec) else episode
    ep = dataset.episode(eid)
    if not (ep.dir / "spec.json").is_file():
        return False
    if isinstance(episode, EpisodeSpec) and ep.spec != episode:
        return False
    return all(stage_complete(ep, s) for s in STAGES)


class _BackgroundAppender:
    """Feeds a RecordingWriter from a worker thread through a bounded queue, so that opening,
    encoding, writing and closing the recording overlap the simulator.

    The worker opens the writer (``open_writer()``), appends frames as they arrive (at most
    ``max_pending`` wait in memory), and after :meth:`finish` closes the writer and runs the
    stage's finalisation (map file, checksums, manifest) while the caller goes on, e.g. with the
    next stage. The worker's first error is raised in the caller at the next :meth:`append` or at
    :meth:`wait`. ``busy_s`` is the worker's time. The frames' arrays must not be changed after
    they are handed over (worlds return fresh arrays per observation).
    """

    def __init__(self, open_writer: Callable[[], Any], max_pending: int = 32):
        import queue
        import threading

        self.busy_s = 0.0
        self._open_writer = open_writer
        self._q: queue.Queue = queue.Queue(maxsize=max_pending)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="recording-writer", daemon=True)
        self._thread.start()

    def _timed(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        except BaseException as exc:  # handed to the caller
            if self._error is None:
                self._error = exc
            return None
        finally:
            self.busy_s += time.perf_counter() - t

    def _run(self) -> None:
        writer = self._timed(self._open_writer)
        while True:
            item = self._q.get()
            if item is None or callable(item):
                if writer is not None:
                    self._timed(writer.close)
                if callable(item) and self._error is None:
                    self._timed(item)
                return
            if self._error is None:
                self._timed(writer.append, item[0], **item[1])

    def append(self, obs, **kwargs) -> None:
        if self._error is not None:
            raise self._error
        self._q.put((obs, kwargs))

    def finish(self, then: Callable[[], None] | None = None) -> None:
        """Close the recording in the worker, then run ``then`` there; returns at once."""
        self._q.put(then)

    def wait(self) -> float:
        """Block until the worker is done; returns the seconds waited. Raises its error."""
        t = time.perf_counter()
        self._thread.join()
        if self._error is not None:
            raise self._error
        return time.perf_counter() - t

    def close(self) -> None:
        self.finish()
        self.wait()


class PendingStages:
    """Stages whose recordings are still being closed and registered in the background.

    Pass one to :func:`record_episode` to let an episode's last stage finish while the next
    episode records; :meth:`wait` (also on leaving a ``with`` block) blocks until all are
    registered and adds the seconds waited to each stage's ``io_s``.
    """

    def __init__(self) -> None:
        self._items: list[tuple[_BackgroundAppender, StageRecord]] = []

    def add(self, sink: _BackgroundAppender, rec: StageRecord) -> None:
        self._items.append((sink, rec))

    def wait(self) -> None:
        items, self._items = self._items, []
        error: BaseException | None = None
        for sink, rec in items:
            try:
                rec.io_s += sink.wait()
            except BaseException as exc:
                error = error or exc
            rec.io_busy_s = sink.busy_s
        if error is not None:
            raise error

    def __enter__(self) -> PendingStages:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.wait()
            return
        try:
            self.wait()
        except BaseException:  # the error that left the block is the one to report
            log.debug("finishing a stage after an error failed too", exc_info=True)


def record_stage(
    world: World,
    spec: EpisodeSpec,
    episode,
    stage: str,
    *,
    explorer_config: ExplorerConfig | None = None,
    progress: ProgressFn | None = None,
    flush_every: int = 16,
    background_io: bool = True,
    pending: PendingStages | None = None,
) -> StageRecord:
    """Reset to ``stage``, explore within the stage's step budget and write the recording.

    With ``background_io`` frames are written by a worker thread (bounded queue); ``io_s`` is
    then the time the loop waited for IO and ``io_busy_s`` the worker's own time. Given
    ``pending``, the stage's recording is closed, checksummed and registered in the background
    and the stage is complete only after ``pending.wait()``; otherwise before this returns.
    """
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
    intrinsics = obs.intrinsics

    def open_writer() -> RecordingWriter:
        return RecordingWriter(
            out,
            intrinsics,
            stage,
            with_seg=with_seg,
            flush_every=flush_every,
            overwrite=True,  # callers decide whether an existing stage may be replaced
            expected_frames=budget + 1,
            extra_meta={"episode_id": spec.episode_id, "world": world.name, "budget": budget},
        )

    sink = _BackgroundAppender(open_writer) if background_io else open_writer()
    rec.io_s += time.perf_counter() - t

    explorer = Explorer(world.settings, explorer_config or ExplorerConfig.for_budget(budget))
    action: Action | None = None
    result: StepResult | None = None
    try:
        step = 0
        while True:
            t = time.perf_counter()
            sink.append(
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
    except BaseException:
        try:
            sink.close()
        except BaseException:  # the first error is the one to report
            log.debug("closing the recording after an error failed too", exc_info=True)
        raise
    if explorer.map is not None and step >= budget:
        t = time.perf_counter()
        explorer.map.integrate(obs)  # the last frame, seen after the budget ran out
        rec.agent_s += time.perf_counter() - t
    rec.steps = step
    rec.finished = explorer.finished
    if explorer.map is not None:
        rec.free_area_m2 = explorer.map.free_area_m2()
        rec.seen_area_m2 = explorer.map.seen_area_m2()
    emap = explorer.map

    def finalize() -> None:
        if emap is not None:
            emap.save(out / MAP_FILENAME)
        episode.register_recording(stage)

    t = time.perf_counter()
    if background_io:
        sink.finish(finalize)
        if pending is None:
            rec.io_s += sink.wait()
            rec.io_busy_s = sink.busy_s
        else:
            pending.add(sink, rec)
    else:
        sink.close()
        finalize()
        rec.io_s += time.perf_counter() - t
        rec.io_busy_s = rec.io_s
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
    background_io: bool = True,
    pending: PendingStages | None = None,
) -> RecordResult:
    """Record both stages of ``spec`` into ``dataset`` (a :class:`splatr_data.dataset.Dataset`).

    Without ``overwrite``, stages already complete are skipped (resume); an interrupted stage is
    recorded again from its reset. Each stage's recording is closed and registered in the
    background while the next stage records. Without ``pending`` the episode is complete when
    this returns; with it, after ``pending.wait()`` (so the next episode can start meanwhile).
    """
    t0 = time.perf_counter()
    ep = dataset.episode(spec.episode_id)
    ep.write_spec(spec, overwrite=overwrite)
    res = RecordResult(spec.episode_id)
    own = PendingStages() if pending is None else pending
    try:
        for stage in stages:
            if not overwrite and stage_complete(ep, stage):
                res.stages[stage] = StageRecord(stage=stage, skipped=True)
                continue
            res.stages[stage] = record_stage(
                world,
                spec,
                ep,
                stage,
                explorer_config=explorer_config,
                progress=progress,
                background_io=background_io,
                pending=own,
            )
    except BaseException:
        if pending is None:
            try:
                own.wait()
            except BaseException:  # the first error is the one to report
                log.debug("finishing a stage after an error failed too", exc_info=True)
        raise
    if pending is None:
        own.wait()
    res.wall_s = time.perf_counter() - t0
    return res
