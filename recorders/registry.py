"""Registry of worlds. Entries name their implementation lazily ("module:attr") so that listing
worlds imports no simulator.

Each backend module provides:
- a class implementing :class:`recorders.protocol.World`, constructed as ``cls(settings)``;
- ``probe() -> tuple[bool, str]``: whether it can run on this machine, and if not, why (one line);
- ``rooms() -> list[RoomInfo]``;
- ``episode_spec(episode_id, budget) -> EpisodeSpec`` raising ``UnknownEpisodeError``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from splatr_data.errors import ConfigError


@dataclass(frozen=True)
class WorldEntry:
    name: str
    module: str
    world_class: str
    description: str

    def load(self) -> Any:
        return importlib.import_module(self.module)

    def world_cls(self) -> type:
        return getattr(self.load(), self.world_class)


WORLDS: dict[str, WorldEntry] = {
    "mujoco": WorldEntry(
        "mujoco",
        "recorders.mujoco_world",
        "MujocoWorld",
        "embedded MuJoCo rooms (LIBERO assets), headless, runs on a CPU",
    ),
    "ai2thor": WorldEntry(
        "ai2thor",
        "recorders.ai2thor_world",
        "Ai2ThorWorld",
        "AI2-THOR 5.0.0 with RoomR 2023 episodes (the benchmark); needs its Unity build",
    ),
}


def get_world(name: str) -> WorldEntry:
    try:
        return WORLDS[name]
    except KeyError:
        raise ConfigError(
            f"unknown world {name!r}; known worlds: {', '.join(sorted(WORLDS))}"
        ) from None
