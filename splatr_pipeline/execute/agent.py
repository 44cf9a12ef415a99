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

    def pixels_on(self, target: np.ndarray) -> list[tuple[float, float]]:
        """Pixels of the current view whose observed surface is on the target (within reach)."""
        return candidate_pixels(
            self.obs.depth_m,
            self.obs.T_world_cam,
            self.obs.intrinsics,
            target,
            radius_m=self.config.object_radius_m,
            max_range_m=self.world.settings.reach_m,
            limit=self.config.max_pixels_per_view,
        )

    def views(self, target: np.ndarray):
        """Generator of successive views of ``target``, each yielding the pixels on it seen from
        there (possibly empty). Views come at decreasing standoff distances so that a retry
        sees the object from another spot."""
        reach = self._reach()
        dists = np.linspace(
            reach, max(self.config.view_min_dist_m + 0.3, 0.7), self.config.max_views
        )
        for r in dists:
            self._check_budget()
            self.nav.go_to_view(
                target, max_steps=self.config.max_nav_steps, reach_m=float(r), attempts=2
            )
            self._check_budget()
            yield self.pixels_on(target)

    # ---- the match loop ---------------------------------------------------------------------

    def run_match(self, match: dict) -> MatchOutcome:
        """Replay one match (a row of ``matches.parquet`` as a dict)."""
        mid = int(match["match_id"])
        kind = str(match.get("kind", "move"))
        self._match_id = mid
        start = self.steps
        out = MatchOutcome(mid, kind, status="skipped")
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
        self.nav.go_to_view(
            dst, max_steps=self.config.max_nav_steps, reach_m=self.config.place_max_dist_m
        )
        self._check_budget()
        res = self.act(Action(ActionKind.DROP))
        if res.success and self.world.held_object is None:
            out.placed, out.place_mode, out.status = True, "snap", "placed"
            return
        uv, _ = project(dst[None], self.obs.T_world_cam, self.obs.intrinsics)
        res = self._pixel_action(
            ActionKind.PUT,
            (float(np.clip(uv[0, 0], 0, 1)), float(np.clip(uv[0, 1], 0, 1))),
            point_world=tuple(float(v) for v in dst),
        )
        if res.success and self.world.held_object is None:
            out.placed, out.place_mode, out.status = True, "put", "placed"
            return
        out.message = res.message

    def _open(self, match: dict, out: MatchOutcome) -> None:
        target = np.asarray(match["current_centroid"], dtype=np.float64)
        openness = match.get("goal_openness")
        kw = {}
        if openness is not None and not (isinstance(openness, float) and math.isnan(openness)):
            kw["openness"] = float(openness)
        self._phase = "open"
        seen = False
        for pixels in self.views(target):
            out.views_tried += 1
            seen |= bool(pixels)
            for uv in pixels:
                out.pixels_tried += 1
                res = self._pixel_action(ActionKind.OPEN, uv, **kw)
                if res.success:
                    out.status = "opened"
                    return
                out.message = res.message
        out.status = "open_failed" if seen else "not_seen"
