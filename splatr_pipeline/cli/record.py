"""``splatr record``: explore the walkthrough and unshuffle stage of episodes, write recordings."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from splatr_pipeline.cli.options import ai2thor_build_option


@click.command()
@click.option("--world", "world_name", default="mujoco", show_default=True, help="World backend.")
@click.option(
    "--episodes",
    required=True,
    help="Comma-separated episode ids, recipe JSON files or world selectors "
    "(e.g. livingroom__dev__0,livingroom__dev__1 or datasets/dev.json).",
)
@click.option(
    "--out", "out", required=True, type=click.Path(path_type=Path), help="Dataset folder."
)
@click.option(
    "--budget",
    type=click.Choice(["official", "splatr"]),
    default="official",
    show_default=True,
    help="Step budgets: official 250/500, splatr 1000/1500 (walkthrough/unshuffle).",
)
@click.option("--overwrite", is_flag=True, help="Record again episodes that are already complete.")
@click.option(
    "--segmentation/--no-segmentation",
    default=False,
    show_default=True,
    help="Also record the simulator's instance segmentation (ground truth, scoring only).",
)
@click.option("--json", "as_json", is_flag=True, help="Print per-episode timings as JSON lines.")
@ai2thor_build_option
def record(
    world_name: str,
    episodes: str,
    out: Path,
    budget: str,
    overwrite: bool,
    segmentation: bool,
    as_json: bool,
) -> None:
    """Record walkthrough and unshuffle exploration of episodes into the dataset OUT.

    Episodes already recorded completely are skipped (resume); pass --overwrite to redo them.
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    from recorders.episodes import resolve_episodes
    from recorders.protocol import WorldSettings
    from recorders.record import PendingStages, episode_complete, record_episode
    from recorders.registry import get_world
    from splatr_data.dataset import Dataset
    from splatr_data.errors import OverwriteError
    from splatr_data.types import StepBudget

    entry = get_world(world_name)
    specs = resolve_episodes(world_name, episodes, StepBudget.named(budget))
    ds = Dataset.open_or_create(out)
    todo = [s for s in specs if overwrite or not episode_complete(ds, s)]
    skipped = len(specs) - len(todo)
    if skipped:
        click.echo(f"{skipped} of {len(specs)} episodes already recorded; skipping them", err=True)
    if not todo:
        return
    if not overwrite:
        for s in todo:
            ep = ds.episode(s.episode_id)
            if (ep.dir / "spec.json").is_file() and ep.spec != s:
                raise OverwriteError(
                    f"episode {s.episode_id} was recorded with other settings (budget, camera or "
                    "seed); pass --overwrite to record it again",
                    ep.dir / "spec.json",
                )
    ds.add_provenance(
        "splatr record " + " ".join(sys.argv[2:] if len(sys.argv) > 2 else []),
        {"world": world_name, "budget": budget, "segmentation": segmentation},
    )

    world = None
    settings = None
    frames = 0
    total_steps = sum(s.budget.walkthrough + s.budget.unshuffle for s in todo)
    results = []
    try:
        with (
            PendingStages() as pending,
            Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(),
                transient=False,
                disable=as_json,
            ) as bar,
        ):
            task = bar.add_task("record", total=total_steps, rate="")
            done_steps = 0
            for spec in todo:
                want = WorldSettings(
                    width=spec.width,
                    height=spec.height,
                    vfov_deg=spec.vfov_deg,
                    with_segmentation=segmentation,
                )
                if world is None or want != settings:
                    if world is not None:
                        world.close()
                    settings = want
                    world = entry.world_cls()(settings)

                def progress(
                    stage: str, step: int, stage_budget: int, _spec=spec, _done=done_steps
                ) -> None:
                    before = _spec.budget.walkthrough if stage == "unshuffle" else 0
                    bar.update(
                        task,
                        completed=_done + before + step,
                        description=f"{_spec.episode_id} {stage}",
                    )

                # the episode's last stage closes in the background while the next one records
                res = record_episode(
                    world, spec, ds, overwrite=overwrite, progress=progress, pending=pending
                )
                results.append(res)
                # a stage that ended early (room covered) leaves its unused budget: count it done
                done_steps += spec.budget.walkthrough + spec.budget.unshuffle
                frames += res.frames
                rate = frames / max(bar.tasks[0].elapsed or 1e-9, 1e-9)
                bar.update(task, completed=done_steps, rate=f"{rate:.1f} frames/s")
    finally:
        if world is not None:
            world.close()
    if as_json:  # after every recording was closed and registered
        for res in results:
            click.echo(json.dumps(res.to_dict() | {"totals": res.totals()}))
    click.echo(f"recorded {len(todo)} episodes ({frames} frames) into {out}", err=True)
