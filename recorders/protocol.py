"""The world protocol: one interface for every simulator backend (MuJoCo embedded, AI2-THOR).

An agent written against :class:`World` runs on both. Semantics follow the 2-phase rearrangement
challenge: move 0.25 m with collisions, rotate 90 deg (30 deg as a setting), look up/down 30 deg,
pick up the object under an image pixel within reach, drop with snap, put at a pixel/point,
open/close the object under a pixel to an openness, done.

Ground-truth object states are available through :meth:`World.object_states` **for metrics and
recording only**; they never reach perception stages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from splatr_data.types import Action, EpisodeSpec, ObjectState, Observation, StepResult


@dataclass(frozen=True)
class WorldSettings:
    """Settings shared by every backend (challenge defaults)."""

    width: int = 224
    height: int = 224
    vfov_deg: float = 90.0
    grid_m: float = 0.25
    rotate_deg: float = 90.0
    look_deg: float = 30.0
    reach_m: float = 1.5
    #: also render instance segmentation (ground truth, recorded for scoring only)
    with_segmentation: bool = False


@dataclass(frozen=True)
class RoomInfo:
    """A room a world offers, and the episode-id pattern that names its episodes."""

    name: str
    description: str
    id_pattern: str


@runtime_checkable
class World(Protocol):
    """A simulator backend. Lifecycle: construct, ``reset`` per stage, ``step`` ..., ``close``."""

    name: str
    settings: WorldSettings

    def reset(self, spec: EpisodeSpec, stage: str) -> Observation:
        """Put the room in the episode's ``walkthrough`` (goal) or ``unshuffle`` state."""
        ...

    def observe(self) -> Observation:
        """The current view (RGB, depth in metres, intrinsics, camera-to-world pose)."""
        ...

    def step(self, action: Action) -> StepResult:
        """Apply one action; a failed action leaves the world unchanged and says why."""
        ...

    @property
    def held_object(self) -> str | None:
        """Name of the object in the agent's hand, if any."""
        ...

    def object_states(self) -> list[ObjectState]:
        """Ground-truth states of the objects that count for the metrics. Metrics only."""
        ...

    def segmentation(self) -> np.ndarray | None:
        """Instance ids [H, W] int32 of the current view (ground truth; scoring only), or None."""
        ...

    def segmentation_names(self) -> dict[int, str]:
        """Map from instance id in :meth:`segmentation` to object name. Scoring only."""
        ...

    def close(self) -> None: ...
