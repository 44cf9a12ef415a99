"""``splatr execute DATASET --world W``: replay each episode's matches in the world and score it."""

from __future__ import annotations

from pathlib import Path

import click

from splatr_pipeline.cli.options import ai2thor_build_option, parse_set


@click.command()
@click.argument("dataset_path", metavar="DATASET", type=click.Path(path_type=Path))
@click.option("--world", "world_name", default="mujoco", show_default=True, help="World backend.")
@click.option(
    "--episodes", default=None, help="Comma-separated episode ids (default: all in the dataset)."
)
@click.option(
    "--budget",
    "budget_name",
    default=None,
    type=click.Choice(["official", "splatr"]),
    help="Step budget (default: the one each episode was recorded with).",
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="execute.FIELD=VALUE",
    help="Override an executor setting (splatr_pipeline/execute/config.py), e.g. "
    "execute.probes=false.",
)
@ai2thor_build_option
def execute(
    dataset_path: Path,
    world_name: str,
    episodes: str | None,
    budget_name: str | None,
    settings: tuple[str, ...],
) -> None:
    """Reset each episode's unshuffle stage, replay its matches (pick/place/open), score it."""
    from rich.console import Console
    from tqdm.auto import tqdm

    from splatr_data.dataset import Dataset
    from splatr_data.errors import ConfigError
    from splatr_data.types import StepBudget
    from splatr_pipeline.evaluate import open_world
    from splatr_pipeline.execute.config import execute_config
    from splatr_pipeline.execute.run import execute_episode

    over = parse_set(settings)
    if set(over) - {"execute"}:
        raise ConfigError(f"--set: `splatr execute` takes execute.FIELD only, not {sorted(over)}")
    config = execute_config(over.get("execute"))
    ds = Dataset.open(dataset_path)
    ids = [e.strip() for e in episodes.split(",") if e.strip()] if episodes else ds.episode_ids()
    eps = [ds.require_episode(eid) for eid in ids]
    budget = StepBudget.named(budget_name) if budget_name else None
    ds.add_provenance(
        "splatr execute",
        {
            "options": {
                "world": world_name,
                "episodes": ids,
                "budget": budget_name,
                "set": list(settings),
            }
        },
    )
    console = Console(stderr=True)
    world = None
    try:
        for ep in tqdm(eps, desc="episodes", unit="ep", dynamic_ncols=True):
            if world is None:
                world = open_world(world_name, ep.spec)
            with tqdm(desc=f"{ep.episode_id} steps", leave=False, dynamic_ncols=True) as bar:

                def progress(done: int, total: int, bar=bar) -> None:
                    bar.total = total
                    bar.n = done
                    bar.refresh()

                r = execute_episode(
                    ds,
                    ep.episode_id,
                    world,
                    budget=budget,
                    budget_name=budget_name or "spec",
                    config=config,
                    progress=progress,
                )
            console.print(
                f"{r.episode_id}: FixedStrict {r.fixed_strict:.2f}  Success {r.success:.0f}  "
                f"Misplaced {_f(r.misplaced)}  Energy {_f(r.energy_remaining)}  "
                f"({r.n_placed} placed, {r.n_opened} opened, {r.execution_steps} steps)"
            )
    finally:
        if world is not None:
            world.close()


def _f(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}"
