"""``splatr process DATASET``: run the cached offline stages over a dataset's episodes."""

from __future__ import annotations

from pathlib import Path

import click

from splatr_pipeline.cli.options import parse_set


@click.command()
@click.argument("dataset_path", metavar="DATASET", type=click.Path(path_type=Path))
@click.option(
    "--stages",
    default=None,
    help="Comma-separated stages (default: all). Upstream stages are added.",
)
@click.option(
    "--episodes", default=None, help="Comma-separated episode ids (default: all in the dataset)."
)
@click.option(
    "--device", default="auto", show_default=True, type=click.Choice(["auto", "cpu", "cuda"])
)
@click.option(
    "--profile",
    default="auto",
    show_default=True,
    help="Perception profile: auto, foundation, geometric.",
)
@click.option("--preset", default="auto", show_default=True, help="Splat preset: auto, demo, full.")
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="STAGE.FIELD=VALUE",
    help="Override a stage setting.",
)
@click.option("--force", is_flag=True, help="Recompute even where a cached output exists.")
@click.option(
    "--executor",
    default="local",
    show_default=True,
    type=click.Choice(["local", "ray"]),
    help="local: in this process; ray: one Ray task per (episode, stage).",
)
@click.option("--ray-address", default=None, help="Ray cluster address (default: a local Ray).")
def process(
    dataset_path: Path,
    stages: str | None,
    episodes: str | None,
    device: str,
    profile: str,
    preset: str,
    settings: tuple[str, ...],
    force: bool,
    executor: str,
    ray_address: str | None,
) -> None:
    """Run point cloud -> splat -> goal renders -> perception -> matches on DATASET (cached)."""
    from rich.console import Console
    from tqdm.auto import tqdm

    from splatr_data.dataset import Dataset
    from splatr_pipeline.executors import get_executor
    from splatr_pipeline.stages import ProcessOptions, get_stage, resolve_order

    ds = Dataset.open(dataset_path)
    stage_list = [s.strip() for s in stages.split(",") if s.strip()] if stages else None
    for s in stage_list or []:
        get_stage(s)  # unknown names fail before any work
    ids = [e.strip() for e in episodes.split(",")] if episodes else ds.episode_ids()
    for eid in ids:
        ds.require_episode(eid)
    options = ProcessOptions(
        stages=stage_list,
        device=device,
        overrides=parse_set(settings),
        profile=profile,
        preset=preset,
        force=force,
    )
    ds.add_provenance(
        "splatr process",
        {
            "options": {
                "stages": stage_list,
                "device": device,
                "profile": profile,
                "preset": preset,
                "overrides": options.overrides,
                "episodes": ids,
            }
        },
    )
    console = Console(stderr=True)
    runner = get_executor(executor, **({"address": ray_address} if executor == "ray" else {}))
    bar = tqdm(
        total=len(ids) * len(resolve_order(stage_list)),
        desc="stages",
        unit="stage",
        dynamic_ncols=True,
    )

    def done(run) -> None:
        bar.update(1)
        state = "cached" if run.cached else f"{run.seconds:.1f} s"
        console.print(f"{run.episode_id} {run.stage:<10} {run.key} {state}")

    runner.process(ds.root, ids, options, on_done=done)
    bar.close()
