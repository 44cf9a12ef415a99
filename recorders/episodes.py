"""Resolve ``--episodes`` selectors into episode specs, the same way for every world.

A selector is a comma-separated list of tokens. A token that is a path to a recipe file
(JSON ``{"world": ..., "episodes": [...]}``, see ``datasets/``) expands to its episodes; any other
token is handed to the world's ``episode_specs(token, budget)`` (an id such as
``livingroom__dev__17``, or a world-specific selector such as ``roomr:val:0-9``).
"""

from __future__ import annotations

import json
from pathlib import Path

from recorders.registry import get_world
from splatr_data.errors import ConfigError
from splatr_data.types import EpisodeSpec, StepBudget

#: where recipe names without a path are looked up (``datasets/`` of a source checkout)
RECIPE_DIRS = (Path(__file__).resolve().parents[1] / "datasets",)


def _find_recipe(token: str) -> Path | None:
    p = Path(token)
    if p.suffix == ".json" and p.is_file():
        return p
    for base in RECIPE_DIRS:
        for cand in (base / token, base / f"{token}.json"):
            if cand.suffix == ".json" and cand.is_file():
                return cand
    return None


def load_recipe(path: Path) -> tuple[str, list[str]]:
    try:
        doc = json.loads(Path(path).read_text())
        return str(doc["world"]), [str(e) for e in doc["episodes"]]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: not a recipe file ({exc.__class__.__name__}: {exc})") from None


def resolve_episodes(world: str, selector: str, budget: StepBudget) -> list[EpisodeSpec]:
    """Episode specs for ``selector`` in ``world``, in order, without duplicates."""
    tokens = [t.strip() for t in selector.split(",") if t.strip()]
    if not tokens:
        raise ConfigError("no episodes given (--episodes is empty)")
    module = get_world(world).load()
    specs: list[EpisodeSpec] = []
    seen: set[str] = set()
    for token in tokens:
        recipe = _find_recipe(token)
        if recipe is not None:
            rworld, ids = load_recipe(recipe)
            if rworld != world:
                raise ConfigError(f"{recipe}: recipe is for world {rworld!r}, not {world!r}")
            found = [s for eid in ids for s in module.episode_specs(eid, budget)]
        else:
            found = module.episode_specs(token, budget)
        for spec in found:
            if spec.episode_id not in seen:
                seen.add(spec.episode_id)
                specs.append(spec)
    return specs
