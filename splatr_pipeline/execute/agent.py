"""The rearranging agent: replays matches in a live world through the World protocol only.

For each match it walks (``recorders.agent.Navigator`` on the saved exploration map, which it
keeps updating and which replans around refused moves) to a view of the object's perceived centre,
picks at a pixel whose observed surface lies on the object, walks to where the goal node is and
drops with snap (or puts at the goal point); openness changes open/close the object. Failures are
handled like a careful agent would: other pixels on the object, then other viewpoints, a bounded
number of times; a leftover held object is put down before the next pick; the step budget stops
everything.

Nothing here reads ground truth: ``world.held_object`` is used only as "is the hand empty" (the
challenge's agents know that too); its name is logged for the failure analysis only.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from recorders.agent.navigation import Navigator
from splatr_data.types import Action, ActionKind, Observation, StepResult
from splatr_pipeline.execute.config import ExecuteConfig
from splatr_pipeline.execute.geometry import candidate_pixels, project

log = logging.getLogger(__name__)


class BudgetExhausted(Exception):
    """The unshuffle step budget is used up."""


@dataclass
class StepRecord:
    """One executed action, for the action log and the report's timeline."""

    step: int
    match_id: int | None
    phase: str
    action: Action
    success: bool
    message: str


#: outcome statuses of a match
STATUSES = (
    "placed",
    "opened",
    "not_seen",
    "pick_failed",
    "place_failed",
    "open_failed",
    "budget",
    "skipped",
)


@dataclass
class MatchOutcome:
    """What happened to one match; ``status`` is one of :data:`STATUSES`."""

    match_id: int
    kind: str
    status: str
    picked: bool = False
    placed: bool = False
    place_mode: str | None = None
    #: what the hand held after the pick (simulator name; for the failure analysis only)
    held_name: str | None = None
    views_tried: int = 0
    pixels_tried: int = 0
    steps: int = 0
    message: str = ""


@dataclass
class Rearranger:
    """Replays matches with a :class:`Navigator` (which owns the world, the map and the budget).

    ``on_step(obs, action, result, step, match_id, phase)`` sees every executed step.
    """

    nav: Navigator
    config: ExecuteConfig = field(default_factory=ExecuteConfig)
    on_step: Callable[[Observation, Action, StepResult, int, int | None, str], None] | None = None
    records: list[StepRecord] = field(default_factory=list)
    _match_id: int | None = None
    _phase: str = ""

    def __post_init__(self) -> None:
        inner = self.nav.on_step

        def hook(obs: Observation, action: Action, result: StepResult) -> None:
            if inner is not None:
                inner(obs, action, result)
            step = self.nav.steps_taken
            self.records.append(
                StepRecord(
                    step, self._match_id, self._phase, action, result.success, result.message
                )
            )
            if self.on_step is not None:
                self.on_step(obs, action, result, step, self._match_id, self._phase)

        self.nav.on_step = hook

    # ---- basics -----------------------------------------------------------------------------

    @property
    def world(self):
        return self.nav.world

    @property
    def obs(self) -> Observation:
        return self.nav.observation

    @property
    def steps(self) -> int:
        return self.nav.steps_taken

    def _check_budget(self) -> None:
        left = self.nav.steps_left
        if left is not None and left <= 0:
            raise BudgetExhausted

    def act(self, action: Action) -> StepResult:
        """One step of the world, counted against the budget and logged."""
        self._check_budget()
        return self.nav.step(action)

    def _pixel_action(self, kind: ActionKind, uv: tuple[float, float], **kw) -> StepResult:
        return self.act(Action(kind, x=float(uv[0]), y=float(uv[1]), **kw))

    def _reach(self) -> float:
        return min(self.config.view_max_dist_m, self.world.settings.reach_m)

    def pixels_on(
        self, target: np.ndarray, radius_m: float | None = None
    ) -> list[tuple[float, float]]:
        """Pixels of the current view whose observed surface is on the target (within reach)."""
        return candidate_pixels(
            self.obs.depth_m,
            self.obs.T_world_cam,
            self.obs.intrinsics,
            target,
            radius_m=radius_m or self.config.object_radius_m,
            max_range_m=self.world.settings.reach_m,
            limit=self.config.max_pixels_per_view,
        )

    def views(self, target: np.ndarray, radius_m: float | None = None):
        """Generator of successive views of ``target``; each yields the pixels on it seen from
        there (possibly empty). The first view is the navigator's best spot; each retry stands
        somewhere else (at least ``retry_sep_m`` from every spot tried) and faces the target."""
        # the surface acted on is nearer than the centre: stand up to half the radius farther
        r = radius_m or self.config.object_radius_m
        reach = min(self.config.view_max_dist_m + 0.5 * r, self.world.settings.reach_m - 0.02)
        tried: list[np.ndarray] = []
        for k in range(self.config.max_views):
            self._check_budget()
            if k == 0:
                self.nav.go_to_view(
                    target, max_steps=self.config.max_nav_steps, reach_m=reach, attempts=2
                )
            else:
                spot = self._other_spot(target, reach, tried)
                if spot is None:
                    return
                self.nav.go_to(spot, max_steps=self.config.max_nav_steps)
                self._check_budget()
                self.nav.look_at(target)
            self._check_budget()
            tried.append(self.nav.pose.xy.copy())
            yield self.pixels_on(target, radius_m)

    def _other_spot(
        self, target: np.ndarray, reach: float, tried: list[np.ndarray]
    ) -> np.ndarray | None:
        """The nearest view spot of ``target`` away from the spots already tried."""
        m = self.nav.map
        spots = self.nav.view_spots(target, reach_m=reach, min_dist_m=self.config.view_min_dist_m)
        cells = np.argwhere(spots)
        if cells.size == 0:
            return None
        xy = m.cell_to_world(cells)
        far = np.ones(len(xy), bool)
        for t in tried:
            far &= np.linalg.norm(xy - t[None], axis=1) >= self.config.retry_sep_m
        if not far.any():
            return None
        xy = xy[far]
        here = self.nav.pose.xy
        return xy[int(np.argmin(np.linalg.norm(xy - here[None], axis=1)))]

    # ---- the match loop ---------------------------------------------------------------------

    def run_match(self, match: dict) -> MatchOutcome:
        """Replay one match (a row of ``matches.parquet`` as a dict)."""
        mid = int(match["match_id"])
        kind = str(match.get("kind", "move"))
        self._match_id = mid
        start = self.steps
        out = MatchOutcome(mid, kind, status="skipped")
        cam_z = float(self.nav.pose.z)
        top = max(float(match["current_centroid"][2]), float(match["goal_centroid"][2]))
        if top > cam_z + self.config.max_above_camera_m:
            # nothing is picked from or put on the ceiling: a node up there is a render artefact
            out.message = f"node {top:.2f} m high, above the agent's reach; skipped"
            self._match_id = None
            return out
        try:
            if kind == "open":
                self._open(match, out)
            else:
                self._move(match, out)
        except BudgetExhausted:
            if out.status == "skipped":
                out.status = "budget"
            out.message = "step budget exhausted"
        out.steps = self.steps - start
        self._match_id = None
        self._phase = ""
        return out

    def _move(self, match: dict, out: MatchOutcome) -> None:
        if self.world.held_object is not None:  # a previous place failed: put it down first
            self._phase = "drop-leftover"
            self.act(Action(ActionKind.DROP))
        src = np.asarray(match["current_centroid"], dtype=np.float64)
        dst = np.asarray(match["goal_centroid"], dtype=np.float64)
        self._phase = "pick"
        seen = False
        for pixels in self.views(src):
            out.views_tried += 1
            seen |= bool(pixels)
            for uv in pixels:
                out.pixels_tried += 1
                res = self._pixel_action(ActionKind.PICKUP, uv)
                if res.success and self.world.held_object is not None:
                    out.picked = True
                    break
                out.message = res.message
            if out.picked:
                break
        if not out.picked:
            out.status = "pick_failed" if seen else "not_seen"
            if not seen:
                out.message = "object not seen from any view"
            return
        out.held_name = self.world.held_object
        out.status = "place_failed"  # until placed (also if the budget ends mid-way)
        self._phase = "place"
        self._place(dst, out)

    def _place(self, dst: np.ndarray, out: MatchOutcome) -> None:
        """Stand where the goal point is in reach and in view (other spots on retries) and drop
        with snap there. Where no view meets the snap's preconditions or the drop fails, put the
        object on the surface at the goal point; if nothing works, put it down to free the hand."""
        reach = self.world.settings.reach_m - 0.02
        for _pixels in self.views(dst):
            out.views_tried += 1
            cam = np.asarray(self.obs.T_world_cam)[:3, 3]
            if float(np.linalg.norm(dst - cam)) <= reach and self.nav.in_view(dst):
                res = self.act(Action(ActionKind.DROP))
                if res.success and self.world.held_object is None:
                    out.placed, out.place_mode, out.status = True, "snap", "placed"
                    return
                out.message = res.message
                break
        uv, _ = project(dst[None], self.obs.T_world_cam, self.obs.intrinsics)
        tries = [(float(np.clip(uv[0, 0], 0, 1)), float(np.clip(uv[0, 1], 0, 1)), dst)]
        tries += [(u, v, None) for u, v in self.pixels_on(dst)]
        for u, v, point in tries:
            res = self._pixel_action(
                ActionKind.PUT,
                (u, v),
                **({"point_world": tuple(float(c) for c in point)} if point is not None else {}),
            )
            if res.success and self.world.held_object is None:
                out.placed, out.place_mode, out.status = True, "put", "placed"
                return
            out.message = res.message
        res = self.act(Action(ActionKind.DROP))  # free the hand for the next match
        out.place_mode = "dropped" if res.success else None

    def goal_openness(self, match: dict) -> float:
        """Estimate the openness to set from the node pair (perception only).

        A drawer or door opens toward the side it is seen from, so the sign of the goal node's
        displacement from the current node along the direction to the camera says which way to
        go: goal farther out means open by (distance / ``open_travel_m``), goal farther in means
        close (openness 0, the usual goal state). A match may carry ``goal_openness``.
        """
        given = match.get("goal_openness")
        if given is not None and not (isinstance(given, float) and math.isnan(given)):
            return float(np.clip(given, 0.0, 1.0))
        cur = np.asarray(match["current_centroid"], dtype=np.float64)
        goal = np.asarray(match["goal_centroid"], dtype=np.float64)
        cam = np.asarray(self.obs.T_world_cam)[:3, 3]
        out_dir = cam[:2] - cur[:2]
        n = float(np.linalg.norm(out_dir))
        if n < 1e-6:
            return 0.0
        delta = goal[:2] - cur[:2]
        if float(np.dot(delta, out_dir / n)) <= 0.0:
            return 0.0
        # the two centroids lie on the slide axis: their distance is the travel between states
        # (the current state is taken as closed, the common case when the goal is more open)
        return float(np.clip(np.linalg.norm(delta) / self.config.open_travel_m, 0.0, 1.0))

    def _open(self, match: dict, out: MatchOutcome) -> None:
        target = np.asarray(match["current_centroid"], dtype=np.float64)
        self._phase = "open"
        seen = False
        for pixels in self.views(target, self.config.openable_radius_m):
            out.views_tried += 1
            seen |= bool(pixels)
            openness = self.goal_openness(match)
            for uv in pixels:
                out.pixels_tried += 1
                res = self._pixel_action(ActionKind.OPEN, uv, openness=openness)
                if res.success:
                    out.status = "opened"
                    return
                out.message = res.message
        out.status = "open_failed" if seen else "not_seen"
