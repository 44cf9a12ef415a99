"""The exploring agent: frontier goals on the occupancy map, fast-marching paths, 360-degree scans
at two camera pitches (down to see the floor and table tops, level to see shelves and walls).

The same policy explores the walkthrough and the unshuffle stage. It is deterministic: no random
numbers, ties broken by cell order. It sees only observations (RGB-D + pose), never ground truth.

Use :meth:`Explorer.act` one step at a time (the recorder does), or :func:`explore` to run it.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from recorders.agent.mapping import AgentPose, MapConfig, OccupancyMap, pose_from_T
from recorders.agent.navigation import (
    MOVES,
    NavConfig,
    _shifted,
    goal_travel_time,
    nav_action,
    pitch_actions,
    planning_window,
    rotation_actions,
)
from recorders.agent.planner import disc, frontier
from recorders.protocol import World, WorldSettings
from splatr_data.types import Action, ActionKind, Observation, StepResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExplorerConfig:
    """Exploration settings. Lengths in metres, pitches in degrees (positive = looking down)."""

    map: MapConfig = field(default_factory=MapConfig)
    #: exploring walks facing where it goes (views of new things, not of the wall alongside)
    nav: NavConfig = field(default_factory=lambda: NavConfig(allow_strafe=False))
    #: pitch while walking
    walk_pitch_deg: float = 30.0
    #: pitches of the 360-degree scans, in order
    scan_pitches_deg: tuple[float, ...] = (30.0, 0.0)
    #: scan again only this far from every earlier scan
    scan_spacing_m: float = 1.25
    #: goals are free cells within this distance of a frontier
    goal_near_frontier_m: float = 0.5
    #: a goal must have at least this many unseen cells within ``gain_radius_m``
    min_gain_cells: int = 30
    gain_radius_m: float = 1.5
    #: cells near a goal already tried are not chosen again
    tried_radius_m: float = 0.6
    #: give up on a goal after this many steps
    max_steps_per_goal: int = 40
    #: consecutive failed moves before the current goal is dropped
    max_failed_moves: int = 3
    #: once no frontier is left, keep scanning from new spots (``scan_spacing_m`` apart) while
    #: the step budget lasts: more views of surfaces and objects for the splat
    revisit: bool = True

    @classmethod
    def for_budget(cls, steps: int) -> ExplorerConfig:
        """Defaults for a step budget: with SplatR-sized budgets (>= 800 steps) scans are placed
        closer together (0.75 m instead of 1.25 m), giving more views of every surface."""
        return cls(scan_spacing_m=0.75) if steps >= 800 else cls()


class Explorer:
    """Frontier exploration policy; call :meth:`act` with each new observation."""

    def __init__(self, settings: WorldSettings, config: ExplorerConfig | None = None):
        self.settings = settings
        self.config = config or ExplorerConfig()
        self.map: OccupancyMap | None = None
        self._queue: deque[Action] = deque()
        self._goal: np.ndarray | None = None
        self._goal_cell: np.ndarray | None = None
        self._face_xy: np.ndarray | None = None
        self._goal_kind = "frontier"
        #: pitch limits learned from failed look actions (degrees down)
        self._pitch_lo, self._pitch_hi = -90.0, 90.0
        self._goal_steps = 0
        self._failed = 0
        self._tried: list[np.ndarray] = []
        self._scans: list[np.ndarray] = []
        self._started = False
        self.finished = False
        self.steps = 0
        self.goals_chosen = 0

    # --- the policy ------------------------------------------------------------------------------

    def act(
        self,
        obs: Observation,
        last_action: Action | None = None,
        last_result: StepResult | None = None,
    ) -> Action | None:
        """The next action after seeing ``obs``; None when exploration is complete."""
        pose = pose_from_T(obs.T_world_cam)
        if self.map is None:
            self.map = OccupancyMap.centred_on(pose.xy, self.config.map)
        if last_action is not None and last_result is not None:
            if not last_result.success:
                self._on_failure(last_action, pose)
            elif last_action.kind in MOVES:
                self._failed = 0
        self.map.integrate(obs)
        action = self._next(pose)
        if action is None:
            self.finished = True
        else:
            self.steps += 1
        return action

    def _on_failure(self, action: Action, pose: AgentPose) -> None:
        if action.kind in MOVES:
            xy = _shifted(pose, self.settings.grid_m, MOVES[action.kind])
            self.map.mark_collision(xy, radius_m=0.05)
            self._failed += 1
            self._queue.clear()
        elif action.kind in (ActionKind.LOOK_UP, ActionKind.LOOK_DOWN):
            # at a pitch limit: remember it, and drop the pitch changes queued
            if action.kind == ActionKind.LOOK_DOWN:
                self._pitch_hi = min(self._pitch_hi, pose.pitch_down_deg)
            else:
                self._pitch_lo = max(self._pitch_lo, pose.pitch_down_deg)
            self._queue = deque(
                a for a in self._queue if a.kind not in (ActionKind.LOOK_UP, ActionKind.LOOK_DOWN)
            )

    def _next(self, pose: AgentPose) -> Action | None:
        if not self._started:
            self._started = True
            self._queue.extend(self._scan_actions(pose))
        if self._queue:
            return self._queue.popleft()
        for _ in range(32):  # choose goals until one yields an action (tried ones are skipped)
            if self._goal is None:
                if self._should_scan(pose):
                    self._queue.extend(self._scan_actions(pose))
                    if self._queue:
                        return self._queue.popleft()
                if not self._choose_goal(pose):
                    return None
            done = (
                self._goal_steps >= self.config.max_steps_per_goal
                or self._failed >= self.config.max_failed_moves
                or (self._goal_kind == "frontier" and not self._goal_still_useful())
            )
            if not done:
                d = nav_action(self.map, pose, self._goal, self.settings, self.config.nav)
                if d.status == "move":
                    # walk with the camera tilted down to see obstacles ahead; a lattice plan
                    # around a tight spot is followed through (a failed move clears it)
                    fix = self._pitch_to(pose.pitch_down_deg, self.config.walk_pitch_deg)
                    if fix:
                        return fix[0]
                    acts = d.plan or [d.action]
                    self._goal_steps += len(acts)
                    self._queue.extend(acts[1:])
                    return acts[0]
                if d.status in ("arrived", "near") and self._face_xy is not None:
                    # face the frontier the goal was chosen for (moves may have been sideways)
                    bearing = math.atan2(self._face_xy[1] - pose.y, self._face_xy[0] - pose.x)
                    turn = rotation_actions(pose, bearing, self.settings.rotate_deg)
                    self._drop_goal()
                    if turn:
                        self._queue.extend(turn[1:])
                        return turn[0]
                    continue
            self._drop_goal()
        return None

    # --- goals -----------------------------------------------------------------------------------

    def _drop_goal(self) -> None:
        if self._goal_cell is not None:
            self._tried.append(self._goal_cell)
        self._goal = None
        self._goal_cell = None
        self._face_xy = None
        self._goal_steps = 0
        self._failed = 0

    def _unknown(self, win: tuple[slice, slice] | None = None) -> np.ndarray:
        win = win or (slice(0, self.map.shape[0]), slice(0, self.map.shape[1]))
        seen = self.map.seen_in(win)
        return ~(ndimage.binary_closing(seen, iterations=2) | self.map.free_in(win))

    def _goal_still_useful(self) -> bool:
        c = self._goal_cell
        r = math.ceil(self.config.gain_radius_m / self.map.resolution_m)
        win = (
            slice(max(c[0] - r, 0), c[0] + r + 1),
            slice(max(c[1] - r, 0), c[1] + r + 1),
        )
        return int(self._unknown(win).sum()) >= self.config.min_gain_cells

    def _choose_goal(self, pose: AgentPose) -> bool:
        """A frontier goal if one is left, else (``revisit``) a spot for another scan."""
        m, cfg = self.map, self.config
        win = planning_window(m, pose.xy, None, cfg.nav)
        off = np.array([win[0].start, win[1].start])
        here = np.zeros(m.shape, bool)
        hc = m.world_to_cell(pose.xy)
        here[hc[0], hc[1]] = True
        t, _, _ = goal_travel_time(m, here, pose.xy, cfg.nav, win)
        free = m.free_in(win)
        tried = np.zeros(free.shape, bool)
        k = disc(cfg.tried_radius_m, m.resolution_m)
        for c in self._tried:
            _stamp(tried, c - off, k, True)
        chosen = self._frontier_goal(win, t, free, tried)
        kind = "frontier"
        if chosen is None and cfg.revisit:
            chosen, kind = self._view_goal(win, t, free, tried), "view"
        if chosen is None:
            return False
        best_local, face_local = chosen
        best = best_local + off
        goal = np.zeros(m.shape, bool)
        _stamp(goal, best, disc(0.2, m.resolution_m), True)
        reach = np.zeros(m.shape, bool)
        reach[win] = np.isfinite(t)
        self._goal = (goal & reach) | _single(m.shape, best)
        self._goal_cell = best
        self._goal_kind = kind
        self._face_xy = None if face_local is None else m.cell_to_world(face_local + off)
        self._goal_steps = 0
        self._failed = 0
        self.goals_chosen += 1
        log.debug(
            "%s goal %d at cell %s (%.2f m away)",
            kind,
            self.goals_chosen,
            best,
            t[tuple(best_local)],
        )
        return True

    def _frontier_goal(self, win, t, free, tried):
        """Nearest (by travel time) free cell near a frontier with enough unseen cells around;
        returns (goal cell, frontier cell to face) in window coordinates, or None."""
        m, cfg = self.map, self.config
        fr = frontier(free, m.seen_in(win))
        if not fr.any():
            return None
        near = ndimage.binary_dilation(fr, structure=disc(cfg.goal_near_frontier_m, m.resolution_m))
        cand = near & free & ~tried & np.isfinite(t)
        if not cand.any():
            return None
        # unseen cells in a square of side 2 * gain_radius around each cell
        side = 2 * math.ceil(cfg.gain_radius_m / m.resolution_m) + 1
        unknown = self._unknown(win).astype(np.float32)
        gain = ndimage.uniform_filter(unknown, size=side, mode="constant") * side * side
        ok = cand & (gain >= cfg.min_gain_cells)
        cells = np.argwhere(ok)
        if cells.size == 0:
            return None
        # nearest first; among near-equal ones, the one with more unseen cells around it
        cost = t[ok] - 0.002 * gain[ok]
        best = cells[int(np.argmin(cost))]
        fcells = np.argwhere(fr)
        face = fcells[int(np.argmin(((fcells - best) ** 2).sum(axis=1)))]
        return best, face

    def _view_goal(self, win, t, free, tried):
        """Nearest known-free cell at least ``scan_spacing_m`` from every earlier scan (more
        viewpoints of what is already mapped: table tops, shelves, objects from other sides)."""
        m, cfg = self.map, self.config
        cand = free & ~tried & np.isfinite(t)
        # keep clear of obstacles by more than the agent radius, so scans are not against a wall
        cand &= ndimage.distance_transform_edt(~m.obstacle_in(win)) * m.resolution_m > 0.35
        if not cand.any():
            return None
        cells = np.argwhere(cand)
        xy = m.cell_to_world(cells + np.array([win[0].start, win[1].start]))
        for sxy in self._scans:
            keep = np.hypot(xy[:, 0] - sxy[0], xy[:, 1] - sxy[1]) >= cfg.scan_spacing_m
            cells, xy = cells[keep], xy[keep]
            if cells.size == 0:
                return None
        best = cells[int(np.argmin(t[cells[:, 0], cells[:, 1]]))]
        return best, None

    # --- scans -----------------------------------------------------------------------------------

    def _should_scan(self, pose: AgentPose) -> bool:
        c = pose.xy
        return all(np.hypot(*(c - s)) >= self.config.scan_spacing_m for s in self._scans)

    def _scan_actions(self, pose: AgentPose) -> list[Action]:
        """Full turns at each scan pitch, alternating direction, then back to the walk pitch."""
        self._scans.append(pose.xy.copy())
        n = max(round(360.0 / self.settings.rotate_deg), 1)
        acts: list[Action] = []
        pitch = pose.pitch_down_deg
        for i, p in enumerate(self.config.scan_pitches_deg):
            acts += self._pitch_to(pitch, p)
            pitch = float(np.clip(p, self._pitch_lo, self._pitch_hi))
            kind = ActionKind.ROTATE_LEFT if i % 2 == 0 else ActionKind.ROTATE_RIGHT
            acts += [Action(kind) for _ in range(n - 1)]
        acts += self._pitch_to(pitch, self.config.walk_pitch_deg)
        return acts

    def _pitch_to(self, current_deg: float, target_deg: float) -> list[Action]:
        """Look actions toward ``target_deg``, within the pitch limits met so far."""
        target = float(np.clip(target_deg, self._pitch_lo, self._pitch_hi))
        return pitch_actions(current_deg, target, self.settings.look_deg)


def _stamp(mask: np.ndarray, c: np.ndarray, kernel: np.ndarray, value: bool) -> None:
    r = kernel.shape[0] // 2
    ys, xs = np.nonzero(kernel)
    cells = np.stack([ys - r + c[0], xs - r + c[1]], axis=1)
    ok = (
        (cells[:, 0] >= 0)
        & (cells[:, 0] < mask.shape[0])
        & (cells[:, 1] >= 0)
        & (cells[:, 1] < mask.shape[1])
    )
    cells = cells[ok]
    mask[cells[:, 0], cells[:, 1]] = value


def _single(shape: tuple[int, int], c: np.ndarray) -> np.ndarray:
    out = np.zeros(shape, bool)
    out[c[0], c[1]] = True
    return out


@dataclass
class ExploreResult:
    steps: int
    finished: bool
    free_area_m2: float
    seen_area_m2: float


def explore(
    world: World,
    max_steps: int,
    *,
    config: ExplorerConfig | None = None,
    obs: Observation | None = None,
    on_step: Callable[[Observation, Action, StepResult], None] | None = None,
) -> tuple[Explorer, ExploreResult]:
    """Run the explorer in ``world`` (already reset) for at most ``max_steps`` actions."""
    ex = Explorer(world.settings, config)
    obs = obs if obs is not None else world.observe()
    action: Action | None = None
    result: StepResult | None = None
    while ex.steps < max_steps:
        action = ex.act(obs, action, result)
        if action is None:
            break
        result = world.step(action)
        obs = world.observe()
        if on_step is not None:
            on_step(obs, action, result)
    if ex.map is not None and ex.steps >= max_steps:
        ex.map.integrate(obs)
    m = ex.map
    return ex, ExploreResult(ex.steps, ex.finished, m.free_area_m2(), m.seen_area_m2())
