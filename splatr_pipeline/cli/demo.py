"""``splatr demo``: one embedded episode end to end (record → process → execute), then a
self-contained HTML report. The README's main command."""

from __future__ import annotations

import time
from pathlib import Path

import click

from splatr_pipeline.cli.options import (
    budget_option,
    device_option,
    parse_set,
    profile_option,
    set_option,
)

#: a fixed dev episode of the embedded world's small room (fast on a 2-core CPU)
DEFAULT_EPISODE = "tiny__dev__0"


@click.command()
@click.option(
    "--out",
    "out",
    default="splatr-demo",
    show_default=True,
    type=click.Path(path_type=Path),
    help="Folder for the demo dataset and the report.",
)
@click.option("--episode", "episode_id", default=DEFAULT_EPISODE, show_default=True)
@click.option("--world", "world_name", default="mujoco", show_default=True)
@profile_option
@budget_option
@device_option
@set_option
@click.option("--preset", default="demo", show_default=True, help="Splat preset.")
def demo(
    out: Path,
    episode_id: str,
    world_name: str,
    profile: str,
    budget_name: str,
    device: str,
    preset: str,
    settings: tuple[str, ...],
) -> None:
    """Record, process and execute one embedded episode; write an HTML report."""
    from rich.console import Console
    from rich.table import Table
    from tqdm.auto import tqdm

    from recorders.episodes import resolve_episodes
    from recorders.record import episode_complete, record_episode
    from splatr_data.dataset import Dataset
    from splatr_data.types import StepBudget
    from splatr_pipeline.evaluate import open_world
    from splatr_pipeline.execute.config import split_overrides
    from splatr_pipeline.execute.run import execute_episode
    from splatr_pipeline.report.collect import write_report
    from splatr_pipeline.stages import ProcessOptions, run_stages

    console = Console(stderr=True)
    t_all = time.perf_counter()
    budget = StepBudget.named(budget_name)
    (spec,) = resolve_episodes(world_name, episode_id, budget)
    ds = Dataset.open_or_create(out / "dataset")
    ds.add_provenance(
        "splatr demo",
        {
            "options": {
                "episode": episode_id,
                "world": world_name,
                "profile": profile,
                "budget": budget_name,
                "device": device,
                "preset": preset,
            }
        },
    )
    timings: dict[str, float] = {}
    world = None
    try:
        console.print(f"[bold]splatr demo[/bold] · {spec.episode_id} · world {world_name}")
        t0 = time.perf_counter()
        world = open_world(world_name, spec)
        timings["world start"] = time.perf_counter() - t0
        if not episode_complete(ds, spec.episode_id):
            bars: dict[str, tqdm] = {}

            def rec_progress(stage: str, step: int, total: int) -> None:
                if stage not in bars:
                    bars[stage] = tqdm(
                        total=total, desc=f"record {stage}", unit="step", dynamic_ncols=True
                    )
                b = bars[stage]
                b.n = step
                b.refresh()

            rr = record_episode(world, spec, ds, progress=rec_progress)
            for b in bars.values():
                b.close()
            for stage, rec in rr.stages.items():
                timings[f"record {stage}"] = rec.wall_s
        else:
            console.print("recordings exist; reusing them")

        stage_overrides, exec_config = split_overrides(parse_set(settings))
        options = ProcessOptions(
            device=device, profile=profile, preset=preset, overrides=stage_overrides
        )
        for run in run_stages(ds, spec.episode_id, options):
            timings[run.stage] = run.seconds if not run.cached else 0.0
            console.print(
                f"  {run.stage:<10} {'cached' if run.cached else f'{run.seconds:6.1f} s'}"
            )
        t0 = time.perf_counter()
        with tqdm(desc="execute", unit="step", dynamic_ncols=True) as bar:

            def progress(done: int, total: int) -> None:
                bar.total = total
                bar.n = done
                bar.refresh()

            result = execute_episode(
                ds,
                spec.episode_id,
                world,
                budget=budget,
                budget_name=budget_name,
                config=exec_config,
                top_views=True,
                progress=progress,
            )
        timings["execute"] = time.perf_counter() - t0
    finally:
        if world is not None:
            world.close()
    t0 = time.perf_counter()
    report_path = write_report(ds, spec.episode_id, out / "report.html", timings=dict(timings))
    timings["report"] = time.perf_counter() - t0
    total = time.perf_counter() - t_all

    t = Table(title=f"splatr demo · {spec.episode_id} · profile {result.profile}")
    t.add_column("stage")
    t.add_column("seconds", justify="right")
    for k, v in timings.items():
        t.add_row(k, f"{v:.1f}")
    t.add_row("[bold]total[/bold]", f"[bold]{total:.1f}[/bold]")
    console.print(t)
    console.print(
        f"%FixedStrict {100 * result.fixed_strict:.0f} · Success {result.success:.0f} · "
        f"Misplaced {result.misplaced if result.misplaced is not None else '–'} · "
        f"{result.n_placed} placed, {result.n_opened} opened"
    )
    import json

    (out / "timings.json").write_text(
        json.dumps({"episode_id": spec.episode_id, "seconds": timings, "total_s": total}, indent=2)
    )
    click.echo(f"report: {report_path.resolve()}")
