"""Offline stages: the registry, and a runner that caches, resumes and records provenance.

A stage reads its inputs from disk (recordings or upstream stage outputs) and writes files into a
folder the runner gives it; the runner keys that folder by the stage's version, config and its
inputs' content hashes (:class:`splatr_data.cache.StageCache`), commits it atomically, registers
it in the manifest and points ``stages/current.json`` at it. Re-running with the same inputs
reuses every output; a killed run resumes from the last committed stage.

Stage implementations live in their own modules and are named here lazily ("module:attr"), so
this registry imports no torch or model code.
"""

from __future__ import annotations

import dataclasses
import importlib
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from splatr_data.cache import CHECKSUM_FILE, checksum_tree, tree_hash
from splatr_data.dataset import Dataset, EpisodeStore
from splatr_data.errors import ConfigError, NotFoundError
from splatr_data.io import atomic_write_json, read_json
from splatr_pipeline.overrides import apply_overrides

log = logging.getLogger(__name__)

RECORDING_PREFIX = "recording:"


def _load(target: str) -> Any:
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class StageSpec:
    """A registered offline stage.

    ``inputs`` name upstream stages or recordings (``"recording:walkthrough"``). ``config`` and
    ``run`` are "module:attr" paths: a frozen config dataclass and ``run(ctx: StageContext)``.
    """

    name: str
    version: str
    inputs: tuple[str, ...]
    config: str
    run: str
    description: str = ""
    #: profiles this stage belongs to (empty: every profile)
    profiles: tuple[str, ...] = ()

    def config_cls(self) -> type:
        return _load(self.config)

    def run_fn(self) -> Callable[[StageContext], None]:
        return _load(self.run)


#: Stages in run order. Helpers' modules provide the config classes and run functions.
STAGES: list[StageSpec] = [
    StageSpec(
        "pointcloud",
        "1",
        ("recording:walkthrough",),
        "splatr_pipeline.splat.stages:PointCloudConfig",
        "splatr_pipeline.splat.stages:run_pointcloud",
        "back-project walkthrough depth into a voxelised, coloured world point cloud",
    ),
    StageSpec(
        "splat",
        "1",
        ("recording:walkthrough", "pointcloud"),
        "splatr_pipeline.splat.stages:SplatConfig",
        "splatr_pipeline.splat.stages:run_splat",
        "train a 3D Gaussian splat of the goal state; export PLY",
    ),
    StageSpec(
        "render",
        "1",
        ("recording:unshuffle", "splat"),
        "splatr_pipeline.splat.stages:RenderConfig",
        "splatr_pipeline.splat.stages:run_render",
        "render goal RGB, depth and alpha at every unshuffle pose",
    ),
    # perception (splatr_pipeline/perception): profile "foundation" or "geometric"
    StageSpec(
        "features",
        "1",
        ("recording:unshuffle", "render"),
        "splatr_pipeline.perception.config:FeaturesConfig",
        "splatr_pipeline.perception.stages:run_features",
        "compare each unshuffle frame with its goal render (DINOv2 patches or depth/colour)",
    ),
    StageSpec(
        "detect",
        "2",
        ("recording:unshuffle", "render", "features", "pointcloud", "splat"),
        "splatr_pipeline.perception.config:DetectConfig",
        "splatr_pipeline.perception.stages:run_detect",
        "changed regions per frame with a side (current/goal) and a descriptor",
    ),
    StageSpec(
        "nodes",
        "1",
        ("recording:unshuffle", "recording:walkthrough", "render", "features", "detect"),
        "splatr_pipeline.perception.config:NodesConfig",
        "splatr_pipeline.perception.stages:run_nodes",
        "merge regions across frames into object nodes with world point clouds",
    ),
    StageSpec(
        "refine",
        "1",
        ("recording:unshuffle", "render", "nodes"),
        "splatr_pipeline.perception.config:RefineConfig",
        "splatr_pipeline.perception.stages:run_refine",
        "refine node masks on their best view (SAM or GrabCut); prune duplicates",
    ),
    StageSpec(
        "match",
        "1",
        ("refine",),
        "splatr_pipeline.perception.config:MatchConfig",
        "splatr_pipeline.perception.stages:run_match",
        "match current and goal nodes (Hungarian); moves and openness changes",
    ),
]


def stage_names() -> list[str]:
    return [s.name for s in STAGES]


def get_stage(name: str) -> StageSpec:
    for s in STAGES:
        if s.name == name:
            return s
    raise ConfigError(f"unknown stage {name!r}; stages: {', '.join(stage_names())}")


def resolve_order(requested: Iterable[str] | None) -> list[StageSpec]:
    """Requested stages plus every upstream stage they need, in registry order."""
    if requested is None:
        return list(STAGES)
    wanted: set[str] = set()

    def add(name: str) -> None:
        spec = get_stage(name)
        if name in wanted:
            return
        wanted.add(name)
        for inp in spec.inputs:
            if not inp.startswith(RECORDING_PREFIX):
                add(inp)

    for name in requested:
        add(name)
    return [s for s in STAGES if s.name in wanted]


def resolve_device(device: str) -> str:
    """ "auto" -> "cuda" when torch sees a GPU, else "cpu". Imports torch only for "auto"/"cuda"."""
    if device == "cpu":
        return "cpu"
    if device not in ("auto", "cuda"):
        raise ConfigError(f"unknown device {device!r}; expected auto, cpu or cuda")
    try:
        import torch
    except ImportError:
        if device == "cuda":
            from splatr_data.errors import DeviceError

            raise DeviceError("device cuda asked for, but torch is not installed") from None
        return "cpu"
    if torch.cuda.is_available():
        return "cuda"
    if device == "cuda":
        from splatr_data.errors import DeviceError

        raise DeviceError("device cuda asked for, but torch sees no CUDA GPU")
    return "cpu"


@dataclass
class StageContext:
    """What a stage's ``run`` function gets. Write outputs into ``out_dir`` only."""

    episode: EpisodeStore
    config: Any
    device: str
    out_dir: Path
    inputs: dict[str, Path]
    show_progress: bool = True

    def input_dir(self, name: str) -> Path:
        if name not in self.inputs:
            raise NotFoundError(f"stage input {name!r} not declared by this stage", self.out_dir)
        return self.inputs[name]

    def progress(self, total: int | None, desc: str):
        from tqdm.auto import tqdm

        return tqdm(
            total=total,
            desc=f"{self.episode.episode_id} {desc}",
            leave=False,
            disable=not self.show_progress,
            dynamic_ncols=True,
        )


@dataclass
class StageRun:
    episode_id: str
    stage: str
    key: str
    cached: bool
    seconds: float
    path: Path


@dataclass
class ProcessOptions:
    """How to run stages: which, on what device, with which per-stage config overrides."""

    stages: list[str] | None = None
    device: str = "auto"
    #: stage name -> config overrides (field -> value)
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: perception profile, preset names etc. handed to configs that declare a ``for_options``
    profile: str = "auto"
    preset: str = "auto"
    force: bool = False
    show_progress: bool = True


def build_config(spec: StageSpec, options: ProcessOptions, device: str) -> Any:
    """The stage's config: ``Config.for_options(profile, preset, device)`` if it has one, then overrides."""
    cls = spec.config_cls()
    if hasattr(cls, "for_options"):
        cfg = cls.for_options(profile=options.profile, preset=options.preset, device=device)
    else:
        cfg = cls()
    return apply_overrides(cfg, options.overrides.get(spec.name), f"stage {spec.name!r}")


def recording_hash(episode: EpisodeStore, stage: str) -> str:
    """Content hash of a recording (its checksums.json; computed and written if missing)."""
    rec_dir = episode.recording_dir(stage)
    if not episode.has_recording(stage):
        raise NotFoundError(f"no complete {stage} recording; run `splatr record` first", rec_dir)
    p = rec_dir / CHECKSUM_FILE
    if p.is_file():
        return tree_hash(read_json(p, "recording checksums"))
    files = checksum_tree(rec_dir)
    atomic_write_json(p, files)
    return tree_hash(files)


def current_stages(episode: EpisodeStore) -> dict[str, str]:
    p = episode.dir / "stages" / "current.json"
    return read_json(p, "current stage index") if p.is_file() else {}


def current_stage_dir(episode: EpisodeStore, stage: str) -> Path:
    """The output folder of ``stage`` from the episode's latest ``process`` run."""
    key = current_stages(episode).get(stage)
    if key is None or not episode.stage_cache.has(stage, key):
        raise NotFoundError(
            f"stage {stage!r} has no output for episode {episode.episode_id}; run `splatr process`",
            episode.dir / "stages",
        )
    return episode.stage_cache.path(stage, key)


def run_stages(
    dataset: Dataset, episode_id: str, options: ProcessOptions | None = None
) -> list[StageRun]:
    """Run (or reuse) the requested stages of one episode, in order."""
    options = options or ProcessOptions()
    unknown = sorted(set(options.overrides) - set(stage_names()))
    if unknown:
        raise ConfigError(
            f"--set: no stage named {', '.join(unknown)}; stages: {', '.join(stage_names())}"
        )
    device = resolve_device(options.device)
    episode = dataset.require_episode(episode_id)
    cache = episode.stage_cache
    hashes: dict[str, str] = {}
    dirs: dict[str, Path] = {}
    runs: list[StageRun] = []
    current = current_stages(episode)
    for spec in resolve_order(options.stages):
        cfg = build_config(spec, options, device)
        cfg_dict = dataclasses.asdict(cfg)
        inputs: dict[str, str] = {}
        for inp in spec.inputs:
            if inp.startswith(RECORDING_PREFIX):
                rstage = inp[len(RECORDING_PREFIX) :]
                inputs[inp] = recording_hash(episode, rstage)
                dirs[inp] = episode.recording_dir(rstage)
            else:
                inputs[inp] = hashes[inp]
        key = cache.key(spec.name, spec.version, cfg_dict, inputs)
        t0 = time.perf_counter()
        cached = cache.has(spec.name, key) and not options.force
        if not cached:
            log.info("%s: running stage %s (%s)", episode_id, spec.name, key)
            with cache.writer(
                spec.name,
                key,
                version=spec.version,
                config=cfg_dict,
                inputs=inputs,
                overwrite=options.force,
            ) as tmp:
                ctx = StageContext(
                    episode=episode,
                    config=cfg,
                    device=device,
                    out_dir=tmp,
                    inputs={k: dirs[k] for k in spec.inputs},
                    show_progress=options.show_progress,
                )
                spec.run_fn()(ctx)
            dataset.register_artifact(
                cache.path(spec.name, key), kind="stage", episode_id=episode_id, stage=spec.name
            )
        hashes[spec.name] = cache.content_hash(spec.name, key)
        dirs[spec.name] = cache.path(spec.name, key)
        current[spec.name] = key
        atomic_write_json(episode.dir / "stages" / "current.json", current)
        runs.append(
            StageRun(episode_id, spec.name, key, cached, time.perf_counter() - t0, dirs[spec.name])
        )
    return runs
