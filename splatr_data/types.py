"""Typed records shared by every package: cameras, frames, actions, object states, episode specs.

Conventions (see DESIGN.md): world frame right-handed, z up, metres. Camera frame OpenCV
(x right, y down, z forward). Poses are camera-to-world 4x4 (``T_world_cam``). Depth is metres
along the optical axis (z in the camera frame), 0 where invalid. Quaternions are wxyz.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any

import numpy as np

STAGES = ("walkthrough", "unshuffle")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_vertical_fov(cls, width: int, height: int, vfov_deg: float) -> CameraIntrinsics:
        """f = (H/2)/tan(fov/2), square pixels, principal point at the image centre."""
        f = (height / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
        return cls(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=width, height=height)

    @property
    def K(self) -> np.ndarray:
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    def scaled(self, width: int, height: int) -> CameraIntrinsics:
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height
        )

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraIntrinsics:
        return cls(**{k: d[k] for k in ("fx", "fy", "cx", "cy", "width", "height")})


class ActionKind(str, Enum):
    """The rearrangement challenge's action space (DESIGN.md, world protocol)."""

    MOVE_AHEAD = "move_ahead"
    MOVE_BACK = "move_back"
    MOVE_LEFT = "move_left"
    MOVE_RIGHT = "move_right"
    ROTATE_LEFT = "rotate_left"
    ROTATE_RIGHT = "rotate_right"
    LOOK_UP = "look_up"
    LOOK_DOWN = "look_down"
    PICKUP = "pickup"  # object under pixel (x, y), within reach
    DROP = "drop"  # drop the held object with snap
    PUT = "put"  # put the held object at pixel (x, y) or world point
    OPEN = "open"  # set the openness of the object under pixel (x, y) to ``openness``
    DONE = "done"


@dataclass(frozen=True)
class Action:
    """One agent action. Pixel coordinates are in [0, 1] of width/height, like AI2-THOR's x, y."""

    kind: ActionKind
    x: float | None = None
    y: float | None = None
    openness: float | None = None
    point_world: tuple[float, float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind.value}
        for k in ("x", "y", "openness"):
            v = getattr(self, k)
            if v is not None:
                d[k] = float(v)
        if self.point_world is not None:
            d["point_world"] = [float(v) for v in self.point_world]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Action:
        pw = d.get("point_world")
        return cls(
            kind=ActionKind(d["kind"]),
            x=d.get("x"),
            y=d.get("y"),
            openness=d.get("openness"),
            point_world=tuple(pw) if pw is not None else None,
        )


@dataclass(frozen=True)
class StepResult:
    """What a world says after an action: whether it succeeded and why not."""

    success: bool
    message: str = ""


@dataclass
class Observation:
    """What the agent sees after a reset or a step (no ground truth here).

    ``rgb`` uint8 [H, W, 3]; ``depth_m`` float32 [H, W], metres along the optical axis;
    ``T_world_cam`` float64 4x4 camera-to-world (OpenCV camera axes, z-up world).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray


@dataclass
class ObjectState:
    """Ground-truth state of one object, in the world frame. For metrics only.

    ``box_corners`` are the 8 corners (float64 [8, 3]) of its oriented 3D box, metres.
    ``rotation_wxyz`` is the body orientation as a unit quaternion (w, x, y, z).
    ``openness`` is in [0, 1] for openables, None otherwise.
    """

    name: str
    category: str
    position: np.ndarray
    rotation_wxyz: np.ndarray
    box_corners: np.ndarray
    pickupable: bool
    openable: bool
    openness: float | None = None
    broken: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "category": self.category,
            "position": [float(v) for v in self.position],
            "rotation_wxyz": [float(v) for v in self.rotation_wxyz],
            "box_corners": np.asarray(self.box_corners, dtype=float).round(6).tolist(),
            "pickupable": bool(self.pickupable),
            "openable": bool(self.openable),
            "openness": None if self.openness is None else float(self.openness),
            "broken": bool(self.broken),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObjectState:
        return cls(
            name=d["name"],
            category=d["category"],
            position=np.asarray(d["position"], dtype=np.float64),
            rotation_wxyz=np.asarray(d["rotation_wxyz"], dtype=np.float64),
            box_corners=np.asarray(d["box_corners"], dtype=np.float64).reshape(8, 3),
            pickupable=bool(d["pickupable"]),
            openable=bool(d["openable"]),
            openness=d.get("openness"),
            broken=bool(d.get("broken", False)),
        )


@dataclass(frozen=True)
class StepBudget:
    """Step budgets per stage. Official challenge: 250 / 500. SplatR's runs: 1000 / 1500."""

    walkthrough: int = 250
    unshuffle: int = 500

    @classmethod
    def named(cls, name: str) -> StepBudget:
        presets = {"official": cls(250, 500), "splatr": cls(1000, 1500)}
        if name not in presets:
            from splatr_data.errors import ConfigError

            raise ConfigError(f"unknown budget {name!r}; expected one of {sorted(presets)}")
        return presets[name]


@dataclass(frozen=True)
class EpisodeSpec:
    """What defines an episode: world, room, split, index, seed, budgets and camera.

    ``episode_id`` is ``room__split__index`` (embedded world) or ``scene__stage__index`` (RoomR).
    """

    episode_id: str
    world: str
    room: str
    split: str
    index: int
    seed: int
    budget: StepBudget = field(default_factory=StepBudget)
    width: int = 224
    height: int = 224
    vfov_deg: float = 90.0
    #: world-specific data needed to reset the episode (plain JSON values), e.g. RoomR's poses
    #: and openness for the ``ai2thor`` world; None where the world derives it from the id.
    world_params: dict[str, Any] | None = field(default=None, hash=False)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if d.get("world_params") is None:
            d.pop("world_params", None)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeSpec:
        d = dict(d)
        d["budget"] = StepBudget(**d.get("budget", {}))
        return cls(**d)


@dataclass
class Frame:
    """One recorded frame as the reader returns it.

    ``action`` is the action that led to this frame (None for the first frame after reset).
    ``seg`` is the simulator's instance segmentation if recorded: ground truth, for scoring only.
    """

    index: int
    step: int
    t_ns: int
    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray
    action: Action | None = None
    action_success: bool = True
    action_message: str = ""
    seg: np.ndarray | None = None

    @property
    def K(self) -> np.ndarray:
        return self.intrinsics.K
