"""``splatr eval``: record → process → execute a set of episodes; print and write the table."""

from __future__ import annotations

from pathlib import Path

import click

from splatr_pipeline.cli.options import (
    ai2thor_build_option,
    budget_option,
    device_option,
    parse_set,
    profile_option,
    set_option,
)


@click.command("eval")
@click.option("--world", "world_name", default="mujoco", show_default=True, help="World backend.")
@click.option(
    "--episodes",
    required=True,
    help="Episode ids, selectors or a recipe file (datasets/*.json), comma-separated.",
)
@click.option(
    "--out", "out", required=True, type=click.Path(path_type=Path), help="Dataset folder."
)
@profile_option
@budget_option
@device_option
@click.option(
    "--reexecute", is_flag=True, help="Execute again where a result exists (stages stay cached)."
)
@set_option
@click.option("--preset", default="auto", show_default=True, help="Splat preset: auto, demo, full.")
@ai2thor_build_option
def eval_command(
    world_name: str,
    episodes: str,
    out: Path,
    profile: str,
    budget_name: str,
    device: str,
    preset: str,
    reexecute: bool,
    settings: tuple[str, ...],
) -> None:
    """Record, process and execute EPISODES into --out (resuming); print the paper's table."""
    from rich.console import Console
    from tqdm.auto import tqdm

    from recorders.episodes import resolve_episodes
    from splatr_data.dataset import Dataset
    from splatr_data.types import StepBudget
    from splatr_pipeline.evaluate import EvalOptions, evaluate, print_table

    budget = StepBudget.named(budget_name)
    specs = resolve_episodes(world_name, episodes, budget)
    ds = Dataset.open_or_create(out)
    ds.add_provenance(
        "splatr eval",
        {
            "options": {
                "world": world_name,
                "episodes": [s.episode_id for s in specs],
                "profile": profile,
                "budget": budget_name,
                "device": device,
                "preset": preset,
                "set": list(settings),
            }
        },
    )
    bar = tqdm(total=len(specs), desc="episodes", unit="ep", dynamic_ncols=True)

    def on_episode(eid: str, phase: str) -> None:
        bar.set_postfix_str(f"{eid} {phase}")
        if phase == "done":
            bar.update(1)

    options = EvalOptions(
        world=world_name,
        profile=profile,
        budget_name=budget_name,
        device=device,
        preset=preset,
        overrides=parse_set(settings),
        reexecute=reexecute,
    )
    table = evaluate(ds, specs, options, on_episode=on_episode)
    bar.close()
    print_table(table, Console())
    Console(stderr=True).print(f"table written to {ds.root / 'results'}/table.{{json,md}}")
