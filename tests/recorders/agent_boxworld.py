"""A tiny analytic world for agent tests: a room of axis-aligned boxes rendered by ray casting.

It implements :class:`recorders.protocol.World` (depth and pose exact, RGB a shading of the
surface normal) so the map, planner and explorer can be tested without a simulator. Moves of
``grid_m`` fail when the agent's disc (``radius_m``) would overlap a box footprint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from recorders.protocol import WorldSettings
from splatr_data.types import (
    Action,
    ActionKind,
    CameraIntrinsics,
    EpisodeSpec,
    ObjectState,
    Observation,
    StepResult,
)


@dataclass
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


def room_boxes(
    width: float, depth: float, furniture: list[Box], wall: float = 0.1, height: float = 2.5
) -> list[Box]:
    walls = [
        Box((-wall, -wall, 0), (width + wall, 0, height)),
        Box((-wall, depth, 0), (width + wall, depth + wall, height)),
        Box((-wall, -wall, 0), (0, depth + wall, height)),
        Box((width, -wall, 0), (width + wall, depth + wall, height)),
    ]
    return walls + list(furniture)


@dataclass
class BoxWorld:
    boxes: list[Box]
    start_xy: tuple[float, float]
    start_heading_deg: float = 0.0
    settings: WorldSettings = field(default_factory=lambda: WorldSettings(width=64, height=64))
    camera_height_m: float = 1.5
    radius_m: float = 0.2
    #: allowed camera pitch, degrees (positive = down)
    pitch_range: tuple[float, float] = (-30.0, 60.0)
    name: str = "boxworld"

    def __post_init__(self) -> None:
        self.intr = CameraIntrinsics.from_vertical_fov(
            self.settings.width, self.settings.height, self.settings.vfov_deg
        )
        self.lo = np.array([b.lo for b in self.boxes], np.float64)
        self.hi = np.array([b.hi for b in self.boxes], np.float64)
        self._reset()

    def _reset(self) -> None:
        self.xy = np.array(self.start_xy, np.float64)
        self.heading_deg = float(self.start_heading_deg)
        self.pitch_deg = 0.0  # positive = down
        self.steps = 0

    # --- World protocol ---------------------------------------------------------------------------

    def reset(self, spec: EpisodeSpec, stage: str) -> Observation:
        self._reset()
        return self.observe()

    def T_world_cam(self) -> np.ndarray:
        h = math.radians(self.heading_deg)
        p = math.radians(self.pitch_deg)
        fwd = np.array([math.cos(h) * math.cos(p), math.sin(h) * math.cos(p), -math.sin(p)])
        right = np.array([math.sin(h), -math.cos(h), 0.0])
        down = np.cross(fwd, right)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = right, down, fwd
        T[:3, 3] = [self.xy[0], self.xy[1], self.camera_height_m]
        return T

    def observe(self) -> Observation:
        T = self.T_world_cam()
        k = self.intr
        v, u = np.mgrid[0 : k.height, 0 : k.width]
        d_cam = np.stack(
            [(u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, np.ones(u.shape)], axis=-1
        ).reshape(-1, 3)
        d = d_cam @ T[:3, :3].T  # world directions with unit z_cam: ray parameter = depth
        o = T[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (self.lo[None] - o) * inv[:, None]
            t2 = (self.hi[None] - o) * inv[:, None]
        tmin = np.nanmax(np.minimum(t1, t2), axis=2)
        tmax = np.nanmin(np.maximum(t1, t2), axis=2)
        hit = (tmax >= np.maximum(tmin, 1e-6)) & (tmin > 1e-6)
        t_all = np.where(hit, tmin, np.inf)
        t = t_all.min(axis=1)
        idx = t_all.argmin(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            tf = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)  # floor z = 0
            tc = np.where(d[:, 2] > 0, (2.5 - o[2]) / d[:, 2], np.inf)  # ceiling
        depth = np.minimum(np.minimum(t, tf), tc).reshape(k.height, k.width)
        # instance ids: furniture box i (after the 4 walls) -> i - 3; walls, floor, ceiling -> 0
        on_box = (t <= np.minimum(tf, tc)) & np.isfinite(t) & (idx >= 4)
        self._seg = np.where(on_box, idx - 3, 0).reshape(k.height, k.width).astype(np.int32)
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        shade = np.clip(255 - depth * 30, 0, 255).astype(np.uint8)
        rgb = np.stack([shade, shade, shade], axis=-1)
        return Observation(rgb=rgb, depth_m=depth, intrinsics=k, T_world_cam=T)

    def _blocked(self, xy: np.ndarray) -> bool:
        r = self.radius_m
        lo, hi = self.lo[:, :2], self.hi[:, :2]
        closest = np.clip(xy, lo, hi)
        dist = np.hypot(*(closest - xy).T)
        return bool((dist < r).any())

    def step(self, action: Action) -> StepResult:
        s = self.settings
        self.steps += 1
        moves = {
            ActionKind.MOVE_AHEAD: 0.0,
            ActionKind.MOVE_LEFT: 90.0,
            ActionKind.MOVE_RIGHT: -90.0,
            ActionKind.MOVE_BACK: 180.0,
        }
        if action.kind in moves:
            a = math.radians(self.heading_deg + moves[action.kind])
            new = self.xy + s.grid_m * np.array([math.cos(a), math.sin(a)])
            if self._blocked(new):
                return StepResult(False, "collision")
            self.xy = new
            return StepResult(True)
        if action.kind == ActionKind.ROTATE_LEFT:
            self.heading_deg = (self.heading_deg + s.rotate_deg) % 360
            return StepResult(True)
        if action.kind == ActionKind.ROTATE_RIGHT:
            self.heading_deg = (self.heading_deg - s.rotate_deg) % 360
            return StepResult(True)
        if action.kind in (ActionKind.LOOK_UP, ActionKind.LOOK_DOWN):
            sign = 1 if action.kind == ActionKind.LOOK_DOWN else -1
            p = self.pitch_deg + sign * s.look_deg
            if not self.pitch_range[0] - 1e-6 <= p <= self.pitch_range[1] + 1e-6:
                return StepResult(False, "horizon limit")
            self.pitch_deg = p
            return StepResult(True)
        return StepResult(False, f"unsupported {action.kind.value}")

    @property
    def held_object(self) -> str | None:
        return None

    def object_states(self) -> list[ObjectState]:
        """The furniture boxes as (static) ground-truth objects."""
        out = []
        for i, b in enumerate(self.boxes[4:], start=1):
            lo, hi = np.array(b.lo), np.array(b.hi)
            corners = np.array(
                [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
            )
            out.append(
                ObjectState(
                    f"box_{i}",
                    "box",
                    (lo + hi) / 2,
                    np.array([1.0, 0, 0, 0]),
                    corners,
                    pickupable=False,
                    openable=False,
                )
            )
        return out

    def segmentation(self) -> np.ndarray | None:
        if not self.settings.with_segmentation:
            return None
        self.observe()
        return self._seg

    def segmentation_names(self) -> dict[int, str]:
        return {i: f"box_{i}" for i in range(1, len(self.boxes) - 3)}

    def close(self) -> None:
        pass

    # --- test helpers -----------------------------------------------------------------------------

    def free_floor_mask(
        self, origin_xy: np.ndarray, shape: tuple[int, int], res: float
    ) -> np.ndarray:
        """Cells of a grid whose centre is floor inside the room and outside every box."""
        iy, ix = np.mgrid[0 : shape[0], 0 : shape[1]]
        x = origin_xy[0] + (ix + 0.5) * res
        y = origin_xy[1] + (iy + 0.5) * res
        inside = np.zeros(shape, bool)
        wall = self.boxes[:4]
        xmin, xmax = wall[2].hi[0], wall[3].lo[0]
        ymin, ymax = wall[0].hi[1], wall[1].lo[1]
        inside = (x > xmin) & (x < xmax) & (y > ymin) & (y < ymax)
        for b in self.boxes[4:]:
            inside &= ~((x >= b.lo[0]) & (x <= b.hi[0]) & (y >= b.lo[1]) & (y <= b.hi[1]))
        return inside


def living_room(settings: WorldSettings | None = None) -> BoxWorld:
    """A 5 x 4 m room with a table, a shelf against a wall and a sofa block; start near a corner."""
    furniture = [
        Box((2.0, 1.5, 0.0), (3.0, 2.3, 0.75)),  # table
        Box((0.0, 3.5, 0.0), (1.5, 4.0, 1.8)),  # shelf along the far wall
        Box((4.0, 0.0, 0.0), (5.0, 1.2, 0.8)),  # sofa in a corner
    ]
    kw = {} if settings is None else {"settings": settings}
    return BoxWorld(room_boxes(5.0, 4.0, furniture), start_xy=(0.6, 0.6), **kw)
