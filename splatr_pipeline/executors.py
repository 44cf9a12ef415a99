"""Executors: where (episode, stage) work runs. ``local`` runs in this process, in order;
``ray`` fans out one Ray task per (episode, stage) — stages of one episode chained by their
dependencies, episodes in parallel, GPU stages asking Ray for a GPU.

Every task reads and writes the dataset on disk (a shared filesystem across a cluster), so the
executor only decides placement; the stage cache keeps re-runs and retries idempotent.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from splatr_data.dataset import Dataset
from splatr_data.errors import ConfigError
from splatr_pipeline.stages import ProcessOptions, StageRun, resolve_order, run_stages

log = logging.getLogger(__name__)

#: stages that use a GPU when one is there (Ray reserves one for them)
GPU_STAGES = frozenset({"splat", "render", "features", "refine"})


@dataclass
class LocalExecutor:
    """Runs episodes one after another in this process."""

    def process(
        self,
        root: Path,
        episode_ids: list[str],
        options: ProcessOptions,
        on_done: Callable[[StageRun], None] | None = None,
    ) -> list[StageRun]:
        ds = Dataset.open(root)
        runs: list[StageRun] = []
        for eid in episode_ids:
            for run in run_stages(ds, eid, options):
                runs.append(run)
                if on_done:
                    on_done(run)
        return runs


def _ray_stage_task(root: str, episode_id: str, options: ProcessOptions, *_upstream) -> StageRun:
    ds = Dataset.open(root)
    return run_stages(ds, episode_id, options)[-1]


@dataclass
class RayExecutor:
    """One Ray task per (episode, stage). ``address`` None starts (or joins) a local Ray."""

    address: str | None = None
    num_cpus: int | None = None

    def process(
        self,
        root: Path,
        episode_ids: list[str],
        options: ProcessOptions,
        on_done: Callable[[StageRun], None] | None = None,
    ) -> list[StageRun]:
        try:
            import ray
        except ImportError:
            raise ConfigError("executor ray needs Ray: pip install 'splatr[scale]'") from None
        if not ray.is_initialized():
            ray.init(
                address=self.address,
                num_cpus=self.num_cpus,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        has_gpu = ray.cluster_resources().get("GPU", 0) > 0 and options.device != "cpu"
        quiet = replace(options, show_progress=False)
        refs = []
        for eid in episode_ids:
            upstream: dict[str, object] = {}
            for spec in resolve_order(options.stages):
                gpu = 1 if (has_gpu and spec.name in GPU_STAGES) else 0
                task = ray.remote(num_cpus=1, num_gpus=gpu, max_retries=1)(_ray_stage_task)
                deps = [upstream[i] for i in spec.inputs if i in upstream]
                ref = task.remote(str(root), eid, replace(quiet, stages=[spec.name]), *deps)
                upstream[spec.name] = ref
                refs.append(ref)
        runs: list[StageRun] = []
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            run = ray.get(done[0])
            runs.append(run)
            if on_done:
                on_done(run)
        return runs


EXECUTORS: dict[str, type] = {"local": LocalExecutor, "ray": RayExecutor}


def get_executor(name: str, **kwargs) -> LocalExecutor | RayExecutor:
    if name not in EXECUTORS:
        raise ConfigError(f"unknown executor {name!r}; expected one of {', '.join(EXECUTORS)}")
    return EXECUTORS[name](**kwargs)
