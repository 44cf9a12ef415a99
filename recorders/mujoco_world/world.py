"""``MujocoWorld``: the embedded world behind :class:`recorders.protocol.World`.

The agent is a camera on a body of radius ``AGENT_RADIUS_M`` at ``CAMERA_HEIGHT_M``; it moves on a
``grid_m`` lattice with collision checks against furniture footprints and walls, turns by
``rotate_deg`` and looks up/down by ``look_deg`` within [``PITCH_MIN_DEG``, ``PITCH_MAX_DEG``]
(positive = up). Frames: world z-up metres; camera OpenCV (x right, y down, z forward);
``T_world_cam`` camera-to-world. Ground truth (object states, segmentation) is for metrics only.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np

from splatr_data.errors import ConfigError, WorldError
from splatr_data.rotations import quat_wxyz_to_matrix
from splatr_data.types import (
    STAGES,
    Action,
    ActionKind,
    CameraIntrinsics,
    EpisodeSpec,
    ObjectState,
    Observation,
    StepResult,
)

from ..protocol import WorldSettings
from . import gl
from .assets import asset_root
from .build import VIS_GROUPS_AGENT, VIS_GROUPS_TOP, BuiltRoom, build_room
from .episodes import GENERATOR_VERSION, GeneratedEpisode, generate
from .layouts import LAYOUTS
from .sim import object_corners, park, set_free_pose, settle, support_below

log = logging.getLogger(__name__)

CAMERA_HEIGHT_M = 1.5
AGENT_RADIUS_M = 0.2
PITCH_MIN_DEG = -60.0
PITCH_MAX_DEG = 30.0
#: drop without snap: released this far ahead of the camera (m)
DROP_AHEAD_M = 0.45

_rooms: dict[str, BuiltRoom] = {}
_episodes: dict[tuple, GeneratedEpisode] = {}
_rooms_lock = threading.Lock()


def get_room(name: str) -> BuiltRoom:
    """The built room ``name`` (built once per process; models are shared read-mostly)."""
    if name not in LAYOUTS:
        raise ConfigError(f"unknown room {name!r}; rooms: {', '.join(LAYOUTS)}")
    with _rooms_lock:
        if name not in _rooms:
            gl.select_backend()
            _rooms[name] = build_room(name)
        return _rooms[name]


def camera_rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """R_world_cam (columns: OpenCV x right, y down, z forward) for a heading and pitch (up +)."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    z = np.array(
        [math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), math.sin(pitch)]
    )
    x = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


class MujocoWorld:
    """The embedded MuJoCo world (rooms from the LIBERO asset packages)."""

    name = "mujoco"

    def __init__(self, settings: WorldSettings | None = None):
        self.settings = settings or WorldSettings()
        gl.select_backend()
        asset_root()
        import mujoco

        self._mj = mujoco
        self.room: BuiltRoom | None = None
        self._data: Any = None
        self._renderer: Any = None
        self.spec: EpisodeSpec | None = None
        self.stage: str | None = None
        self._pose = (0.0, 0.0, 0.0, 0.0)  # x, y, yaw_deg, pitch_deg
        self._held: int | None = None
        self._held_quat: np.ndarray | None = None
        self._obs: Observation | None = None
        self._seg: np.ndarray | None = None
        self._done = False
        self.intrinsics = CameraIntrinsics.from_vertical_fov(
            self.settings.width, self.settings.height, self.settings.vfov_deg
        )

    # --- lifecycle ------------------------------------------------------------------------

    def _use_room(self, name: str) -> None:
        if self.room is not None and self.room.layout.name == name:
            return
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        from .render import OffscreenRenderer

        self.room = get_room(name)
        self._data = self._mj.MjData(self.room.model)
        self._renderer = OffscreenRenderer(self.room.model)

    def load_room(self, name: str) -> None:
        """Load room ``name`` in its built (empty) state, agent at the room centre."""
        self._use_room(name)
        self._mj.mj_resetData(self.room.model, self._data)
        self._mj.mj_forward(self.room.model, self._data)
        W, D = self.room.layout.size
        self._pose = (W / 2, D / 2, 0.0, -30.0)
        self._held = None
        self._invalidate()

    def episode(self, spec: EpisodeSpec) -> GeneratedEpisode:
        """The generated goal/unshuffle states of ``spec`` (cached per process).

        Generation runs on scratch data: the world's current state is left alone.
        """
        key = (
            spec.episode_id,
            spec.seed,
            self.settings.grid_m,
            self.settings.rotate_deg,
            GENERATOR_VERSION,
        )
        with _rooms_lock:
            ep = _episodes.get(key)
        if ep is None:
            self._use_room(spec.room)
            scratch = self._mj.MjData(self.room.model)
            ep = generate(
                self.room,
                scratch,
                spec,
                lambda x, y: self.is_free(x, y, data=scratch),
                self.settings.grid_m,
                self.settings.rotate_deg,
            )
            with _rooms_lock:
                _episodes[key] = ep
        return ep

    def reset(self, spec: EpisodeSpec, stage: str) -> Observation:
        """Put the room in the episode's ``walkthrough`` (goal) or ``unshuffle`` state."""
        if stage not in STAGES:
            raise ConfigError(f"unknown stage {stage!r}; expected one of {', '.join(STAGES)}")
        if spec.world != self.name:
            raise ConfigError(f"episode {spec.episode_id} is for world {spec.world!r}, not mujoco")
        if (spec.width, spec.height, spec.vfov_deg) != (
            self.settings.width,
            self.settings.height,
            self.settings.vfov_deg,
        ):
            self.intrinsics = CameraIntrinsics.from_vertical_fov(
                spec.width, spec.height, spec.vfov_deg
            )
        self._use_room(spec.room)
        ep = self.episode(spec)
        d = self._data
        self._mj.mj_resetData(self.room.model, d)
        d.qpos[:] = ep.goal_qpos if stage == "walkthrough" else ep.start_qpos
        d.qvel[:] = 0.0
        self._mj.mj_forward(self.room.model, d)
        self.spec, self.stage = spec, stage
        self._pose = ep.agent_start
        self._held = None
        self._held_quat = None
        self._done = False
        self._invalidate()
        return self.observe()

    def close(self) -> None:
        """Release the GL context; a later ``reset`` opens a new one."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.room = None
        self._data = None

    def __enter__(self) -> MujocoWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- observation ---------------------------------------------------------------------

    def _invalidate(self) -> None:
        self._obs = None
        self._seg = None

    @property
    def agent_pose(self) -> tuple[float, float, float, float]:
        """(x m, y m, yaw deg, pitch deg; pitch up positive) of the agent."""
        return self._pose

    def set_agent_pose(self, x: float, y: float, yaw_deg: float, pitch_deg: float) -> None:
        """Teleport the agent (tests, reports); raises if the pose collides or is out of range."""
        if not self.is_free(x, y):
            raise WorldError(f"agent pose ({x:.2f}, {y:.2f}) collides with furniture or walls")
        if not PITCH_MIN_DEG <= pitch_deg <= PITCH_MAX_DEG:
            raise WorldError(f"pitch {pitch_deg} outside [{PITCH_MIN_DEG}, {PITCH_MAX_DEG}]")
        self._pose = (float(x), float(y), float(yaw_deg) % 360.0, float(pitch_deg))
        self._invalidate()

    def camera_pose(self) -> np.ndarray:
        """T_world_cam, 4x4 camera-to-world, OpenCV camera axes."""
        x, y, yaw, pitch = self._pose
        T = np.eye(4)
        T[:3, :3] = camera_rotation(yaw, pitch)
        T[:3, 3] = (x, y, CAMERA_HEIGHT_M)
        return T

    def _place_camera(self) -> None:
        m, d = self.room.model, self._data
        T = self.camera_pose()
        cam = self.room.agent_cam
        m.cam_fovy[cam] = self._vfov()
        d.cam_xpos[cam] = T[:3, 3]
        d.cam_xmat[cam] = (T[:3, :3] @ np.diag([1.0, -1.0, -1.0])).reshape(-1)

    def _vfov(self) -> float:
        K = self.intrinsics
        return math.degrees(2 * math.atan((K.height / 2) / K.fy))

    def _require(self) -> None:
        if self.room is None:
            raise WorldError("no room loaded: call reset(spec, stage) first")

    def observe(self) -> Observation:
        """RGB uint8, depth float32 metres along the optical axis, intrinsics, T_world_cam."""
        self._require()
        if self._obs is None:
            self._place_camera()
            K = self.intrinsics
            rgb, depth = self._renderer.render(
                self._data, self.room.agent_cam, K.width, K.height, VIS_GROUPS_AGENT
            )
            self._obs = Observation(rgb, depth, K, self.camera_pose())
        return self._obs

    def segmentation(self) -> np.ndarray | None:
        """Instance ids [H, W] int32 of the current view (0 = structure). Scoring only."""
        self._require()
        if self._seg is None:
            self._place_camera()
            K = self.intrinsics
            self._seg = self._renderer.render_segmentation(
                self._data,
                self.room.agent_cam,
                K.width,
                K.height,
                VIS_GROUPS_AGENT,
                self.room.geom_instance,
            )
        return self._seg

    def segmentation_names(self) -> dict[int, str]:
        self._require()
        return dict(self.room.instance_names)

    def render_top_view(self, width: int = 512, height: int = 512) -> np.ndarray:
        """Orthographic overhead RGB of the room without its ceiling (reports only)."""
        self._require()
        m = self.room.model
        W, D = self.room.layout.size
        m.cam_fovy[self.room.top_cam] = max(D, W * height / width) + 0.1
        rgb, _ = self._renderer.render(
            self._data, self.room.top_cam, width, height, VIS_GROUPS_TOP, depth=False
        )
        return rgb

    def top_view_pixel(self, xy: np.ndarray, width: int = 512, height: int = 512) -> np.ndarray:
        """Pixel (u, v) of world points [N, 2] in :meth:`render_top_view` of that size."""
        W, D = self.room.layout.size
        extent = max(D, W * height / width) + 0.1
        s = height / extent
        xy = np.atleast_2d(np.asarray(xy, float))
        return np.stack(
            [width / 2 + (xy[:, 0] - W / 2) * s, height / 2 - (xy[:, 1] - D / 2) * s], 1
        )

    def room_bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the floor, metres."""
        self._require()
        W, D = self.room.layout.size
        return 0.0, 0.0, float(W), float(D)

    # --- ground truth --------------------------------------------------------------------

    @property
    def held_object(self) -> str | None:
        return None if self._held is None else self.room.objects[self._held].name

    def object_states(self) -> list[ObjectState]:
        """GT states of movable objects and openables (metrics only)."""
        self._require()
        d = self._data
        out = []
        for o in self.room.objects:
            out.append(
                ObjectState(
                    o.name,
                    o.category,
                    d.xpos[o.body].copy(),
                    d.xquat[o.body].copy(),
                    object_corners(d, o),
                    True,
                    False,
                )
            )
        for o in self.room.openables:
            out.append(
                ObjectState(
                    o.name,
                    o.category,
                    d.xpos[o.body].copy(),
                    d.xquat[o.body].copy(),
                    object_corners(d, o),
                    False,
                    True,
                    o.openness_of(float(d.qpos[o.qpos_adr])),
                )
            )
        return out

    # --- agent geometry ------------------------------------------------------------------

    def _open_footprints(self, data: Any = None) -> np.ndarray:
        """xy boxes [K, 4] of opened drawers/doors (they stick out of their furniture)."""
        d = self._data if data is None else data
        rects = []
        for o in self.room.openables:
            if o.openness_of(float(d.qpos[o.qpos_adr])) > 0.05:
                c = object_corners(d, o)
                if c[:, 2].max() >= 0.05 and c[:, 2].min() <= 1.9:
                    rects.append((*c[:, :2].min(0), *c[:, :2].max(0)))
        return np.array(rects, float).reshape(-1, 4)

    def _blocking(self, x: float, y: float, rects: np.ndarray) -> np.ndarray:
        """Which of ``rects`` the agent's disc at (x, y) overlaps."""
        r = AGENT_RADIUS_M
        dx = np.maximum(np.maximum(rects[:, 0] - x, 0.0), x - rects[:, 2])
        dy = np.maximum(np.maximum(rects[:, 1] - y, 0.0), y - rects[:, 3])
        return dx * dx + dy * dy <= r * r

    def is_free(
        self, x: float, y: float, *, ignore_open: np.ndarray | None = None, data: Any = None
    ) -> bool:
        """Whether the agent's body (a disc of AGENT_RADIUS_M) fits at (x, y): inside the walls,
        clear of furniture and of opened drawers/doors (``ignore_open`` masks some of those)."""
        room = self.room
        W, D = room.layout.size
        r = AGENT_RADIUS_M
        if not (r <= x <= W - r and r <= y <= D - r):
            return False
        if room.footprints.size and self._blocking(x, y, room.footprints).any():
            return False
        opened = self._open_footprints(data)
        if opened.size:
            hit = self._blocking(x, y, opened)
            if ignore_open is not None:
                hit &= ~ignore_open
            return not bool(hit.any())
        return True

    def _pixel_point(
        self, ax: float | None, ay: float | None
    ) -> tuple[np.ndarray, int, int] | None:
        """World point under normalised pixel (ax, ay) from depth, and its pixel (u, v)."""
        if ax is None or ay is None or not (0 <= ax <= 1 and 0 <= ay <= 1):
            return None
        obs = self.observe()
        K = obs.intrinsics
        u = min(int(ax * K.width), K.width - 1)
        v = min(int(ay * K.height), K.height - 1)
        z = float(obs.depth_m[v, u])
        if z <= 0:
            return None
        p_cam = np.array([(u + 0.5 - K.cx) / K.fx * z, (v + 0.5 - K.cy) / K.fy * z, z])
        return obs.T_world_cam[:3, :3] @ p_cam + obs.T_world_cam[:3, 3], u, v

    def _in_view(self, p_world: np.ndarray) -> bool:
        T = self.camera_pose()
        pc = T[:3, :3].T @ (p_world - T[:3, 3])
        if pc[2] <= 0.05:
            return False
        K = self.intrinsics
        u = K.fx * pc[0] / pc[2] + K.cx
        v = K.fy * pc[1] / pc[2] + K.cy
        return 0 <= u < K.width and 0 <= v < K.height

    # --- actions -------------------------------------------------------------------------

    def step(self, action: Action) -> StepResult:
        """Apply one action; a failed action leaves the world unchanged and says why."""
        self._require()
        handler = _HANDLERS.get(action.kind)
        if handler is None:
            return StepResult(False, f"unsupported action {action.kind}")
        snapshot = (self._data.qpos.copy(), self._pose, self._held, self._held_quat)
        result = handler(self, action)
        if not result.success:
            qpos, self._pose, self._held, self._held_quat = snapshot
            if not np.array_equal(qpos, self._data.qpos):
                self._data.qpos[:] = qpos
                self._data.qvel[:] = 0.0
                self._mj.mj_forward(self.room.model, self._data)
        self._invalidate()
        return result

    def _move(self, action: Action) -> StepResult:
        x, y, yaw, pitch = self._pose
        offset = {
            ActionKind.MOVE_AHEAD: 0.0,
            ActionKind.MOVE_LEFT: 90.0,
            ActionKind.MOVE_BACK: 180.0,
            ActionKind.MOVE_RIGHT: -90.0,
        }[action.kind]
        h = math.radians(yaw + offset)
        step = self.settings.grid_m
        # an opened drawer the agent already stands in (it opened it) does not trap it
        opened = self._open_footprints()
        inside = self._blocking(x, y, opened) if opened.size else None
        for t in (0.25, 0.5, 0.75, 1.0):
            px, py = x + t * step * math.cos(h), y + t * step * math.sin(h)
            if not self.is_free(px, py, ignore_open=inside):
                return StepResult(False, f"{action.kind.value} blocked by furniture or a wall")
        nx = round((x + step * math.cos(h)) / 1e-6) * 1e-6
        ny = round((y + step * math.sin(h)) / 1e-6) * 1e-6
        self._pose = (nx, ny, yaw, pitch)
        return StepResult(True)

    def _rotate(self, action: Action) -> StepResult:
        x, y, yaw, pitch = self._pose
        sign = 1.0 if action.kind == ActionKind.ROTATE_LEFT else -1.0
        self._pose = (x, y, (yaw + sign * self.settings.rotate_deg) % 360.0, pitch)
        return StepResult(True)

    def _look(self, action: Action) -> StepResult:
        x, y, yaw, pitch = self._pose
        sign = 1.0 if action.kind == ActionKind.LOOK_UP else -1.0
        new = pitch + sign * self.settings.look_deg
        if not PITCH_MIN_DEG - 1e-6 <= new <= PITCH_MAX_DEG + 1e-6:
            return StepResult(
                False, f"pitch {new:.0f} deg outside [{PITCH_MIN_DEG:.0f}, {PITCH_MAX_DEG:.0f}]"
            )
        self._pose = (x, y, yaw, new)
        return StepResult(True)

    def _target(self, action: Action) -> tuple[str | None, np.ndarray | None, str]:
        hit = self._pixel_point(action.x, action.y)
        if hit is None:
            return None, None, "no surface under that pixel"
        p, u, v = hit
        iid = int(self.segmentation()[v, u])
        name = self.room.instance_names.get(iid)
        if name is None:
            return None, p, "no object under that pixel"
        cam = self.camera_pose()[:3, 3]
        dist = np.linalg.norm(p - cam)
        info = self._info(name)
        if info is not None:  # distance to the object's box, like AI2-THOR's object distance
            dist = min(dist, _box_distance(cam, object_corners(self._data, info)))
        if dist > self.settings.reach_m:
            return None, p, f"{name} is beyond reach ({self.settings.reach_m} m)"
        return name, p, ""

    def _info(self, name: str) -> Any:
        i = self.room.object_index.get(name)
        if i is not None:
            return self.room.objects[i]
        i = self.room.openable_index.get(name)
        return None if i is None else self.room.openables[i]

    def _pickup(self, action: Action) -> StepResult:
        if self._held is not None:
            return StepResult(False, f"already holding {self.held_object}")
        name, _, why = self._target(action)
        if name is None:
            return StepResult(False, why)
        idx = self.room.object_index.get(name)
        if idx is None:
            return StepResult(False, f"{name} is not pickupable")
        info = self.room.objects[idx]
        self._held_quat = self._data.xquat[info.body].copy()
        park(self._data, info)
        self._held = idx
        settle(self.room, self._data, max_s=0.3)
        return StepResult(True, f"picked up {name}")

    def _drop(self, action: Action) -> StepResult:
        if self._held is None:
            return StepResult(False, "not holding anything")
        info = self.room.objects[self._held]
        cam = self.camera_pose()[:3, 3]
        if self.spec is not None:
            goal = self.episode(self.spec).goal_qpos[info.qpos_adr : info.qpos_adr + 7]
            gpos = goal[:3] + quat_wxyz_to_matrix(goal[3:]) @ info.box_center
            if np.linalg.norm(gpos - cam) <= self.settings.reach_m and self._in_view(gpos):
                set_free_pose(self._data, info, goal[:3].copy(), goal[3:].copy())
                self._held = None
                settle(self.room, self._data, max_s=0.3)
                return StepResult(True, f"dropped {info.name} at its goal pose (snap)")
        # no snap: release ahead of the agent, let it fall
        x, y, yaw, _ = self._pose
        h = math.radians(yaw)
        px, py = x + DROP_AHEAD_M * math.cos(h), y + DROP_AHEAD_M * math.sin(h)
        z0 = CAMERA_HEIGHT_M - 0.3
        z = support_below(self.room, self._data, px, py, z0, static_only=False)
        if z is None:
            return StepResult(False, "nothing below to drop onto")
        return self._release(info, np.array([px, py, z]), f"dropped {info.name}")

    def _release(self, info: Any, p: np.ndarray, msg: str) -> StepResult:
        """Put the held object upright (its yaw when picked up) with its bottom at ``p``."""
        q = self._held_quat if self._held_quat is not None else np.array([1.0, 0, 0, 0])
        R = quat_wxyz_to_matrix(q)
        c = R @ info.box_center
        bottom = c[2] - _half_height(info.box_half, R)
        pos = np.array([p[0] - c[0], p[1] - c[1], p[2] - bottom + 0.01])
        set_free_pose(self._data, info, pos, q)
        self._held = None
        self._mj.mj_forward(self.room.model, self._data)
        settle(self.room, self._data, max_s=1.5)
        moved = np.linalg.norm(self._data.xpos[info.body][:2] - pos[:2])
        W, D = self.room.layout.size
        fx, fy = self._data.xpos[info.body][:2]
        if not (0 <= fx <= W and 0 <= fy <= D) or self._data.xpos[info.body][2] < -0.5:
            return StepResult(False, f"{info.name} would leave the room")
        return StepResult(True, f"{msg} ({moved:.2f} m from the release point)")

    def _put(self, action: Action) -> StepResult:
        if self._held is None:
            return StepResult(False, "not holding anything")
        info = self.room.objects[self._held]
        if action.point_world is not None:
            p = np.asarray(action.point_world, float)
        else:
            hit = self._pixel_point(action.x, action.y)
            if hit is None:
                return StepResult(False, "no surface under that pixel")
            p = hit[0]
        if np.linalg.norm(p - self.camera_pose()[:3, 3]) > self.settings.reach_m:
            return StepResult(False, f"that point is beyond reach ({self.settings.reach_m} m)")
        z = support_below(self.room, self._data, p[0], p[1], p[2] + 0.05, static_only=False)
        if z is None or abs(z - p[2]) > 0.06:
            return StepResult(False, "no horizontal surface at that point")
        target = np.array([p[0], p[1], z])
        res = self._release(info, target, f"put {info.name}")
        if not res.success:
            return res
        final = self._data.xpos[info.body]
        if np.linalg.norm(final[:2] - target[:2]) > 0.15 or final[2] < z - 0.15:
            return StepResult(False, f"{info.name} does not stay there (falls off)")
        return res

    def _open(self, action: Action) -> StepResult:
        if action.openness is None or not 0.0 <= action.openness <= 1.0:
            return StepResult(False, "open needs an openness in [0, 1]")
        name, _, why = self._target(action)
        if name is None:
            return StepResult(False, why)
        idx = self.room.openable_index.get(name)
        if idx is None:
            return StepResult(False, f"{name} is not openable")
        o = self.room.openables[idx]
        self._data.qpos[o.qpos_adr] = o.q_of(action.openness)
        self._mj.mj_forward(self.room.model, self._data)
        settle(self.room, self._data, max_s=0.3)
        return StepResult(True, f"set openness of {name} to {action.openness:.2f}")

    def _done_action(self, action: Action) -> StepResult:
        self._done = True
        return StepResult(True, "done")

    @property
    def done(self) -> bool:
        return self._done


def _box_distance(p: np.ndarray, corners: np.ndarray) -> float:
    """Distance from point ``p`` to an oriented box given by its 8 corners (sim order), m."""
    o = corners[0]
    axes = np.stack([corners[4] - o, corners[2] - o, corners[1] - o])
    lengths = np.linalg.norm(axes, axis=1)
    unit = axes / np.maximum(lengths[:, None], 1e-12)
    local = unit @ (p - o)
    outside = np.maximum(0.0, np.maximum(-local, local - lengths))
    return float(np.linalg.norm(outside))


def _half_height(half: np.ndarray, R: np.ndarray) -> float:
    """Half of the vertical extent of a box with half sizes ``half`` rotated by R."""
    return float(np.abs(R[2]) @ half)


_HANDLERS = {
    ActionKind.MOVE_AHEAD: MujocoWorld._move,
    ActionKind.MOVE_BACK: MujocoWorld._move,
    ActionKind.MOVE_LEFT: MujocoWorld._move,
    ActionKind.MOVE_RIGHT: MujocoWorld._move,
    ActionKind.ROTATE_LEFT: MujocoWorld._rotate,
    ActionKind.ROTATE_RIGHT: MujocoWorld._rotate,
    ActionKind.LOOK_UP: MujocoWorld._look,
    ActionKind.LOOK_DOWN: MujocoWorld._look,
    ActionKind.PICKUP: MujocoWorld._pickup,
    ActionKind.DROP: MujocoWorld._drop,
    ActionKind.PUT: MujocoWorld._put,
    ActionKind.OPEN: MujocoWorld._open,
    ActionKind.DONE: MujocoWorld._done_action,
}
