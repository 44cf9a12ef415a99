"""Navigation on the occupancy map with the challenge's discrete actions.

:func:`nav_action` is the one decision both the explorer and :class:`Navigator` use: given the map,
the agent's pose and a set of goal cells, it plans fast-marching travel times to the goals and
returns the move (ahead / left / right / back, 0.25 m) or rotation that best follows them.

:class:`Navigator` drives a :class:`recorders.protocol.World` with it (used by the execution stage):
``go_to(xy)``, ``go_to_view(point)`` (stand within reach, face the point, put it near the image
centre), ``look_at(point)``, ``pixel_of(point)``. It counts ``steps_taken`` and keeps the map
up to date from every observation. Only observations are used, never ground truth.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from recorders.agent.mapping import AgentPose, MapConfig, OccupancyMap, pose_from_T
from recorders.agent.planner import disc, inflate, sample_field, segment_clear, travel_time
from recorders.protocol import World, WorldSettings
from splatr_data.types import Action, ActionKind, Observation, StepResult

log = logging.getLogger(__name__)

#: Rotating left turns the agent counter-clockwise seen from above (+yaw about world z).
LEFT_SIGN = 1.0

MOVES: dict[ActionKind, float] = {
    ActionKind.MOVE_AHEAD: 0.0,
    ActionKind.MOVE_LEFT: 90.0,
    ActionKind.MOVE_RIGHT: -90.0,
    ActionKind.MOVE_BACK: 180.0,
}


@dataclass(frozen=True)
class NavConfig:
    """Planner settings. Lengths in metres, angles in degrees."""

    agent_radius_m: float = 0.2
    #: travel speed through never-seen cells relative to seen ones (paths prefer known floor)
    unknown_speed: float = 0.5
    #: a move must shorten the travel time by this much to count as progress
    min_progress_m: float = 0.05
    #: move sideways / back without turning (saves steps; the camera does not see where it goes)
    allow_strafe: bool = True
    #: move sideways / back only onto floor already seen free
    strafe_known_only: bool = True
    #: planning window: seen cells and goals plus this margin
    margin_m: float = 1.5
    #: camera pitch limits (AI2-THOR horizon: -30 up .. 60 down)
    min_pitch_down_deg: float = -30.0
    max_pitch_down_deg: float = 60.0
    #: within this travel time of the goal a stuck agent is "near" it
    arrive_tol_m: float = 0.3
    #: search budget (poses) of the lattice planner used when the greedy descent is stuck
    max_plan_expansions: int = 4000


@dataclass
class NavDecision:
    """What :func:`nav_action` decided. ``status``: ``move``; ``arrived`` (in a goal cell);
    ``near`` (stuck within ``arrive_tol_m`` of the goal, no action sequence gets closer);
    ``unreachable``."""

    status: str
    action: Action | None = None
    time_to_goal_m: float = math.inf
    #: when set, the whole action sequence found by the lattice search (``action`` is its first)
    plan: list[Action] | None = None


def _window(m: OccupancyMap, extra_cells: np.ndarray, margin_m: float) -> tuple[slice, slice]:
    pts = [extra_cells]
    bbox = m.seen_bbox()
    if bbox is not None:
        pts += [bbox[0][None], bbox[1][None] - 1]
    pts.append(_mask_corners(m.collision))
    allp = np.concatenate(pts)
    pts_y, pts_x = allp[:, 0], allp[:, 1]
    pad = math.ceil(margin_m / m.resolution_m)
    y0 = max(int(pts_y.min()) - pad, 0)
    y1 = min(int(pts_y.max()) + pad + 1, m.shape[0])
    x0 = max(int(pts_x.min()) - pad, 0)
    x1 = min(int(pts_x.max()) + pad + 1, m.shape[1])
    return slice(y0, y1), slice(x0, x1)


def blocked_mask(
    m: OccupancyMap,
    agent_xy: np.ndarray,
    config: NavConfig,
    window: tuple[slice, slice] | None = None,
) -> np.ndarray:
    """Obstacles inflated by the agent radius, except the inflated ring around where the agent
    stands (it is there, so it fits). Cropped to ``window`` if given (else the full grid)."""
    win = window or (slice(0, m.shape[0]), slice(0, m.shape[1]))
    obstacle = m.obstacle_in(win)
    # strictly nearer than the radius: a cell exactly one radius from an obstacle cell is where
    # the agent stands touching it (the world lets it slide along a wall there)
    blocked = inflate(obstacle, config.agent_radius_m - 1e-6, m.resolution_m)
    c = m.world_to_cell(agent_xy) - np.array([win[0].start, win[1].start])
    k = disc(0.12, m.resolution_m)
    r = k.shape[0] // 2
    y0, x0 = c[0] - r, c[1] - r
    h, w = blocked.shape
    if y0 >= 0 and x0 >= 0 and y0 + k.shape[0] <= h and x0 + k.shape[1] <= w:
        sub = (slice(y0, y0 + k.shape[0]), slice(x0, x0 + k.shape[1]))
        blocked[sub] &= ~(k & ~obstacle[sub])
    return blocked


def planning_window(
    m: OccupancyMap, agent_xy: np.ndarray, goal: np.ndarray | None, config: NavConfig
) -> tuple[slice, slice]:
    """Seen cells, goal cells and the agent, plus ``config.margin_m``."""
    ac = m.world_to_cell(agent_xy)[None]
    return _window(m, np.concatenate([_mask_corners(goal), ac]), config.margin_m)


def _mask_corners(mask: np.ndarray | None) -> np.ndarray:
    """The two corner cells [2, 2] of a mask's bounding box (none if the mask is empty)."""
    if mask is None:
        return np.zeros((0, 2), np.int64)
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return np.zeros((0, 2), np.int64)
    cols = np.flatnonzero(mask[rows[0] : rows[-1] + 1].any(axis=0))
    return np.array([[rows[0], cols[0]], [rows[-1], cols[-1]]], np.int64)


def goal_travel_time(
    m: OccupancyMap,
    goal: np.ndarray,
    agent_xy: np.ndarray,
    config: NavConfig,
    window: tuple[slice, slice] | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[slice, slice]]:
    """Travel-time field to ``goal`` (full-grid bool) inside the planning window.

    Returns (field, blocked, window) with field and blocked cropped to the window.
    """
    win = window or planning_window(m, agent_xy, goal, config)
    blocked = blocked_mask(m, agent_xy, config, win)
    speed = np.where(m.seen_hits[win] > 0, 1.0, config.unknown_speed)
    field = travel_time(~blocked, goal[win], m.resolution_m, speed)
    return field, blocked, win


def _shifted(pose: AgentPose, step_m: float, angle_deg: float) -> np.ndarray:
    a = pose.heading_rad + math.radians(angle_deg)
    return pose.xy + step_m * np.array([math.cos(a), math.sin(a)])


def nav_action(
    m: OccupancyMap,
    pose: AgentPose,
    goal: np.ndarray,
    settings: WorldSettings,
    config: NavConfig,
) -> NavDecision:
    """The next move or rotation toward the goal cells (full-grid bool mask)."""
    field, blocked, win = goal_travel_time(m, goal, pose.xy, config)
    off = np.array([win[0].start, win[1].start])
    here = m.world_to_cell(pose.xy) - off
    f0 = float(sample_field(field, here[None])[0])
    if not math.isfinite(f0):
        return NavDecision("unreachable")
    if f0 <= 0.0:
        return NavDecision("arrived", time_to_goal_m=0.0)
    known_free = m.free_in(win)
    step = settings.grid_m

    def move_value(angle_deg: float, known_only: bool) -> float:
        c1 = m.world_to_cell(_shifted(pose, step, angle_deg)) - off
        if not segment_clear(blocked, here, c1):
            return math.inf
        if known_only:
            h, w = known_free.shape
            if not (0 <= c1[0] < h and 0 <= c1[1] < w) or not known_free[c1[0], c1[1]]:
                return math.inf
        return float(field[c1[0], c1[1]])

    direct = {
        kind: move_value(angle, known_only=config.strafe_known_only and angle != 0.0)
        if config.allow_strafe or angle == 0.0
        else math.inf
        for kind, angle in MOVES.items()
    }
    ahead = direct[ActionKind.MOVE_AHEAD]
    best_kind = min(direct, key=lambda k: (direct[k], list(MOVES).index(k)))
    best = direct[best_kind]
    n = max(round(360.0 / settings.rotate_deg), 1)
    turns = []
    for k in range(1, n):
        signed = k if k <= n // 2 else k - n  # shortest turn, + = left
        turns.append((move_value(signed * settings.rotate_deg * LEFT_SIGN, False), signed))
    # clear progress first; then any strict progress (the lattice may cut corners poorly),
    # which still cannot loop because the travel time falls with every move
    for need in (f0 - config.min_progress_m, f0 - 1e-3):
        if best < need:
            prefer_ahead = ahead < need and ahead <= best + config.min_progress_m
            kind = ActionKind.MOVE_AHEAD if prefer_ahead else best_kind
            return NavDecision("move", Action(kind), f0)
        options = [(v, abs(signed), signed) for v, signed in turns if v < need]
        if options:
            _, _, signed = min(options)
            kind = ActionKind.ROTATE_LEFT if signed > 0 else ActionKind.ROTATE_RIGHT
            return NavDecision("move", Action(kind), f0)
    # the greedy descent is stuck (the 0.25 m lattice does not fit the path): search the
    # lattice of poses the actions can reach, guided by the travel times
    plan = lattice_plan(m, pose, goal[win], field, blocked, off, known_free, settings, config)
    if plan:
        return NavDecision("move", plan[0], f0, plan=plan)
    if f0 <= config.arrive_tol_m:
        return NavDecision("near", time_to_goal_m=f0)
    return NavDecision("unreachable", time_to_goal_m=f0)


def lattice_plan(
    m: OccupancyMap,
    pose: AgentPose,
    goal_win: np.ndarray,
    field: np.ndarray,
    blocked: np.ndarray,
    off: np.ndarray,
    known_free: np.ndarray,
    settings: WorldSettings,
    config: NavConfig,
) -> list[Action] | None:
    """Fewest actions (moves and rotations) from ``pose`` to a goal cell, by A* over the poses
    the discrete actions reach; the travel-time ``field`` (window) is the heuristic. None if no
    plan is found within ``config.max_plan_expansions``."""
    import heapq

    step = settings.grid_m
    n = max(round(360.0 / settings.rotate_deg), 1)
    h_w = field.shape

    def cell_of(xy: np.ndarray) -> tuple[int, int]:
        c = m.world_to_cell(xy) - off
        return int(c[0]), int(c[1])

    def heur(c: tuple[int, int]) -> float:
        f = field[c] if 0 <= c[0] < h_w[0] and 0 <= c[1] < h_w[1] else math.inf
        return f / step

    start_c = cell_of(pose.xy)
    start = (start_c, 0)
    xy_of = {start: pose.xy}
    prev: dict = {start: None}
    g = {start: 0}
    heap = [(heur(start_c), 0, 0, start)]
    tie = 0
    moves = MOVES if config.allow_strafe else {ActionKind.MOVE_AHEAD: 0.0}
    while heap and len(prev) < config.max_plan_expansions:
        _, gc, _, state = heapq.heappop(heap)
        if gc > g[state]:
            continue
        c, k = state
        if goal_win[c]:
            actions = []
            while prev[state] is not None:
                state, a = prev[state]
                actions.append(a)
            return actions[::-1]
        xy = xy_of[state]
        succ = [
            ((c, (k + 1) % n), xy, ActionKind.ROTATE_LEFT),
            ((c, (k - 1) % n), xy, ActionKind.ROTATE_RIGHT),
        ]
        heading = pose.heading_rad + math.radians(k * settings.rotate_deg * LEFT_SIGN)
        for kind, angle in moves.items():
            a = heading + math.radians(angle)
            nxy = xy + step * np.array([math.cos(a), math.sin(a)])
            nc = cell_of(nxy)
            if not (0 <= nc[0] < h_w[0] and 0 <= nc[1] < h_w[1]):
                continue
            if not segment_clear(blocked, np.array(c), np.array(nc)):
                continue
            if angle != 0.0 and config.strafe_known_only and not known_free[nc]:
                continue
            succ.append(((nc, k), nxy, kind))
        for ns, nxy, kind in succ:
            ng = gc + 1
            if ng < g.get(ns, math.inf):
                g[ns] = ng
                prev[ns] = (state, Action(kind))
                xy_of[ns] = nxy
                tie += 1
                heapq.heappush(heap, (ng + heur(ns[0]), ng, tie, ns))
    return None


def rotation_actions(pose: AgentPose, bearing_rad: float, rotate_deg: float) -> list[Action]:
    """Rotations that bring the heading closest to ``bearing_rad`` (fewest turns on ties)."""
    n = max(round(360.0 / rotate_deg), 1)
    best = (math.inf, 0)
    for k in range(-(n // 2), n // 2 + 1):
        h = pose.heading_rad + math.radians(k * rotate_deg * LEFT_SIGN)
        err = abs(math.atan2(math.sin(bearing_rad - h), math.cos(bearing_rad - h)))
        if (err, abs(k)) < (best[0] - 1e-9, abs(best[1])):
            best = (err, k)
    k = best[1]
    kind = ActionKind.ROTATE_LEFT if k > 0 else ActionKind.ROTATE_RIGHT
    return [Action(kind) for _ in range(abs(k))]


def pitch_actions(current_down_deg: float, target_down_deg: float, look_deg: float) -> list[Action]:
    """Look up/down steps from the current pitch to the nearest reachable ``target`` pitch."""
    k = round((target_down_deg - current_down_deg) / look_deg)
    kind = ActionKind.LOOK_DOWN if k > 0 else ActionKind.LOOK_UP
    return [Action(kind) for _ in range(abs(k))]


def project_point(obs: Observation, point_world: np.ndarray) -> tuple[float, float, float] | None:
    """(x, y) in [0, 1] image coordinates and depth (m) of a world point, None if behind."""
    T_cam_world = np.linalg.inv(obs.T_world_cam)
    p = T_cam_world[:3, :3] @ np.asarray(point_world, np.float64) + T_cam_world[:3, 3]
    if p[2] <= 1e-6:
        return None
    K = obs.intrinsics
    u = K.fx * p[0] / p[2] + K.cx
    v = K.fy * p[1] / p[2] + K.cy
    return float(u / K.width), float(v / K.height), float(p[2])


@dataclass
class Navigator:
    """Drives a world with :func:`nav_action` on an :class:`OccupancyMap` (see module doc).

    ``on_step(obs, action, result)`` is called after every step (e.g. to record frames).
    ``max_total_steps`` caps all calls together (the stage's step budget), None for no cap.
    """

    world: World
    map: OccupancyMap | None = None
    config: NavConfig = field(default_factory=NavConfig)
    max_total_steps: int | None = None
    on_step: Callable[[Observation, Action, StepResult], None] | None = None
    steps_taken: int = 0
    observation: Observation | None = None

    def __post_init__(self) -> None:
        if self.observation is None:
            self.observation = self.world.observe()
        if self.map is None:
            self.map = OccupancyMap.centred_on(self.pose.xy, MapConfig())
        self.map.integrate(self.observation)

    @classmethod
    def from_map_file(cls, world: World, path: Path, **kwargs) -> Navigator:
        """A navigator that starts from an exploration map saved by the recorder."""
        return cls(world, OccupancyMap.load(path), **kwargs)

    # --- state ----------------------------------------------------------------------------------

    @property
    def pose(self) -> AgentPose:
        return pose_from_T(self.observation.T_world_cam)

    @property
    def steps_left(self) -> int | None:
        return None if self.max_total_steps is None else self.max_total_steps - self.steps_taken

    def _budget_ok(self, limit: int | None) -> bool:
        left = self.steps_left
        return (left is None or left > 0) and (limit is None or limit > 0)

    # --- acting ---------------------------------------------------------------------------------

    def step(self, action: Action) -> StepResult:
        """One world step; updates the map (and marks a collision if a move failed)."""
        before = self.pose
        result = self.world.step(action)
        self.steps_taken += 1
        self.observation = self.world.observe()
        if not result.success and action.kind in MOVES:
            xy = _shifted(before, self.world.settings.grid_m, MOVES[action.kind])
            self.map.mark_collision(xy, radius_m=0.05)
        self.map.integrate(self.observation)
        if self.on_step is not None:
            self.on_step(self.observation, action, result)
        return result

    def go_to_cells(self, goal: np.ndarray, max_steps: int | None = None) -> bool:
        """Walk until standing in the goal cells (full-grid bool mask); False if not reached."""
        used = 0
        stuck = 0
        while self._budget_ok(None if max_steps is None else max_steps - used):
            d = nav_action(self.map, self.pose, goal, self.world.settings, self.config)
            if d.status == "arrived":
                return True
            if d.status in ("near", "unreachable"):
                return False
            for a in d.plan or [d.action]:
                if not self._budget_ok(None if max_steps is None else max_steps - used):
                    return False
                res = self.step(a)
                used += 1
                if not res.success:
                    break
            stuck = 0 if res.success else stuck + 1
            if stuck > 8:
                return False
        return False

    def go_to(self, xy_world: np.ndarray, max_steps: int | None = None, tol_m: float = 0.2) -> bool:
        """Walk to within ``tol_m`` of a floor point."""
        m = self.map
        goal = np.zeros(m.shape, bool)
        c = m.world_to_cell(np.asarray(xy_world, np.float64)[:2])
        k = disc(tol_m, m.resolution_m)
        r = k.shape[0] // 2
        ys, xs = np.nonzero(k)
        cells = np.stack([ys - r + c[0], xs - r + c[1]], axis=1)
        cells = cells[m.inside(cells)]
        goal[cells[:, 0], cells[:, 1]] = True
        return self.go_to_cells(goal, max_steps)

    def look_at(self, point_world: np.ndarray, max_steps: int | None = None) -> bool:
        """Rotate and tilt so the point is as near the image centre as the action steps allow."""
        s = self.world.settings
        p = np.asarray(point_world, np.float64)
        pose = self.pose
        bearing = math.atan2(p[1] - pose.y, p[0] - pose.x)
        acts = rotation_actions(pose, bearing, s.rotate_deg)
        dist = float(np.hypot(p[0] - pose.x, p[1] - pose.y))
        want = math.degrees(math.atan2(pose.z - p[2], max(dist, 1e-6)))
        want = float(np.clip(want, self.config.min_pitch_down_deg, self.config.max_pitch_down_deg))
        acts += pitch_actions(pose.pitch_down_deg, want, s.look_deg)
        for used, a in enumerate(acts):
            if not self._budget_ok(None if max_steps is None else max_steps - used):
                return False
            self.step(a)
        return True

    def pixel_of(self, point_world: np.ndarray) -> tuple[float, float] | None:
        """Image coordinates in [0, 1] of a world point in the current view, None if outside."""
        pr = project_point(self.observation, point_world)
        if pr is None or not (0.0 <= pr[0] <= 1.0 and 0.0 <= pr[1] <= 1.0):
            return None
        return float(pr[0]), float(pr[1])

    def in_view(
        self, point_world: np.ndarray, *, margin: float = 0.05, occlusion_tol_m: float = 0.25
    ) -> bool:
        """The point projects inside the image (``margin`` from the border) and the depth there is
        not much nearer than the point (not hidden behind something)."""
        pr = project_point(self.observation, point_world)
        if pr is None:
            return False
        x, y, z = pr
        if not (margin <= x <= 1 - margin and margin <= y <= 1 - margin):
            return False
        d = self.observation.depth_m
        u = min(int(x * d.shape[1]), d.shape[1] - 1)
        v = min(int(y * d.shape[0]), d.shape[0] - 1)
        seen = float(d[v, u])
        return not (seen > 0 and seen < z - occlusion_tol_m)

    def view_spots(
        self, point_world: np.ndarray, reach_m: float = 1.4, min_dist_m: float = 0.4
    ) -> np.ndarray:
        """Cells (full-grid bool) where the agent could stand with the point within ``reach_m``
        of the camera, scored later by travel time and heading alignment."""
        m = self.map
        p = np.asarray(point_world, np.float64)
        cam_z = (m.floor_z or 0.0) + (m.camera_height_m or self.pose.z - (m.floor_z or 0.0))
        dz = cam_z - p[2]
        r_max = math.sqrt(max(reach_m**2 - dz**2, 0.0))
        if r_max <= min_dist_m:
            return np.zeros(m.shape, bool)
        c = m.world_to_cell(p[:2])
        rr = math.ceil(r_max / m.resolution_m) + 1
        iy, ix = np.mgrid[-rr : rr + 1, -rr : rr + 1]
        cells = np.stack([iy.ravel() + c[0], ix.ravel() + c[1]], axis=1)
        cells = cells[m.inside(cells)]
        xy = m.cell_to_world(cells)
        r = np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1])
        cells = cells[(r <= r_max) & (r >= min_dist_m)]
        out = np.zeros(m.shape, bool)
        out[cells[:, 0], cells[:, 1]] = True
        win = planning_window(m, self.pose.xy, out, self.config)
        out[win] &= ~blocked_mask(m, self.pose.xy, self.config, win)
        return out

    def go_to_view(
        self,
        target_point_world: np.ndarray,
        max_steps: int = 100,
        *,
        reach_m: float = 1.4,
        attempts: int = 3,
    ) -> bool:
        """Stand within ``reach_m`` of the point (camera to point), facing it with it near the
        image centre; True when it ends in view and in reach (:meth:`can_reach`).

        Picks the spot that minimises travel time plus a penalty for the angle between the
        bearing to the point and the headings the agent can take; if the point is hidden from
        there, tries another spot away from it. Returns whether the point ends up in view.
        """
        p = np.asarray(target_point_world, np.float64)
        m = self.map
        start = self.steps_taken
        excluded = np.zeros(m.shape, bool)
        s = self.world.settings
        for attempt in range(attempts):
            left = max_steps - (self.steps_taken - start)
            if not self._budget_ok(left):
                return False
            # first aim at the best spot, inside the reach by the lattice's slack (the agent
            # stops within ~0.25 m of it); later attempts take any spot in reach
            slack = self.world.settings.grid_m if attempt == 0 else 0.05
            spots = self.view_spots(p, reach_m - slack) & ~excluded
            if not spots.any():
                return self.can_reach(p, reach_m)
            pose = self.pose
            here = np.zeros(m.shape, bool)
            hc = m.world_to_cell(pose.xy)
            here[hc[0], hc[1]] = True
            t_field, _, win = goal_travel_time(m, here, pose.xy, self.config)
            full = np.full(m.shape, np.inf)
            full[win] = t_field
            cells = np.argwhere(spots & np.isfinite(full))
            if cells.size == 0:
                return False
            xy = m.cell_to_world(cells)
            bearing = np.arctan2(p[1] - xy[:, 1], p[0] - xy[:, 0])
            step_rad = math.radians(s.rotate_deg)
            rel = (bearing - pose.heading_rad) / step_rad
            misalign = np.abs(rel - np.round(rel)) * s.rotate_deg  # degrees off a reachable heading
            cost = full[cells[:, 0], cells[:, 1]] + misalign / 45.0 * 1.5
            best = cells[int(np.argmin(cost))]
            goal = np.zeros(m.shape, bool)
            if attempt == 0:
                k = disc(0.2, m.resolution_m)
                r = k.shape[0] // 2
                ys, xs = np.nonzero(k)
                gcells = np.stack([ys - r + best[0], xs - r + best[1]], axis=1)
                gcells = gcells[m.inside(gcells)]
                goal[gcells[:, 0], gcells[:, 1]] = True
                goal &= spots
            else:
                goal = spots
            left = max_steps - (self.steps_taken - start)
            reached = self.go_to_cells(goal, left)
            log.debug(
                "go_to_view attempt %d: %d spots, goal %d cells, reached=%s at %s",
                attempt,
                int(spots.sum()),
                int(goal.sum()),
                reached,
                self.pose,
            )
            left = max_steps - (self.steps_taken - start)
            self.look_at(p, left)
            if self.can_reach(p, reach_m):
                return True
            if reached:
                # hidden from there: try spots away from this one
                ex = m.world_to_cell(self.pose.xy)
                k = disc(0.5, m.resolution_m)
                r = k.shape[0] // 2
                ys, xs = np.nonzero(k)
                ecells = np.stack([ys - r + ex[0], xs - r + ex[1]], axis=1)
                ecells = ecells[m.inside(ecells)]
                excluded[ecells[:, 0], ecells[:, 1]] = True
            else:  # the lattice of poses does not reach those cells
                excluded |= goal
            log.debug("point %s not in view or reach from %s; retrying", p, self.pose)
        return self.can_reach(p, reach_m)

    def can_reach(self, point_world: np.ndarray, reach_m: float = 1.4) -> bool:
        """The point is in view (:meth:`in_view`) and within ``reach_m`` of the camera."""
        pose = self.pose
        dist = math.dist((pose.x, pose.y, pose.z), tuple(np.asarray(point_world, float)))
        return dist <= reach_m and self.in_view(point_world)
