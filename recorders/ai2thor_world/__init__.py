"""AI2-THOR backend: RoomR 2023 episodes in the rearrangement challenge's controller.

Registry functions (see :mod:`recorders.registry`): :func:`probe`, :func:`rooms`,
:func:`episode_specs` (selectors such as ``roomr:val:0``, ``roomr:val:0-9``,
``roomr:val:sample26``, episode ids ``FloorPlan21__val__0``, or a recipe from
``datasets/roomr/``) and :func:`episode_spec`. Importing this package does not import ai2thor;
the controller starts on the world's first reset.

Modules: ``roomr`` (safe loader, typed episodes, selectors), ``adapter`` (Unity -> splatr
frames and types), ``controller`` (challenge settings, platform, builds, offline failure),
``world`` (:class:`Ai2ThorWorld`).
"""

from __future__ import annotations

import json
from pathlib import Path

from recorders.ai2thor_world import controller as _controller
from recorders.ai2thor_world import roomr
from recorders.ai2thor_world.world import Ai2ThorWorld
from recorders.protocol import RoomInfo
from splatr_data.errors import ConfigError, NotFoundError, UnknownEpisodeError
from splatr_data.types import EpisodeSpec, StepBudget

#: recipes shipped with the repository (data, not code)
RECIPE_DIR = Path(__file__).resolve().parents[2] / "datasets" / "roomr"

_ROOM_TYPES = (
    ("kitchens", 0, "iTHOR kitchens"),
    ("living rooms", 200, "iTHOR living rooms"),
    ("bedrooms", 300, "iTHOR bedrooms"),
    ("bathrooms", 400, "iTHOR bathrooms"),
)


def probe(local_build: str | Path | None = None) -> tuple[bool, str]:
    """Whether AI2-THOR can run here and, if not, why (one line; no network beyond a 1.5 s DNS
    check of the build host)."""
    return _controller.probe(local_build)


def rooms() -> list[RoomInfo]:
    """RoomR's 120 iTHOR scenes by type: floor plans 1-20 (+offset) train, 21-25 val, 26-30 test."""
    out = []
    for kind, offset, desc in _ROOM_TYPES:
        a = offset + 1
        out.append(
            RoomInfo(
                name=f"FloorPlan{a}-{offset + 30}",
                description=(
                    f"{desc}: train FloorPlan{a}-{offset + 20}, val {offset + 21}-{offset + 25}, "
                    f"test {offset + 26}-{offset + 30}; 50 RoomR episodes each"
                ),
                id_pattern=f"FloorPlan<{a}..{offset + 30}>__<train|val|test>__<0..49> ({kind})",
            )
        )
    return out


def _recipe_path(token: str) -> Path | None:
    p = Path(token).expanduser()
    if p.suffix == ".json" and p.is_file():
        return p
    named = RECIPE_DIR / f"{token}.json"
    return named if named.is_file() else None


def load_recipe(path: str | Path) -> dict:
    """A RoomR recipe: ``{"name", "world": "ai2thor", "episodes": [selectors], "budget"?}``."""
    p = Path(path)
    try:
        recipe = json.loads(p.read_text())
    except FileNotFoundError:
        raise NotFoundError("recipe not found", p) from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"recipe is not JSON: {exc}", p) from None
    if recipe.get("world") != "ai2thor" or not isinstance(recipe.get("episodes"), list):
        raise ConfigError("an ai2thor recipe needs world 'ai2thor' and a list of episodes", p)
    return recipe


def episode_specs(
    token: str, budget: StepBudget | None = None, *, data_dir: str | Path | None = None
) -> list[EpisodeSpec]:
    """Episode specs for a selector, an episode id, or a recipe (a name in ``datasets/roomr/``
    or a ``.json`` path). ``budget`` defaults to the recipe's, else the official 250/500."""
    recipe = _recipe_path(token)
    if recipe is not None:
        r = load_recipe(recipe)
        if budget is None and r.get("budget"):
            budget = StepBudget.named(r["budget"])
        selector = ",".join(r["episodes"])
    else:
        selector = token
    eps = roomr.select(selector, data_dir)
    return [roomr.to_episode_spec(ep, budget) for ep in eps]


def episode_spec(
    episode_id: str, budget: StepBudget | None = None, *, data_dir: str | Path | None = None
) -> EpisodeSpec:
    """The spec of one RoomR episode id (``scene__stage__index``); UnknownEpisodeError if none."""
    roomr.parse_episode_id(episode_id.removeprefix("roomr:"))
    specs = episode_specs(episode_id, budget, data_dir=data_dir)
    if len(specs) != 1:
        raise UnknownEpisodeError(f"{episode_id!r} does not name exactly one episode")
    return specs[0]


__all__ = [
    "Ai2ThorWorld",
    "episode_spec",
    "episode_specs",
    "load_recipe",
    "probe",
    "rooms",
]
